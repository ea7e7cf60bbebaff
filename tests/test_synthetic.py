"""Synthetic sequences: determinism, MOTChallenge read-back, exact gt, occlusions, CLI."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.data.synthetic import SynthConfig, generate_dataset, make_scenes
from pstrack.errors import PstrackError

SMALL = dict(num_seqs=2, num_frames=6, num_objects=3, width=96, height=80)


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    a = generate_dataset(tmp_path / "a", seed=7, **SMALL)
    b = generate_dataset(tmp_path / "b", seed=7, **SMALL)
    c = generate_dataset(tmp_path / "c", seed=8, **SMALL)
    assert [d.name for d in a] == [d.name for d in b] == ["synth-001", "synth-002"]
    fa, fb, fc = _files(tmp_path / "a"), _files(tmp_path / "b"), _files(tmp_path / "c")
    assert fa == fb
    assert "synth-001/img1/000006.jpg" in fa and "synth-002/gt/gt.txt" in fa
    assert fa["synth-001/gt/gt.txt"] != fc["synth-001/gt/gt.txt"]
    assert fa["synth-001/img1/000001.jpg"] != fc["synth-001/img1/000001.jpg"]
    # Sequences of one dataset differ from each other too.
    assert fa["synth-001/gt/gt.txt"] != fa["synth-002/gt/gt.txt"]


def test_reads_back_as_motchallenge(tmp_path):
    cfg = dict(SMALL, num_frames=8, num_objects=4)
    generate_dataset(tmp_path, seed=3, fps=30, **cfg)
    seqs = find_sequences(tmp_path)
    assert [s.name for s in seqs] == ["synth-001", "synth-002"]
    assert [s.name for s in find_sequences(tmp_path, seqmap="synth")] == ["synth-001", "synth-002"]
    for seq in seqs:
        assert (seq.num_frames, seq.length, seq.width, seq.height, seq.fps) == (8, 8, 96, 80, 30.0)
        assert seq.frame(8).shape == (80, 96, 3)
        gt = read_gt(seq)
        assert len(gt) > 0 and set(gt.frame) <= set(range(1, 9))
        assert set(gt.id) <= {1, 2, 3, 4}
        assert np.all(gt.score == 1) and np.all(gt.extra[:, 0] == 1)
        vis = gt.extra[:, 1]
        assert np.all((vis >= 0) & (vis <= 1))
        centre = gt.xywh[:, :2] + gt.xywh[:, 2:] / 2
        assert np.all((centre >= 0) & (centre <= [95, 79]))
        assert np.all(gt.xywh[:, 2:] >= 2)
        order = np.lexsort((gt.id, gt.frame))
        assert np.array_equal(order, np.arange(len(gt)))


def test_gt_boxes_are_the_exact_figure_extent_and_depth_order_holds():
    cfg = SynthConfig(num_seqs=1, num_frames=40, num_objects=5, seed=11)
    scene = make_scenes(cfg)[0]
    checked_full = checked_overlap = 0
    for k in range(1, 41, 3):
        fr = scene.render(k, sensor=False)
        for i in range(len(fr.ids)):
            m = fr.mask(i)
            x, y, w, h = fr.xywh[i]
            rows, cols = np.nonzero(m)
            if len(rows):                       # every figure pixel lies inside its box
                assert cols.min() >= x and cols.max() <= x + w - 1
                assert rows.min() >= y and rows.max() <= y + h - 1
            if fr.visibility[i] == 1.0:         # unoccluded and in the image: box is tight
                assert (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1) == (x, y, x + w, y + h)
                checked_full += 1
            vis_px = fr.visible_mask(i)
            assert not np.any(vis_px & ~m)
            if m.sum():
                assert vis_px.sum() / m.sum() >= fr.visibility[i] - 1e-6
            # Seen pixels carry the figure's own colours (noise off).
            pal = scene.figures[i].palette
            seen = fr.image[vis_px].astype(np.int16)
            assert np.all(np.min(np.abs(seen[:, None, :] - np.round(pal[1:])[None]).max(-1), 1) == 0)
            for j in range(len(fr.ids)):        # where two figures overlap, the nearer one is seen
                both = m & fr.mask(j)
                if j != i and both.any():
                    near = i if fr.depth_rank[i] > fr.depth_rank[j] else j
                    assert np.all(fr.owner[both] == near)
                    checked_overlap += 1
    assert checked_full > 0 and checked_overlap > 0


def test_render_is_order_independent_and_limbs_move():
    scene = make_scenes(SynthConfig(num_seqs=1, num_frames=30, num_objects=3, seed=5))[0]
    a = scene.render(20)
    for k in (1, 2, 3):
        scene.render(k)
    b = scene.render(20)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.xywh, b.xywh)
    boxes = np.stack([scene.render(k, sensor=False).xywh for k in range(1, 31)])   # (T, N, 4)
    rel_dw = np.abs(np.diff(boxes[..., 2], axis=0)) / boxes[1:, :, 2]
    assert np.median(rel_dw) > 0.01        # the extent changes non-rigidly frame to frame


def test_default_config_has_crossings_and_occlusions():
    scene = make_scenes(SynthConfig())[0]
    occluded = False
    centres = []
    for k in range(1, scene.num_frames + 1, 2):
        fr = scene.render(k, sensor=False)
        centres.append(fr.xywh[:, 0] + fr.xywh[:, 2] / 2)
        for i in np.flatnonzero(fr.in_image & (fr.visibility < 1)):
            covered = fr.mask(i) & (fr.owner >= 0) & (fr.owner != i)
            occluded |= bool(covered.any())
    assert occluded
    cx = np.stack(centres)                                  # (T, N)
    sign = np.sign(cx[:, :, None] - cx[:, None, :])         # left/right order of each pair
    assert np.any(sign[0] * sign[-1] < 0) or np.any(np.diff(sign, axis=0) != 0)


def test_contrast_and_brightness_change_the_look_not_the_scene():
    def frame(**look):
        return make_scenes(SynthConfig(num_seqs=1, num_frames=5, num_objects=3, seed=5, **look))[0].render(3, sensor=False)

    plain, flat, dim = frame(), frame(contrast=0.5), frame(brightness=0.4)
    assert np.array_equal(frame(contrast=1.0, brightness=1.0).image, plain.image)
    assert np.array_equal(flat.xywh, plain.xywh) and np.array_equal(dim.owner, plain.owner)
    img = plain.image.astype(np.float64)
    assert np.abs(flat.image - (128 + 0.5 * (img - 128))).max() <= 1.0      # the distance to mid-grey halved
    assert np.abs(dim.image - 0.4 * img).max() <= 1.0                       # the whole frame dimmed
    with pytest.raises(PstrackError, match="contrast and brightness"):
        SynthConfig(brightness=0).validate()


def test_bad_settings_raise():
    with pytest.raises(PstrackError, match="width and height"):
        SynthConfig(width=10).validate()
    with pytest.raises(PstrackError, match="unknown synth settings"):
        generate_dataset("/nonexistent-never-written", colour="red")


def test_cli(tmp_path, capsys):
    out = tmp_path / "ds"
    small = ["--length", "3", "--objects", "2", "--width", "64", "--height", "48"]
    assert main(["synth", "--out", str(out), "--seqs", "2", *small]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "seqmaps", "synth-001", "synth-002"]
    assert main(["synth", "--out", str(out), *small]) == 2          # not empty, no --overwrite
    assert "not empty" in capsys.readouterr().err
    (out / "notes.txt").write_text("mine")
    assert main(["synth", "--out", str(out), "--seqs", "1", "--seed", "4", "--overwrite", *small]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "notes.txt", "seqmaps", "synth-001"]
    seqs = find_sequences(out)
    assert len(seqs) == 1 and (seqs[0].width, seqs[0].height, seqs[0].num_frames) == (64, 48, 3)
    assert "seed: 4" in (out / "config.yaml").read_text()
