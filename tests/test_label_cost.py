"""bench/label_cost.py: CVAT's interpolation and its key count by hand, the label sets' costs,
the frontier's choice per budget, and one tiny end-to-end run (a synthetic sequence)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import load_bench, run_bench

from pstrack.data.motio import MotTable


@pytest.fixture(scope="module")
def lc():
    return load_bench("label_cost")


def gt_table(rows):
    r = np.array(rows, float)
    return MotTable(r[:, 0].astype(np.int64), r[:, 1].astype(np.int64), r[:, 2:6].astype(np.float32),
                    np.ones(len(r), np.float32), np.zeros((len(r), 0)), np.zeros(len(r), np.int64))


def test_interpolation_keys_first_last_and_every_k_of_each_segment(lc):
    # one track, frames 1-11 then (after a gap) 20-22; the box grows 2 px a frame, then jumps
    rows = [(k, 1, 10 + k, 5, 10, 20 + 2 * k) for k in range(1, 12)]
    rows += [(k, 1, 50, 5, 10, 20) for k in (20, 21, 22)]
    gt = gt_table(rows)
    table, n = lc.interpolated(gt, 5)
    assert n == 3 + 2                    # frames 1, 6, 11 and 20, 22
    np.testing.assert_allclose(table.xywh, gt.xywh, atol=1e-4)       # linear motion: exact
    table, n = lc.interpolated(gt, 0)
    assert n == 4
    bent = gt_table([(k, 1, 10 + (k - 6) ** 2, 5, 10, 20) for k in range(1, 12)])
    table, _ = lc.interpolated(bent, 0)
    np.testing.assert_allclose(table.xywh[5, 0], 10 + 25, atol=1e-4)  # the chord between frames 1 and 11


def test_label_sets_count_boxes_and_clicks_and_a_box_frame_has_no_click(lc):
    gt = gt_table([(k, 1, 10 + k, 5, 10, 20) for k in range(1, 22)])
    rng = np.random.default_rng(0)
    pts, drawn, nb, nc = lc.label_set(gt, 5, 0.0, 0, rng, (100, 100))
    assert (nb, nc) == (2, 3)             # boxes on frames 1 and 21, clicks on 6, 11, 16
    assert drawn.frame.tolist() == [1, 21] and len(pts) == 21
    np.testing.assert_allclose(pts.xy[pts.conf >= 1][:, 0], [16, 21, 26, 31, 36])
    r = lc.record("boxes + clicks", "x", {"mean_iou": 0.5, "frac_iou50": 0.4}, nb, nc, len(gt))
    assert r["share"] == pytest.approx((2 * 8.5 + 3 * 0.8) / (21 * 8.5), abs=1e-4)
    assert r["s_per_100"] == pytest.approx(100 * (2 * 8.5 + 3 * 0.8) / 21, abs=0.01)


def test_frontier_takes_the_best_set_within_each_budget_and_marks_the_floor(lc):
    n_gt = 1000
    rows = [dict(family="interpolation", setting="K=10", mean_iou=0.9, boxes=100, clicks=0, share=0.1),
            dict(family="interpolation", setting="K=50", mean_iou=0.5, boxes=30, clicks=0, share=0.03),
            dict(family="clicks", setting="K=1, 8 px", mean_iou=0.7, boxes=0, clicks=1000, share=0.094),
            dict(family="clicks", setting="K=10, 8 px", mean_iou=0.6, boxes=0, clicks=100, share=0.0094),
            dict(family="clicks", setting="K=10, 0 px", mean_iou=0.65, boxes=0, clicks=100, share=0.0094)]
    front = {f["budget"]: f for f in lc.frontier(rows, n_gt)}
    assert front[0.01]["interp"]["setting"] == "K=50" and front[0.01]["interp_floor"]
    assert front[0.01]["pstrack"]["setting"] == "K=10, 0 px"
    assert front[0.05]["interp"]["setting"] == "K=50" and not front[0.05]["interp_floor"]
    assert front[0.1]["interp"]["setting"] == "K=10" and front[0.1]["pstrack"]["setting"] == "K=1, 8 px"
    assert front[0.005]["pstrack"] is None
    noisy = {f["budget"]: f for f in lc.frontier(rows, n_gt, hand_error_only=True)}
    assert noisy[0.01]["pstrack"]["setting"] == "K=10, 8 px"


def test_end_to_end_on_a_tiny_synthetic_sequence(lc, tmp_path):
    from pstrack.data.synthetic import generate_dataset

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=8, num_objects=2, seed=7, width=128, height=96)
    seq = next(p for p in (tmp_path / "data").iterdir() if p.is_dir())
    argv = ["--work", str(tmp_path / "w"), "--data", str(seq), "--box-every", "0", "--click-every", "",
            "--noise", "0", "--mix-box-every", "-1", "--mix-click-every", "4"]
    assert run_bench(lc, argv) == 0
    res = json.loads((tmp_path / "w" / "results.json").read_text())[seq.name]
    fams = sorted({r["family"] for r in res["rows"]})
    assert fams == ["boxes + clicks", "interpolation"]
    assert len(res["frontier"]) == len(lc.BUDGETS)
    assert (tmp_path / "w" / "frontier.png").stat().st_size > 1000
    first = (tmp_path / "w" / seq.name / "mix_b-1_c4_n8" / "points" / "drawn" / f"{seq.name}.txt").read_text()
    assert run_bench(lc, argv) == 0       # the rerun reads the cache
    assert (tmp_path / "w" / seq.name / "mix_b-1_c4_n8" / "points" / "drawn" / f"{seq.name}.txt").read_text() == first


def test_a_box_centred_outside_the_image_is_drawn_clipped_and_others_kept(lc):
    boxes = np.array([[-30.0, 10, 40, 20], [-5, 10, 40, 20], [90, 90, 30, 30]])
    np.testing.assert_allclose(lc.inside(boxes, (100, 100)), [[0, 10, 10, 20], [-5, 10, 40, 20], [90, 90, 10, 10]])
