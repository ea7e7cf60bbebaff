"""Scene prior (pstrack.pseudo.scene_prior): the robust height-against-row line, its
checks, the log-space fusion with per-track sizes, and TFP's use of it."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.labels.points import PointTable
from pstrack.pseudo.scene_prior import fit_scene_prior, fuse_log_sizes
from pstrack.pseudo.segmenters.base import Segmenter, SegResult
from pstrack.pseudo.tfp import TFP, TFPConfig


def scene(n_tracks=12, n_frames=30, seed=0, outliers=0.1, slope=0.3, intercept=20.0, noise=0.05):
    """Rows, heights (h = intercept + slope * row, log-normal noise, a share of masks cut
    to a third: occluded), track ids and frames of people spread over the image."""
    rng = np.random.default_rng(seed)
    rows, h, ids, fr = [], [], [], []
    for i in range(n_tracks):
        y = rng.uniform(150, 550) + np.cumsum(rng.normal(0, 1, n_frames))
        hh = (intercept + slope * y) * np.exp(rng.normal(0, noise, n_frames))
        cut = rng.random(n_frames) < outliers
        hh[cut] /= 3
        rows.append(y); h.append(hh); ids.append(np.full(n_frames, i)); fr.append(np.arange(1, n_frames + 1))
    return [np.concatenate(a) for a in (rows, h, ids, fr)]


def test_the_line_is_recovered_despite_occluded_masks():
    y, h, t, f = scene()
    sp = fit_scene_prior(y, h, t, f)
    assert sp.holds, sp.reason
    assert sp.slope == pytest.approx(0.3, rel=0.08)
    assert sp.height(400.0) == pytest.approx(20 + 0.3 * 400, rel=0.04)
    assert sp.sigma == pytest.approx(0.05, rel=0.4)
    assert sp.explained > 0.8
    # plain least squares is pulled down by the cut masks; the robust fit is not
    ls = np.polyfit(y, h, 1)
    assert abs(np.polyval(ls, 400) - 140) > abs(sp.height(400.0) - 140)


def test_no_relation_too_few_tracks_and_a_drifting_camera_are_refused():
    rng = np.random.default_rng(1)
    y, _, t, f = scene()
    flat = fit_scene_prior(y, rng.uniform(40, 160, len(y)), t, f)     # heights unrelated to rows
    assert not flat.holds and "explains" in flat.reason
    y3, h3, t3, f3 = scene(n_tracks=3)
    few = fit_scene_prior(y3, h3, t3, f3)
    assert not few.holds and "too few tracks" in few.reason
    # the same scene with a camera zooming in over time: the line moves frame by frame
    y, h, t, f = scene(outliers=0.0, noise=0.02)
    zoom = fit_scene_prior(y, h * np.exp(0.03 * (f - 15)), t, f)
    assert not zoom.holds and "drift" in zoom.reason


def test_fusion_in_log_space_is_the_inverse_variance_mean():
    np.testing.assert_allclose(fuse_log_sizes([100.0], [0.01], [25.0], [0.01]), [50.0], rtol=1e-6)
    np.testing.assert_allclose(fuse_log_sizes([100.0], [1e-6], [25.0], [1.0]), [100.0], rtol=1e-4)
    np.testing.assert_allclose(fuse_log_sizes([100.0], [0.01], [np.nan], [0.01]), [100.0])


class RowSizedSegmenter(Segmenter):
    """First pass (no box prompt): a box of the scene height at the point's row, except that
    track 1's masks are cut to half height (an occluded person). With a box prompt it
    returns the box (track 1's: its upper half)."""

    name = "rowsized"

    def segment(self, image, prompts):
        out = []
        for p in prompts:
            if p.box is not None:
                b = np.asarray(p.box, np.float32).copy()
                if p.point[0] < 60:
                    b[3] = (b[1] + b[3]) / 2
                out.append(SegResult(b, 0.9))
                continue
            x, y = p.point
            h = 20 + 0.3 * y
            if x < 60:                                    # track 1 walks at x ~ 40
                h = h / 2
            out.append(SegResult(np.array([x - 0.2 * h, y - h / 2, x + 0.2 * h, y + h / 2], np.float32), 0.9))
        return out


def _people(n=8, frames=20):
    frame, ids, xy = [], [], []
    for i in range(n):
        for k in range(1, frames + 1):
            frame.append(k); ids.append(i + 1)
            xy.append((40 + 80 * i + k, 150 + 50 * i))
    return PointTable.make(np.array(frame), np.array(ids), np.array(xy, float))


@pytest.mark.parametrize("mode", ["auto", "off"])
def test_tfp_pulls_an_occluded_tracks_height_towards_the_scene_line(mode):
    pts = _people()
    img = lambda k: np.zeros((600, 800, 3), np.uint8)
    tfp = TFP(RowSizedSegmenter(), TFPConfig(negatives=False, scene_prior=mode, scene_score=0.0))
    table = tfp.run(img, pts, 800, 600)
    h1 = table.xywh[table.id == 1, 3].mean()
    true1 = 20 + 0.3 * 150
    if mode == "off":
        assert tfp.scene is None and not tfp.scene_used
        assert h1 == pytest.approx(true1 / 2, rel=0.1)
    else:
        assert tfp.scene_used and tfp.scene.holds
        assert tfp.scene.slope == pytest.approx(0.3, rel=0.05)
        assert h1 > 0.8 * true1                                  # most of the way back to the line
        # a track that agrees with the line keeps its height
        h5 = table.xywh[table.id == 5, 3].mean()
        assert h5 == pytest.approx(20 + 0.3 * 350, rel=0.05)


def test_score_term_lowers_the_score_of_boxes_off_the_line():
    pts = _people()
    img = lambda k: np.zeros((600, 800, 3), np.uint8)
    plain = TFP(RowSizedSegmenter(), TFPConfig(negatives=False, scene_prior="auto", scene_score=0.0)).run(
        img, pts, 800, 600)
    scored = TFP(RowSizedSegmenter(), TFPConfig(negatives=False, scene_prior="auto", scene_score=0.5)).run(
        img, pts, 800, 600)
    assert np.all(scored.score <= plain.score + 1e-6)
    one, five = plain.id == 1, plain.id == 5
    assert scored.score[one].mean() < 0.75 * plain.score[one].mean()      # off the line: lower
    assert scored.score[five].mean() > 0.95 * plain.score[five].mean()    # on it: about the same
    with pytest.raises(ValueError, match="scene_prior"):
        TFPConfig(scene_prior="sometimes")
    with pytest.raises(ValueError, match="scene_score"):
        TFPConfig(scene_score=2.0)


def test_pseudo_reports_what_tfp_decided_per_sequence(tmp_path, caplog):
    import logging

    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.labels.points import points_path, synthesize_points, write_points
    from pstrack.pseudo.labelling import (
        PseudoConfig,
        pseudo_label,
        summary_line,
        tfp_summary,
    )

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=6, num_objects=3, width=128, height=96, seed=1)
    for seq in find_sequences(tmp_path / "data"):
        write_points(points_path(tmp_path / "points", seq.name), synthesize_points(read_gt(seq), seq.width, seq.height))
    with caplog.at_level(logging.INFO, logger="pstrack"):
        pseudo_label(PseudoConfig(data=str(tmp_path / "data"), points=str(tmp_path / "points"),
                                  out=str(tmp_path / "out"), scene_prior="on"), progress=False)
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("pseudo synth-001:")]
    assert len(lines) == 1 and "scene prior" in lines[0] and "noise" in lines[0]
    # the summary of a run: plain types
    tfp = TFP(RowSizedSegmenter(), TFPConfig(negatives=False, scene_prior="auto"))
    tfp.run(lambda k: np.zeros((600, 800, 3), np.uint8), _people(), 800, 600)
    s = tfp_summary(tfp)
    assert s["click_spacing"] == 1 and s["scene_prior_used"] is True and s["background"] is False
    assert s["scene_prior"]["holds"] is True and s["scene_prior"]["n_tracks"] == 8
    assert "used (h = " in summary_line(s)


def test_a_background_that_still_holds_the_people_is_not_used():
    from pstrack.pseudo.background import clicks_on_motion
    from pstrack.pseudo.labelling import PseudoConfig, gate_background

    img = np.zeros((100, 120, 3), np.uint8)
    img[20:60, 30:50] = 200                                   # a person
    pts = PointTable.make(np.array([1, 2]), np.array([1, 1]), np.array([[40.0, 40.0], [40.0, 40.0]]))
    empty = np.zeros((100, 120, 3), np.float32)               # the scene without the person
    held = img.astype(np.float32)                             # a median that kept the person
    assert clicks_on_motion(lambda k: img, empty, pts) == 1.0
    assert clicks_on_motion(lambda k: img, held, pts) == 0.0
    cfg = PseudoConfig(motion_min_clicks=0.25)
    assert gate_background(cfg, lambda k: img, pts, empty)[0] is empty
    bg, share = gate_background(cfg, lambda k: img, pts, held)
    assert bg is None and share == 0.0
    on = PseudoConfig(motion="on", motion_min_clicks=0.25)   # 'on' keeps it whatever the clicks say
    assert gate_background(on, lambda k: img, pts, held)[0] is held
    assert np.isnan(clicks_on_motion(lambda k: img, empty, pts.select(pts.frame > 9)))
