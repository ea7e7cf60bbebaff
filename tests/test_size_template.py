"""Person-size template (pstrack.pseudo.size_template): features, fit, height estimate,
file round trip, and TFP's choice of where the priors' sizes come from."""

from __future__ import annotations

import numpy as np
import pytest
from test_scene_prior import _people

from pstrack.labels.points import PointTable
from pstrack.pseudo import size_template as st
from pstrack.pseudo.segmenters.base import Segmenter, SegResult
from pstrack.pseudo.tfp import TFP, TFPConfig


def _figure(img, cx, cy, h, shade):
    """Draw a stick person of box height ``h`` (pixels) centred at ``(cx, cy)``."""
    import cv2

    top = cy - h / 2
    p = lambda x, y: (int(round(x)), int(round(y)))
    cv2.circle(img, p(cx, top + 0.08 * h), max(1, int(0.08 * h)), shade, -1)
    cv2.rectangle(img, p(cx - 0.15 * h, top + 0.17 * h), p(cx + 0.15 * h, top + 0.55 * h), shade, -1)
    cv2.rectangle(img, p(cx - 0.13 * h, top + 0.55 * h), p(cx - 0.03 * h, top + h), shade, -1)
    cv2.rectangle(img, p(cx + 0.03 * h, top + 0.55 * h), p(cx + 0.13 * h, top + h), shade, -1)


def _frames(n, seed):
    """``n`` frames (240 x 400 RGB) with three figures each: ``[(image, centres, heights)]``."""
    import cv2

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        bg = cv2.GaussianBlur(rng.integers(90, 170, (240, 400)).astype(np.uint8), (0, 0), 3)
        img = np.dstack([bg] * 3).copy()
        hs = rng.uniform(50, 130, 3)
        cs = np.stack([np.array([70, 200, 330]) + rng.uniform(-10, 10, 3), rng.uniform(80, 160, 3)], 1)
        for (cx, cy), h in zip(cs, hs):
            _figure(img, cx, cy, h, tuple(int(v) for v in rng.integers(0, 50, 3)))
        out.append((img, cs, hs))
    return out


def test_features_are_the_hog_layout_and_deterministic():
    patch = np.random.default_rng(0).integers(0, 255, (st.PATCH_H, st.PATCH_W)).astype(np.uint8)
    f = st.hog_features(patch)
    assert f.shape == (st.feature_size(),) == (3780,)
    assert np.all(np.isfinite(f)) and f.max() <= 1.0
    np.testing.assert_array_equal(f, st.hog_features(patch.copy()))
    grid = st.height_grid(600, 16, 0.9, 1.1)
    assert grid[0] == 16 and grid[-1] >= 0.9 * 600 and np.all(np.diff(np.log(grid)) == pytest.approx(np.log(1.1)))


def test_a_template_fitted_on_some_frames_finds_the_heights_on_others(tmp_path):
    train = [(img, c, h, np.ones(len(h))) for img, c, h in _frames(10, 0)]
    t = st.fit_size_template(train, aspects=np.full(30, 0.35))
    assert t.n_positives == 60 and t.aspect == pytest.approx(0.35)          # 30 boxes + mirrors
    est, true = [], []
    for img, c, h in _frames(6, 1):
        est.append(st.estimate_heights(t, img, c))
        true.append(h)
    ratio = np.concatenate(est) / np.concatenate(true)
    assert np.mean(np.abs(np.log(ratio)) < np.log(1.2)) >= 0.8, ratio       # within 20 %
    # without training, a blank template cannot know: the estimates are not the heights
    blank = st.SizeTemplate(np.zeros(st.feature_size(), np.float32), 0.0)
    r0 = np.concatenate([st.estimate_heights(blank, img, c) for img, c, _ in _frames(6, 1)]) / np.concatenate(true)
    assert np.mean(np.abs(np.log(r0)) < np.log(1.2)) < 0.5
    # round trip through a file; a file that is not a template is refused by name
    path = t.save(tmp_path / "t.npz")
    back = st.load_size_template(path)
    np.testing.assert_array_equal(back.weights, t.weights)
    assert (back.bias, back.margin, back.aspect, back.n_positives) == (t.bias, t.margin, t.aspect, t.n_positives)
    bad = tmp_path / "bad.npz"
    bad.write_text("not a template")
    with pytest.raises(ValueError, match="bad.npz: not a size template"):
        st.load_size_template(bad)
    with pytest.raises(ValueError, match="at least one box"):
        st.fit_size_template([(train[0][0], train[0][1], train[0][2], np.zeros(3))])


class HalfHeightSegmenter(Segmenter):
    """Masks of a fixed size whatever the person (GrabCut following its seed), or, with
    ``scene=True``, of the scene height at the point's row (h = 20 + 0.3 row); a box
    prompt comes back as it is."""

    name = "fixed"

    def __init__(self, scene=False):
        self.scene = scene

    def segment(self, image, prompts):
        out = []
        for p in prompts:
            if p.box is not None:
                out.append(SegResult(np.asarray(p.box, np.float32), 0.9))
                continue
            x, y = p.point
            h = 20 + 0.3 * y if self.scene else 30.0
            out.append(SegResult(np.array([x - 0.2 * h, y - h / 2, x + 0.2 * h, y + h / 2], np.float32), 0.9))
        return out


@pytest.mark.parametrize("scene,source,expect", [(False, "auto", "template"), (True, "auto", "mask"),
                                                 (True, "template", "template"), (False, "mask", "mask")])
def test_tfp_takes_sizes_from_the_template_where_the_masks_do_not_follow_the_scene(monkeypatch, scene,
                                                                                    source, expect):
    pts = _people(frames=10)
    img = lambda k: np.zeros((600, 800, 3), np.uint8)
    # the template's answer: 2.5 x (the row / 10) pixels tall (a stand-in for a fitted one)
    monkeypatch.setattr(st, "estimate_heights", lambda t, image, c: 2.5 * np.asarray(c)[:, 1] / 10)
    template = st.SizeTemplate(np.zeros(st.feature_size(), np.float32), 0.0, aspect=0.4)
    tfp = TFP(HalfHeightSegmenter(scene), TFPConfig(negatives=False, size_source=source, width_scale=1.0), template)
    table = tfp.run(img, pts, 800, 600)
    assert tfp.size_source_used == expect
    h = table.xywh[:, 3]
    rows = pts.sorted().xy[:, 1]
    if expect == "template":
        np.testing.assert_allclose(h, 0.25 * rows, rtol=0.05)
        np.testing.assert_allclose(table.xywh[:, 2] / h, 0.4, rtol=0.05)
    else:
        np.testing.assert_allclose(h, 20 + 0.3 * rows if scene else 30.0, rtol=0.05)
    # without a template, TFP never asks for one
    plain = TFP(HalfHeightSegmenter(scene), TFPConfig(negatives=False, size_source=source, width_scale=1.0))
    plain.run(img, pts, 800, 600)
    assert plain.size_source_used == "mask"
    with pytest.raises(ValueError, match="size_source"):
        TFPConfig(size_source="guess")


def test_pseudo_config_refuses_a_file_that_is_not_a_template(tmp_path):
    from pstrack.errors import PstrackError
    from pstrack.pseudo.labelling import PseudoConfig, load_template

    bad = tmp_path / "t.npz"
    bad.write_bytes(b"\x00" * 10)
    with pytest.raises(PstrackError, match="not a size template"):
        load_template(PseudoConfig(size_template=str(bad)))
    assert load_template(PseudoConfig()) is None


def test_cli_fits_a_template_on_pseudo_boxes_and_pseudo_uses_it(tmp_path, capsys):
    from pstrack.cli import main
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.labels.points import points_path, synthesize_points, write_points

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=6, num_objects=3, width=160, height=120, seed=1)
    for seq in find_sequences(tmp_path / "data"):
        write_points(points_path(tmp_path / "points", seq.name), synthesize_points(read_gt(seq), seq.width, seq.height))
    d, p = str(tmp_path / "data"), str(tmp_path / "points")
    assert main(["pseudo", "--data", d, "--points", p, "--out", str(tmp_path / "pseudo"), "--quiet"]) == 0
    assert main(["size-template", "--data", d, "--pseudo", str(tmp_path / "pseudo"),
                 "--template", str(tmp_path / "t.npz"), "--max-frames", "4"]) == 0
    t = st.load_size_template(tmp_path / "t.npz")
    assert t.n_positives > 0 and 0.1 < t.aspect < 2
    capsys.readouterr()
    assert main(["pseudo", "--data", d, "--points", p, "--out", str(tmp_path / "pseudo2"), "--quiet",
                 "--size-template", str(tmp_path / "t.npz")]) == 0
    assert "box sizes from the" in capsys.readouterr().out
    # a folder without pseudo boxes: one line naming it, exit 2
    assert main(["size-template", "--data", d, "--pseudo", str(tmp_path / "none"), "--template",
                 str(tmp_path / "u.npz")]) == 2
    assert "no sequence of the dataset has a pseudo-box file" in capsys.readouterr().err


@pytest.mark.parametrize("scene,expect", [(True, "smooth"), (False, "mean")])
def test_centre_fusion_auto_smooths_with_the_masks_only_where_they_follow_the_scene(scene, expect):
    rng = np.random.default_rng(0)
    pts = _people(frames=20)
    noisy = PointTable.make(pts.frame, pts.id, pts.xy + rng.normal(0, 6, pts.xy.shape))
    img = lambda k: np.zeros((600, 800, 3), np.uint8)
    tfp = TFP(HalfHeightSegmenter(scene), TFPConfig(negatives=False, centre_fusion="auto"))
    tfp.run(img, noisy, 800, 600)
    assert tfp.denoised and tfp.centre_fusion_used == expect
    exact = TFP(HalfHeightSegmenter(scene), TFPConfig(negatives=False, centre_fusion="auto"))
    exact.run(img, pts, 800, 600)
    assert not exact.denoised and exact.centre_fusion_used is None


def test_records_without_a_template_do_not_name_the_size_settings(tmp_path):
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.pseudo.labelling import PseudoConfig, sequence_record

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=3, num_objects=2, width=64, height=48, seed=1)
    seq = find_sequences(tmp_path / "data")[0]
    plain = sequence_record(PseudoConfig(points=str(tmp_path)), seq)["settings"]
    assert "size_source" not in plain and "size_template" not in plain
    t = st.SizeTemplate(np.zeros(st.feature_size(), np.float32), 0.0).save(tmp_path / "t.npz")
    with_t = sequence_record(PseudoConfig(points=str(tmp_path), size_template=str(t)), seq)["settings"]
    assert with_t["size_source"] == "auto" and len(with_t["size_template"]) == 64      # the file's sha256
