"""The pretrained BlazePose segmenter: its crop-size model (pure numpy), its model file's lookup,
fetch and checksum, the per-sequence choice among segmenters, and (where LiteRT and the model
file are present; ``pstrack fetch-model blazepose`` puts it where these tests look) the backend on
rendered synthetic people, at two scales and two contrasts."""

from __future__ import annotations

import importlib.util
import zipfile

import numpy as np
import pytest

from pstrack.boxes import iou_pairs
from pstrack.errors import PstrackError
from pstrack.labels.points import PointTable
from pstrack.labels.pseudo_boxes import PseudoTable
from pstrack.pseudo import model_files
from pstrack.pseudo.crop_size import best_candidates, fit_height_model, framing_score
from pstrack.pseudo.labelling import PseudoConfig, candidate_segmenters, choose_table, summary_line, tfp_summary
from pstrack.pseudo.segmenters import build_segmenter

MODEL = model_files.find_blazepose()
needs_model = pytest.mark.skipif(
    MODEL is None or importlib.util.find_spec("ai_edge_litert") is None,
    reason="BlazePose model file or LiteRT absent (pip install 'pstrack[pretrained]'; "
           "pstrack fetch-model blazepose)")


# -- the crop-size model -------------------------------------------------------------------
def perspective_heights(seed=0, n=200, outliers=0.15):
    rng = np.random.default_rng(seed)
    y = rng.uniform(100, 500, n)
    h = (20 + 0.25 * y) * np.exp(rng.normal(0, 0.03, n))
    bad = rng.random(n) < outliers
    h[bad] *= rng.choice([0.5, 2.0], bad.sum())           # cut people, merged groups
    return y, h


def test_height_model_recovers_the_perspective_line_despite_outliers():
    y, h = perspective_heights()
    m = fit_height_model(y, h)
    np.testing.assert_allclose(m.height([150.0, 450.0]), [20 + 0.25 * 150, 20 + 0.25 * 450], rtol=0.04)
    assert m.slope > 0 and m.explained > 0.5
    assert m.sigma < 0.08                                  # the outliers do not set the spread


def test_height_model_is_a_constant_where_rows_say_nothing():
    rng = np.random.default_rng(1)
    y = rng.uniform(100, 500, 100)
    h = 120 * np.exp(rng.normal(0, 0.1, 100))
    m = fit_height_model(y, h)
    assert m.slope == 0 and m.explained == 0
    assert abs(m.intercept - np.median(h)) < 3


def test_height_model_follows_the_scale_of_the_footage():
    y, h = perspective_heights(seed=2)
    small, big = fit_height_model(y, h), fit_height_model(2 * y, 2 * h)
    rows = np.array([120.0, 300.0, 480.0])
    np.testing.assert_allclose(big.height(2 * rows), 2 * small.height(rows), rtol=1e-6)
    assert big.sigma == pytest.approx(small.sigma)


def test_height_model_needs_three_measurements():
    assert fit_height_model([1.0, 2.0], [10.0, 11.0]) is None
    assert fit_height_model([1.0, 2.0, 3.0, 4.0], [np.nan, 0.0, 5.0, -1.0]) is None


def test_framing_score_peaks_where_the_crop_frames_its_mask():
    sides = np.array([50.0, 130.0, 300.0])
    s = framing_score(1.0, sides, 100.0)
    assert np.argmax(s) == 1 and s[1] == pytest.approx(1.0)
    assert framing_score(0.5, 130.0, 100.0) == pytest.approx(0.5)
    np.testing.assert_array_equal(framing_score([1.0, 1.0], [130.0, 130.0], [0.0, np.nan]), [0.0, 0.0])


def test_best_candidates_keeps_only_confident_clicks():
    scores = np.array([[0.1, 0.9, 0.3], [0.2, 0.3, 0.1]])
    heights = np.array([[10.0, 20.0, 30.0], [40.0, 50.0, 60.0]])
    h, s = best_candidates(scores, heights, min_score=0.5)
    assert h[0] == 20.0 and np.isnan(h[1])
    np.testing.assert_allclose(s, [0.9, 0.3])


# -- the model file --------------------------------------------------------------------------
def test_a_missing_model_file_says_how_to_get_it(tmp_path):
    with pytest.raises(PstrackError, match="pstrack fetch-model blazepose") as e:
        build_segmenter("blazepose", tmp_path / "none.tflite")
    assert "\n" not in str(e.value)


def fake_wheel(path, member: str | None, data: bytes):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr(member or "mediapipe/other.txt", data)
    return path


def test_fetch_from_a_wheel_checks_the_member_and_its_checksum(tmp_path):
    out = tmp_path / "models"
    with pytest.raises(PstrackError, match="SHA-256"):
        model_files.fetch_blazepose(out, fake_wheel(tmp_path / "a.whl", model_files.BLAZEPOSE_MEMBER, b"x"))
    with pytest.raises(PstrackError, match="not in this wheel"):
        model_files.fetch_blazepose(out, fake_wheel(tmp_path / "b.whl", None, b"x"))
    (tmp_path / "c.whl").write_bytes(b"not a zip")
    with pytest.raises(PstrackError, match="not a wheel"):
        model_files.fetch_blazepose(out, tmp_path / "c.whl")
    assert not out.exists() or not any(out.iterdir())


def test_a_given_path_is_never_replaced_by_another_copy(tmp_path):
    assert model_files.find_blazepose(tmp_path / "absent.tflite") is None
    (tmp_path / model_files.BLAZEPOSE_FILE).write_bytes(b"x")
    assert model_files.find_blazepose(tmp_path) == tmp_path / model_files.BLAZEPOSE_FILE


# -- the choice among segmenters -------------------------------------------------------------
def table(iou_prior):
    n = len(iou_prior)
    return PseudoTable.make(np.arange(1, n + 1), np.ones(n), np.ones((n, 4)), np.ones(n), np.ones(n),
                            np.asarray(iou_prior, np.float32))


def test_choose_table_keeps_the_run_that_agrees_with_its_prior():
    name, why = choose_table({"grabcut": table([0.5, 0.6]), "blazepose": table([0.8, 0.7])})
    assert name == "blazepose" and "grabcut 0.550" in why
    assert choose_table({"grabcut": table([0.9, 0.9]), "blazepose": table([0.6, 0.7])})[0] == "grabcut"
    # within 0.005 the pretrained (later) candidate
    assert choose_table({"grabcut": table([0.703]), "blazepose": table([0.700])})[0] == "blazepose"


def test_the_default_is_auto_and_the_suite_sees_no_model_file():
    assert PseudoConfig().segmenter == "auto"
    assert candidate_segmenters(PseudoConfig()) == ("grabcut",)      # conftest hides the model folder


def test_auto_without_the_pretrained_parts_runs_grabcut_alone(monkeypatch):
    monkeypatch.setattr(model_files, "blazepose_available", lambda path=None: False)
    assert candidate_segmenters(PseudoConfig(segmenter="auto")) == ("grabcut",)
    monkeypatch.setattr(model_files, "blazepose_available", lambda path=None: True)
    assert candidate_segmenters(PseudoConfig(segmenter="auto")) == ("grabcut", "blazepose")
    assert candidate_segmenters(PseudoConfig(segmenter="grabcut")) == ("grabcut",)


# -- the backend on rendered people (needs the model file) ----------------------------------------
def synthetic_clip(frames=4, seed=7):
    from pstrack.data.synthetic import SynthConfig, make_scenes

    cfg = SynthConfig(num_seqs=1, num_frames=frames, num_objects=3, seed=seed, width=320, height=256,
                      min_size=0.3, max_size=0.45, noise_sigma=0.0)
    scene = make_scenes(cfg)[0]
    rendered = [scene.render(k) for k in range(1, frames + 1)]
    images, fr, ids, xy, gt = [], [], [], [], []
    for k, f in enumerate(rendered, start=1):
        images.append(f.image)
        for i in np.flatnonzero(f.in_image & (f.visibility > 0.9)):
            x, y, w, h = f.xywh[i]
            fr.append(k)
            ids.append(int(f.ids[i]))
            xy.append([x + w / 2, y + h / 2])
            gt.append([x, y, x + w, y + h])
    pts = PointTable(np.array(fr), np.array(ids), np.array(xy, np.float32), np.ones(len(fr), np.float32),
                     np.zeros(len(fr), np.int64))
    return images, pts, np.array(gt, np.float32)


@needs_model
def test_blazepose_segments_a_rendered_person_at_its_click():
    from pstrack.pseudo.segmenters.base import Prompt

    images, pts, gt = synthetic_clip(frames=1)
    seg = build_segmenter("blazepose", MODEL, threads=1)
    out = seg.segment(images[0], [Prompt(p) for p in pts.xy])
    boxes = np.stack([r.box for r in out])
    iou = iou_pairs(boxes, gt)
    assert np.mean(iou) > 0.6, iou
    assert all(0 < r.score <= 1 for r in out)


@needs_model
def test_tfp_with_blazepose_follows_the_footage_scale_and_contrast():
    import cv2

    from pstrack.pseudo.tfp import TFP

    images, pts, _ = synthetic_clip()
    H, W = images[0].shape[:2]
    variants = {
        "as is": (images, pts, 1),
        "scaled 2x": ([cv2.resize(im, (2 * W, 2 * H), interpolation=cv2.INTER_CUBIC) for im in images],
                      PointTable(pts.frame, pts.id, pts.xy * 2, pts.conf, pts.line), 2),
        "dimmed": ([(im.astype(np.float32) * 0.5).astype(np.uint8) for im in images], pts, 1),
    }
    boxes, models = {}, {}
    for name, (ims, p, s) in variants.items():
        seg = build_segmenter("blazepose", MODEL, threads=1)
        tfp = TFP(seg)
        boxes[name] = tfp.run(lambda k: ims[k - 1], p, W * s, H * s).xyxy / s
        models[name] = seg.height_model
    assert "person height " in summary_line(tfp_summary(tfp))
    for name in ("scaled 2x", "dimmed"):
        iou = iou_pairs(boxes[name], boxes["as is"])
        assert np.mean(iou) > 0.85, (name, iou)
    rows = pts.xy[:, 1]
    np.testing.assert_allclose(models["scaled 2x"].height(2 * rows) / 2, models["as is"].height(rows), rtol=0.15)


def tiny_dataset(root):
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.labels.points import points_path, synthesize_points, write_points

    generate_dataset(root / "data", num_seqs=1, num_frames=3, num_objects=2, width=160, height=128, seed=5,
                     min_size=0.35, max_size=0.45)
    for seq in find_sequences(root / "data"):
        write_points(points_path(root / "points", seq.name), synthesize_points(read_gt(seq), seq.width, seq.height))
    return dict(data=str(root / "data"), points=str(root / "points"), out=str(root / "out"))


def pseudo_lines(caplog, cfg):
    import logging

    from pstrack.pseudo.labelling import pseudo_label

    caplog.clear()
    with caplog.at_level(logging.INFO, logger="pstrack"):
        pseudo_label(cfg, progress=False, overwrite=True)
    return [r.getMessage() for r in caplog.records]


def test_pseudo_says_which_segmenter_it_uses_and_why(tmp_path, caplog, monkeypatch):
    paths = tiny_dataset(tmp_path)
    monkeypatch.setattr(model_files, "blazepose_available", lambda path=None: False)
    lines = pseudo_lines(caplog, PseudoConfig(segmenter="auto", **paths))
    assert "pstrack fetch-model blazepose" in lines[0] and "segmenter grabcut" in lines[0]
    seq_line = next(m for m in lines if m.startswith("pseudo synth-001:"))
    assert "segmenter grabcut (the only candidate)" in seq_line


@needs_model
def test_auto_runs_both_segmenters_and_reports_its_choice(tmp_path, caplog):
    paths = tiny_dataset(tmp_path)
    lines = pseudo_lines(caplog, PseudoConfig(segmenter="auto", segmenter_weights=str(MODEL), segmenter_threads=1,
                                              **paths))
    assert "--segmenter grabcut" in lines[0]
    seq_line = next(m for m in lines if m.startswith("pseudo synth-001:"))
    assert "agreement with the motion prior grabcut " in seq_line and ", blazepose " in seq_line


def test_one_segmenter_for_an_auto_config_is_the_offline_one():
    from pstrack.pseudo.labelling import make_segmenter
    from pstrack.pseudo.segmenters.grabcut import GrabCutSegmenter

    assert isinstance(make_segmenter(PseudoConfig(segmenter="auto", segmenter_weights=str(MODEL or ""))),
                      GrabCutSegmenter)
