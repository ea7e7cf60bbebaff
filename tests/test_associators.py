"""--associator byte|sort|ocsort (SORT / OC-SORT from roboflow `trackers`) and the naive
fixed-size-box baseline of the paper's Table 6 (pseudo/fixed.py)."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from pstrack.errors import PstrackError
from pstrack.track.base import Detections
from pstrack.track.dataset import ASSOCIATORS, association_parameters, make_association

needs_trackers = pytest.mark.skipif(importlib.util.find_spec("trackers") is None,
                                    reason="the optional extra 'trackers' is not installed")


def two_walkers(frames: int = 40, gap: int | None = None):
    """Two boxes walking towards each other (not overlapping); optional frame ``gap`` with
    no detections."""
    for f in range(frames):
        if gap is not None and f == gap:
            yield Detections.empty()
            continue
        boxes = np.array([[10 + 2 * f, 20, 50 + 2 * f, 100], [400 - 2 * f, 40, 440 - 2 * f, 120]], np.float32)
        yield Detections(boxes, np.array([0.9, 0.8], np.float32))


def run(tracker, dets):
    tracker.reset()
    seen = {}
    for f, d in enumerate(dets):
        t = tracker.update(d)
        for i, b in zip(t.ids.tolist(), t.xyxy):
            seen.setdefault(i, []).append((f, float(b[0])))
    return seen


@needs_trackers
@pytest.mark.parametrize("name", list(ASSOCIATORS))
def test_each_associator_keeps_one_id_per_walker(name):
    seen = run(make_association(name, 30.0), two_walkers(gap=20))
    assert sorted(seen) == [1, 2]                       # two tracks, ids from 1, no switch
    starts = {i: v[0][1] for i, v in seen.items()}
    left, right = sorted(seen, key=lambda i: starts[i])
    for i, sign in ((left, 1), (right, -1)):            # each id stays on its own walker
        xs = np.array([x for _, x in seen[i]])
        assert (sign * np.diff(xs) > 0).all()
    for v in seen.values():                             # continuous through the empty frame
        frames = [f for f, _ in v]
        assert frames[-1] == 39 and len(frames) >= 40 - 1 - 3
    # a reset starts ids at 1 again
    assert sorted(run(make_association(name, 30.0), two_walkers(10))) == [1, 2]


@needs_trackers
@pytest.mark.parametrize("name, params", [("sort", {"score_threshold": 0.85}),
                                          ("ocsort", {"score_threshold": 0.85})])
def test_score_threshold_drops_weak_detections(name, params):
    seen = run(make_association(name, 30.0, **params), two_walkers())
    assert len(seen) == 1                               # the 0.8 walker is never tracked


@needs_trackers
def test_parameters_are_named_and_checked():
    assert "min_iou" in association_parameters("sort")
    assert "direction_weight" in association_parameters("ocsort")
    t = make_association("sort", 25.0, min_iou=0.1, min_hits=1)
    assert (t.min_iou, t.min_hits, t.frame_rate) == (0.1, 1, 25.0)
    with pytest.raises(PstrackError, match="unknown association parameter.*high_score_threshold"):
        make_association("sort", 30.0, high_score_threshold=0.3)
    with pytest.raises(PstrackError, match="unknown association method"):
        make_association("deepsort")


def test_missing_trackers_package_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "trackers", None)     # import trackers -> ImportError
    for name in ("sort", "ocsort"):
        with pytest.raises(PstrackError, match=r"optional package 'trackers'.*pip install -e '\.\[trackers\]'"):
            make_association(name)
    make_association("byte")                            # BYTE is ours: still fine


@needs_trackers
def test_validation_sweeps_each_associator():
    from pstrack.data.motio import MotTable
    from pstrack.eval.validation import association_grid, link, sweep

    assert {"score_threshold", "min_iou"} <= set(association_grid("ocsort")[0])
    assert len(association_grid("sort")) == 16
    byte = association_grid("byte")                       # the pipeline's sweep is unchanged
    gated = association_grid("byte", iou_gate=True)
    assert all("match_max_cost" not in g for g in byte) and len(gated) == 3 * len(byte)
    dets = {}
    for f, d in enumerate(two_walkers(30), start=1):
        dets[f] = {"boxes": d.xyxy, "scores": d.scores, "embeddings": None}
    gt = link(dets, 30.0, {"min_hits": 1}, "sort")        # the walkers as a reference
    gt = MotTable(gt.frame, gt.id, gt.xywh, np.ones(len(gt.frame), np.float32), np.zeros((len(gt.frame), 0)),
                  np.arange(1, len(gt.frame) + 1))

    class Seq:
        fps = 30.0

    grid = [{"score_threshold": 0.85, "min_iou": 0.3}, {"score_threshold": 0.5, "min_iou": 0.3}]
    chosen, summary, rows = sweep([(Seq(), gt, dets)], (1, 30), grid, "ocsort")
    assert chosen == grid[1] and len(rows) == 2 and rows[1]["HOTA"] > rows[0]["HOTA"]


@needs_trackers
def test_cli_associator_reaches_the_tracker(monkeypatch, tmp_path):
    import pstrack.commands.track as cmd
    from pstrack.cli import main

    got = {}

    def fake_track_dataset(*args, **kw):
        got.update(kw)
        got["tracker"] = make_association(kw["associator"], 30.0, **(kw["association_params"] or {}))
        return {}

    monkeypatch.setattr(cmd, "track_dataset", fake_track_dataset)
    monkeypatch.setattr(cmd, "read_run_config", lambda path: {"arch": "dense"})
    monkeypatch.setattr(cmd, "tracks_record", lambda *a: {"settings": {}})   # no data to digest
    assert main(["track", "--run", str(tmp_path / "run"), "--data", str(tmp_path / "d"),
                 "--out", str(tmp_path / "o"), "--associator", "ocsort",
                 "--association", "score_threshold=0.3", "min_iou=0.1", "min_hits=2"]) == 0
    t = got["tracker"]
    assert type(t).__name__ == "OcSortTracker"
    assert (t.score_threshold, t.min_iou, t.min_hits) == (0.3, 0.1, 2)
    assert main(["track", "--run", str(tmp_path / "run"), "--data", str(tmp_path / "d"),
                 "--out", str(tmp_path / "o"), "--association", "min_iou"]) == 2
    assert main(["track", "--run", str(tmp_path / "run"), "--data", str(tmp_path / "d"),
                 "--out", str(tmp_path / "o")]) == 0
    assert type(got["tracker"]).__name__ == "ByteTracker"


def test_fixed_size_boxes_take_the_median_tfp_size(tmp_path):
    from pstrack.labels.points import PointTable, write_points
    from pstrack.labels.pseudo_boxes import PseudoTable, read_pseudo, write_pseudo
    from pstrack.pseudo.fixed import FIXED_SCORE, fixed_size_boxes

    pts = PointTable.make([1, 1, 2, 3], [1, 2, 1, 1], [[50, 60], [100, 100], [52, 61], [54, 62]])
    write_points(tmp_path / "p" / "seq.txt", pts)
    # TFP boxes: widths 10, 20, 30, 1000 (failed rows, score 0, do not count), heights 40, 50, 60
    tfp = PseudoTable.make([1, 1, 2, 3], [1, 2, 1, 1],
                           [[0, 0, 10, 40], [0, 0, 20, 50], [0, 0, 30, 60], [0, 0, 1000, 1000]],
                           [0.9, 0.5, 0.7, 0.0], [1, 1, 1, 0], [1, 1, 1, 0])
    write_pseudo(tmp_path / "tfp" / "seq.txt", tfp)
    made = fixed_size_boxes(tmp_path / "p", tmp_path / "tfp", tmp_path / "out")
    assert made["seq"] == {"w": 20.0, "h": 50.0, "boxes": 4}
    t = read_pseudo(tmp_path / "out" / "seq.txt")
    np.testing.assert_allclose(t.xywh[0], [40, 35, 20, 50])          # centred on (50, 60)
    np.testing.assert_allclose(t.xywh[:, 2:] , [[20, 50]] * 4)
    assert (t.score == FIXED_SCORE).all() and (tmp_path / "out" / "config.yaml").is_file()
    made = fixed_size_boxes(tmp_path / "p", tmp_path / "tfp", tmp_path / "out2", frames=(2, 3))
    assert made["seq"] == {"w": 30.0, "h": 60.0, "boxes": 2}         # frames 2-3 only
    with pytest.raises(PstrackError, match="no TFP pseudo boxes for sequence seq"):
        fixed_size_boxes(tmp_path / "p", tmp_path / "nothing", tmp_path / "out3")


def test_pseudo_cli_method_fixed(tmp_path, capsys):
    from pstrack.cli import main
    from pstrack.labels.points import PointTable, write_points
    from pstrack.labels.pseudo_boxes import PseudoTable, read_pseudo, write_pseudo

    write_points(tmp_path / "p" / "seq.txt", PointTable.make([1, 2], [1, 1], [[50, 60], [52, 61]]))
    write_pseudo(tmp_path / "tfp" / "seq.txt",
                 PseudoTable.make([1, 2], [1, 1], [[0, 0, 10, 40], [0, 0, 30, 60]], [0.9, 0.5], [1, 1], [1, 1]))
    assert main(["pseudo", "--method", "fixed", "--points", str(tmp_path / "p"), "--size-from",
                 str(tmp_path / "tfp"), "--out", str(tmp_path / "out")]) == 0
    np.testing.assert_allclose(read_pseudo(tmp_path / "out" / "seq.txt").xywh[1], [42, 36, 20, 50])
    assert "20.0 x 50.0 px" in capsys.readouterr().out
    assert main(["pseudo", "--method", "fixed", "--points", str(tmp_path / "p"), "--out", str(tmp_path / "o")]) == 2
