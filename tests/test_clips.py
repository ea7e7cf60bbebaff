"""Training samples: the letterbox shared with the tracker, label modes, and augmentation
that moves frames, points and boxes together."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from helpers import SHARED_DATA, forbid_gt, write_seqinfo

from pstrack.data.groundtruth import read_gt
from pstrack.data.ranges import parse_frame_range
from pstrack.data.sequence import find_sequences, open_sequence
from pstrack.errors import PstrackError
from pstrack.labels.point_targets import point_labels
from pstrack.labels.pseudo_boxes import read_pseudo
from pstrack.labels.targets import FrameLabels
from pstrack.model.transform import (
    boxes_to_frame,
    boxes_to_input,
    points_to_input,
    prepare_image,
)
from pstrack.train.augment import Augment, augment_sample
from pstrack.train.datasets import (
    build_clip_dataset,
    build_frame_dataset,
    collate_clips,
    collate_frames,
)

COLOURS = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 0)]
BG = 40


def write_marker_sequence(root, name="seq01", frames=3, width=160, height=128):
    """Frames with four solid coloured rectangles (ids 1..4) on a flat dark background, PNG
    (lossless); gt boxes are the rectangles (xywh, 0-based pixel edges)."""
    folder = root / name
    (folder / "img1").mkdir(parents=True)
    (folder / "gt").mkdir()
    rows = []
    for k in range(1, frames + 1):
        img = np.full((height, width, 3), BG, np.uint8)
        for i, col in enumerate(COLOURS):
            x, y, w, h = 8 + 36 * i + 2 * k, 20 + 18 * i, 24, 40
            img[y:y + h, x:x + w] = col
            rows.append(f"{k},{i + 1},{x},{y},{w},{h},1,1,1")
        cv2.imwrite(str(folder / "img1" / f"{k:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    write_seqinfo(folder, name, frames, width, height, im_ext=".png")
    (folder / "gt" / "gt.txt").write_text("\n".join(rows) + "\n")
    return folder


def write_points_and_pseudo(seq, points_dir, pseudo_dir, drop_pseudo=(), failed=()):
    """Points at the gt box centres; pseudo boxes = gt boxes with score 0.8, except the
    (frame, id) pairs in ``drop_pseudo`` (no row) and ``failed`` (score 0)."""
    gt = read_gt(seq)
    points_dir.mkdir(exist_ok=True)
    pseudo_dir.mkdir(exist_ok=True)
    prow, brow = [], []
    for f, i, (x, y, w, h) in zip(gt.frame, gt.id, gt.xywh):
        prow.append(f"{f},{i},{x + w / 2:.2f},{y + h / 2:.2f}")
        if (f, i) in drop_pseudo:
            continue
        score = 0.0 if (f, i) in failed else 0.8
        brow.append(f"{f},{i},{x},{y},{w},{h},{score},0.9,0.7")
    (points_dir / f"{seq.name}.txt").write_text("\n".join(prow) + "\n")
    (pseudo_dir / f"{seq.name}.txt").write_text("\n".join(brow) + "\n")


@pytest.fixture
def marker_seq(tmp_path):
    return open_sequence(write_marker_sequence(tmp_path / "data"))


# -- the letterbox ---------------------------------------------------------------------
def test_prepare_image_marker_lands_under_mapped_point():
    frame = np.zeros((100, 200, 3), np.uint8)
    frame[40:60, 150:170] = 255                      # box (150, 40, 170, 60) in frame pixels
    tensor, scale, pad = prepare_image(frame, (128, 160))
    assert tensor.shape == (3, 128, 160) and tensor.dtype.is_floating_point
    assert float(tensor.min()) >= 0 and float(tensor.max()) <= 1
    assert scale == pytest.approx(0.8) and pad == (0, 24)
    (bx,) = boxes_to_input([[150, 40, 170, 60]], scale, pad)
    img = tensor.numpy().transpose(1, 2, 0)
    inner = img[int(bx[1]) + 1:int(bx[3]) - 1, int(bx[0]) + 1:int(bx[2]) - 1]
    assert inner.min() > 0.95
    assert img[int(bx[1]) - 2, int(bx[0]) - 2].max() < 0.05
    (px,) = points_to_input([[160, 50]], scale, pad)
    assert img[int(px[1]), int(px[0])].min() > 0.95
    assert np.allclose(img[:pad[1]], 114 / 255) and np.allclose(img[-pad[1]:], 114 / 255)   # grey padding
    np.testing.assert_allclose(boxes_to_frame(boxes_to_input([[3, 4, 50, 60]], scale, pad), scale, pad),
                               [[3, 4, 50, 60]], atol=1e-4)


def test_prepare_image_rejects_bad_size_and_input():
    frame = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(PstrackError, match="multiples of 32"):
        prepare_image(frame, (100, 128))
    with pytest.raises(PstrackError, match="RGB uint8"):
        prepare_image(frame.astype(np.float32), (64, 64))


# -- label modes -------------------------------------------------------------------------
def test_point_labels_take_pseudo_boxes_and_scores(marker_seq, tmp_path):
    pts, pse = tmp_path / "points", tmp_path / "pseudo"
    write_points_and_pseudo(marker_seq, pts, pse, drop_pseudo={(1, 2)}, failed={(2, 3)})
    labels = point_labels(marker_seq, pts, pse)
    assert sorted(labels) == [1, 2, 3]
    f1 = labels[1]
    assert list(f1.ids) == [1, 2, 3, 4]
    np.testing.assert_allclose(f1.box_scores, [0.8, 0, 0.8, 0.8])
    np.testing.assert_allclose(f1.boxes[0], [10, 20, 34, 60])
    np.testing.assert_allclose(f1.points[0], [22, 40])
    assert labels[2].box_scores[2] == 0 and labels[3].box_scores.min() == pytest.approx(0.8)
    only2 = point_labels(marker_seq, pts, pse, frame_range=(2, 2))
    assert sorted(only2) == [2]


def test_a_click_tfp_moved_is_replaced_by_its_pseudo_box_centre(marker_seq, tmp_path):
    pts, pse = tmp_path / "points", tmp_path / "pseudo"
    write_points_and_pseudo(marker_seq, pts, pse, failed={(1, 3)})
    rows = (pts / "seq01.txt").read_text().splitlines()
    f, i, x, y = rows[0].split(",")
    rows[0] = f"{f},{i},{float(x) + 6:.2f},{float(y) - 3:.2f}"        # a noisy click, 6.7 px off
    f, i, x, y = rows[1].split(",")
    rows[1] = f"{f},{i},{float(x) + 0.005:.3f},{y}"                  # file rounding only
    f, i, x, y = rows[2].split(",")
    rows[2] = f"{f},{i},{float(x) + 6:.2f},{y}"                      # off, but its box failed
    (pts / "seq01.txt").write_text("\n".join(rows) + "\n")
    f1 = point_labels(marker_seq, pts, pse)[1]
    np.testing.assert_allclose(f1.points[0], [22, 40])                # the box centre
    assert f1.points[1][0] == np.float32(float(rows[1].split(",")[2]))   # the click, exactly
    assert f1.points[2][0] == pytest.approx(float(rows[2].split(",")[2]))


def test_points_mode_errors_name_the_file(marker_seq, tmp_path):
    pts, pse = tmp_path / "points", tmp_path / "pseudo"
    write_points_and_pseudo(marker_seq, pts, pse)
    (pse / "seq01.txt").unlink()
    with pytest.raises(PstrackError, match="no pseudo-box file") as err:
        point_labels(marker_seq, pts, pse)
    assert err.value.path == pse / "seq01.txt"
    (pse / "seq01.txt").write_text("1,1,10,20,24,40,0.8,0.9,0.7\n1,2,10,20,24,40,0.8,0.9\n")
    with pytest.raises(PstrackError, match="at least 9") as err:
        read_pseudo(pse / "seq01.txt")
    assert err.value.line == 2
    (pse / "seq01.txt").write_text("1,1,10,20,24,40,0.8,0.9,0.7\n9,2,10,20,24,40,0.8,0.9,0.7\n")
    with pytest.raises(PstrackError, match="frame 9, which has no image") as err:
        point_labels(marker_seq, pts, pse)
    assert err.value.line == 2
    (pse / "seq01.txt").write_text("1,1,10,20,24,40,0.8,0.9,0.7\n1,1,10,20,24,40,0.8,0.9,0.7\n")
    with pytest.raises(PstrackError, match="duplicate") as err:
        read_pseudo(pse / "seq01.txt")
    assert err.value.line == 2


def test_points_mode_never_reads_gt(tmp_path, monkeypatch):
    data = tmp_path / "data"
    seqs = [open_sequence(write_marker_sequence(data, n)) for n in ("a", "b")]
    pts, pse = tmp_path / "points", tmp_path / "pseudo"
    for s in seqs:
        write_points_and_pseudo(s, pts, pse)
        s.gt_path.unlink()
    forbid_gt(monkeypatch)
    ds = build_frame_dataset(find_sequences(data), "points", (96, 128), pts, pse, progress=False)
    assert len(ds) == 6 and ds.num_ids == 8          # 4 ids in each of 2 sequences
    assert ds.id_classes[("a", 1)] == 0 and ds.id_classes[("b", 4)] == 7
    sample = ds[5]
    assert sorted(sample["ids"].tolist()) == [4, 5, 6, 7]
    monkeypatch.undo()                               # the box baseline does need gt
    with pytest.raises(PstrackError, match="no gt"):
        build_frame_dataset(find_sequences(data), "box", (96, 128), progress=False)


def test_box_mode_uses_gt_centres(marker_seq):
    ds = build_frame_dataset([marker_seq], "box", (128, 160), frame_range="2-3", progress=False)
    assert [it[1] for it in ds.items] == [2, 3]
    s = ds[0]
    b, p = s["boxes"].numpy(), s["points"].numpy()
    np.testing.assert_allclose(p, (b[:, :2] + b[:, 2:]) / 2, atol=1e-4)
    assert s["box_scores"].tolist() == [1, 1, 1, 1]
    tensor, scale, pad = prepare_image(marker_seq.frame(2), (128, 160))
    np.testing.assert_allclose(boxes_to_frame(b, scale, pad)[0], [12, 20, 36, 60], atol=1e-4)


def test_frame_range_parsing():
    assert parse_frame_range("1-397") == (1, 397)
    assert parse_frame_range([5, 9]) == (5, 9)
    assert parse_frame_range(None) is None
    for bad in ("397-1", "0-4", "x", "1-2-3"):
        with pytest.raises(PstrackError, match="frame range"):
            parse_frame_range(bad)


# -- augmentation ------------------------------------------------------------------------
def test_no_augmentation_is_prepare_image(marker_seq):
    ds = build_frame_dataset([marker_seq], "box", (128, 160), progress=False)
    tensor, _, _ = prepare_image(marker_seq.frame(1), (128, 160))
    img = ds[0]["image"]
    assert img.dtype == torch.uint8
    assert torch.equal(img.float().div_(255.0), tensor)        # the trainer's conversion: bit-exact


@pytest.mark.parametrize("aug", [
    Augment(hflip_p=1.0, scale_range=(1.0, 1.0), brightness=0, contrast=0, saturation=0, hue=0),
    Augment(hflip_p=0.0, scale_range=(1.6, 2.2), brightness=0, contrast=0, saturation=0, hue=0),
    Augment(hflip_p=0.5, scale_range=(0.6, 1.4), brightness=0, contrast=0, saturation=0, hue=0),
])
def test_augmented_points_and_boxes_stay_on_their_content(marker_seq, aug):
    ds = build_frame_dataset([marker_seq], "box", (128, 160), augment=aug, seed=3, progress=False)
    colours = {ds.id_classes[("seq01", i + 1)]: np.array(c) for i, c in enumerate(COLOURS)}
    kept = dropped = clipped = 0
    for epoch in range(4):
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            s = ds[i]
            img = s["image"].numpy().transpose(1, 2, 0).astype(int)
            H, W = img.shape[:2]
            dropped += 4 - len(s["ids"])
            for cls, (x, y), box, score in zip(s["ids"].tolist(), s["points"].numpy(), s["boxes"].numpy(),
                                               s["box_scores"].numpy()):
                kept += 1
                assert 0 <= x < W and 0 <= y < H
                assert np.abs(img[int(y), int(x)] - colours[cls]).max() <= 2, "point off its marker"
                x1, y1, x2, y2 = box
                assert 0 <= x1 <= x2 <= W and 0 <= y1 <= y2 <= H
                inner = img[int(np.ceil(y1)) + 1:int(y2) - 1, int(np.ceil(x1)) + 1:int(x2) - 1]
                assert inner.size and np.abs(inner - colours[cls]).max() <= 2, "box off its marker"
                # just outside the box (where inside the canvas) is background or another marker
                for ox, oy in ((x1 - 2, (y1 + y2) / 2), (x2 + 2, (y1 + y2) / 2), ((x1 + x2) / 2, y1 - 2)):
                    if 0 <= ox < W and 0 <= oy < H:
                        assert np.abs(img[int(oy), int(ox)] - colours[cls]).max() > 2, "box too small"
                clipped += int(x1 == 0 or y1 == 0 or x2 == W or y2 == H)
                assert score == 1
    assert kept > 20
    if aug.scale_range[0] > 1.5:
        assert dropped > 0 and clipped > 0          # crops really cut objects out


def test_flip_mirrors_content(marker_seq):
    plain = build_frame_dataset([marker_seq], "box", (128, 160), progress=False)[0]
    aug = Augment(hflip_p=1.0, scale_range=(1, 1), brightness=0, contrast=0, saturation=0, hue=0)
    flipped = build_frame_dataset([marker_seq], "box", (128, 160), augment=aug, progress=False)[0]
    assert np.array_equal(flipped["image"].numpy(), plain["image"].numpy()[:, :, ::-1])
    W = 160
    np.testing.assert_allclose(flipped["points"][:, 0], W - plain["points"][:, 0], atol=1e-4)
    np.testing.assert_allclose(flipped["boxes"][:, 0], W - plain["boxes"][:, 2], atol=1e-4)


def test_colour_jitter_changes_pixels_not_labels(marker_seq):
    geo = dict(hflip_p=0.0, scale_range=(1, 1))
    plain = build_frame_dataset([marker_seq], "box", (128, 160), augment=Augment(
        **geo, brightness=0, contrast=0, saturation=0, hue=0), progress=False)[0]
    jit = build_frame_dataset([marker_seq], "box", (128, 160), augment=Augment(
        **geo, brightness=0.4, contrast=0.4, saturation=0.4, hue=0.05), seed=1, progress=False)[0]
    assert not np.array_equal(plain["image"].numpy(), jit["image"].numpy())
    assert np.array_equal(plain["boxes"].numpy(), jit["boxes"].numpy())


def test_samples_are_deterministic_per_seed_epoch_index(marker_seq):
    ds = build_frame_dataset([marker_seq], "box", (128, 160), augment=Augment(), seed=7, progress=False)
    a = ds[1]
    b = ds[1]
    assert np.array_equal(a["image"].numpy(), b["image"].numpy())
    assert np.array_equal(a["boxes"].numpy(), b["boxes"].numpy())
    ds.set_epoch(1)
    c = ds[1]
    assert not np.array_equal(a["image"].numpy(), c["image"].numpy())
    images, targets, meta = collate_frames([ds[0], ds[1]])
    assert images.shape == (2, 3, 128, 160) and len(targets) == 2 and meta == [("seq01", 1), ("seq01", 2)]


def test_crop_clips_box_and_zeroes_score_of_vanished_box():
    img = np.full((64, 64, 3), BG, np.uint8)
    lab = FrameLabels(np.array([[10, 10], [60, 30]], np.float32), np.array([0, 1]),
                      np.array([[0, 0, 20, 20], [59, 20, 80, 40]], np.float32), np.ones(2, np.float32))
    out_canvas, out = augment_sample(img, lab, (64, 64), (0, 0), None, np.random.default_rng(0))
    assert out.boxes[1].tolist() == [59, 20, 64, 40] and out.box_scores.tolist() == [1, 1]
    lab.boxes[1] = [63.5, 20, 80, 40]                  # only half a pixel visible
    _, out = augment_sample(img, lab, (64, 64), (0, 0), None, np.random.default_rng(0))
    assert out.box_scores.tolist() == [1, 0] and len(out) == 2


# -- clips (the query-based arm) --------------------------------------------------------------
def _frame_affine(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``(a, bx, d, by)`` of ``p = (a x + bx, d y + by)`` from two or more point pairs."""
    a = (p[1, 0] - p[0, 0]) / (q[1, 0] - q[0, 0])
    d = (p[-1, 1] - p[0, 1]) / (q[-1, 1] - q[0, 1])
    return np.array([a, p[0, 0] - a * q[0, 0], d, p[0, 1] - d * q[0, 1]])


def test_clip_frames_share_one_augmentation_and_keep_ids(tmp_path, monkeypatch):
    data = tmp_path / "data"
    seqs = [open_sequence(write_marker_sequence(data, n, frames=7)) for n in ("a", "b")]
    pts, pse = tmp_path / "points", tmp_path / "pseudo"
    for s in seqs:
        write_points_and_pseudo(s, pts, pse)
        s.gt_path.unlink()
    forbid_gt(monkeypatch)
    aug = Augment(hflip_p=0.5, scale_range=(0.7, 1.3), brightness=0, contrast=0, saturation=0, hue=0)
    ds = build_clip_dataset(find_sequences(data), "points", (128, 160), pts, pse, augment=aug, seed=2,
                            clip_length=4, max_interval=2, progress=False)
    assert len(ds) == 2 * (7 - 4 + 1) and ds.num_ids == 8
    colour_of = {ds.frames.id_classes[(n, i + 1)]: np.array(c) for n in ("a", "b") for i, c in enumerate(COLOURS)}
    own = {n: {c for (m, _), c in ds.frames.id_classes.items() if m == n} for n in ("a", "b")}
    maps, intervals = [], set()
    for epoch in range(3):
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            s = ds[i]
            frames = s["frames"]
            assert s["images"].shape == (4, 3, 128, 160) and s["images"].dtype == torch.uint8
            assert len(s["targets"]) == 4 and all(b > a for a, b in zip(frames, frames[1:]))
            gaps = {b - a for a, b in zip(frames, frames[1:])}
            assert len(gaps) == 1 and gaps <= {1, 2}
            intervals |= gaps
            clip_maps = []
            for t, (img, tgt, k) in enumerate(zip(s["images"].numpy(), s["targets"], frames)):
                img = img.transpose(1, 2, 0).astype(int)
                for cls, (x, y) in zip(tgt["ids"].tolist(), tgt["points"].numpy()):
                    assert np.abs(img[int(y), int(x)] - colour_of[cls]).max() <= 2, "point off its marker"
                # each class sits on its own marker colour (above), so an object keeps its identity
                # in every frame; and the classes are those of the clip's sequence
                assert set(tgt["ids"].tolist()) <= own[s["seq"]]
                fd = ds.frames
                j = fd.items.index((s["seq"], k))
                src = fd.labels[j]
                keep = np.isin(src.ids, tgt["ids"].numpy())
                if keep.sum() >= 2:
                    clip_maps.append(_frame_affine(src.points[keep], tgt["points"].numpy()))
            assert len(clip_maps) >= 2
            np.testing.assert_allclose(clip_maps, np.repeat(clip_maps[:1], len(clip_maps), 0), atol=1e-3)
            maps.append(clip_maps[0])
    maps = np.array(maps)
    assert (maps[:, 0] < 0).any() and (maps[:, 0] > 0).any()          # flipped and unflipped clips
    assert len(np.unique(np.round(np.abs(maps[:, 0]), 3))) > 3        # zoom differs between clips
    assert intervals == {1, 2}
    images, targets, meta = collate_clips([ds[0], ds[5]])
    assert images.shape == (2, 4, 3, 128, 160) and len(targets) == 2 and len(targets[1]) == 4
    assert meta[0][0] == "a" and meta[1][0] == "b"


def test_clip_colour_jitter_is_shared_and_short_sequences_warn(marker_seq):
    from pstrack.errors import PstrackWarning

    jitter = Augment(hflip_p=0.0, scale_range=(1, 1), brightness=0.4, contrast=0, saturation=0.4, hue=0.05)
    ds = build_clip_dataset([marker_seq], "box", (128, 160), augment=jitter, seed=1, clip_length=3,
                            max_interval=1, progress=False)
    assert len(ds) == 1
    pixels = []
    for epoch in range(3):
        ds.set_epoch(epoch)
        images = ds[0]["images"].numpy()
        # a background pixel (no marker in any frame) is jittered alike in all frames
        corner = images[:, :, 120, 150]
        assert (corner == corner[0]).all()
        # and so is each marker's colour, under its point in each frame
        under = [{c: tuple(img[:, int(y), int(x)]) for c, (x, y) in zip(t["ids"].tolist(), t["points"].numpy())}
                 for img, t in zip(images, ds[0]["targets"])]
        assert under[1] == under[0] == under[2] and len(set(under[0].values())) == 4
        pixels.append((tuple(corner[0]),) + tuple(under[0].values()))
    assert len(set(pixels)) == 3                                     # a new draw each epoch
    with pytest.warns(PstrackWarning, match="fewer than clip_length=4"), pytest.raises(PstrackError, match="no sequence"):
        build_clip_dataset([marker_seq], "box", (128, 160), clip_length=4, progress=False)


@pytest.mark.skipif(not (SHARED_DATA / "TUD-Campus").is_dir(), reason="../shared/data is absent")
def test_video_sequence_frames_cached_resized():
    (seq,) = find_sequences(SHARED_DATA / "TUD-Campus")
    ds = build_frame_dataset([seq], "box", (288, 384), frame_range=(1, 6), progress=False)
    assert len(ds) == 6 and ds.images[0].shape == (288, 384, 3)
    tensor, scale, pad = prepare_image(seq.frame(3), (288, 384))
    assert np.array_equal(ds[2]["image"].numpy(), np.round(tensor.numpy() * 255).astype(np.uint8))
    assert ds.num_ids == len({int(i) for i in read_gt(seq).select(read_gt(seq).frame <= 6).id})


def test_frames_read_on_demand_equal_the_cached_ones(tmp_path):
    """``cache_frames=False`` (large datasets) gives the same samples as the in-memory cache."""
    from helpers import make_sequence

    from pstrack.data.sequence import open_sequence
    from pstrack.train.datasets import LazyFrames, build_frame_dataset

    seq = open_sequence(make_sequence(tmp_path, frames=4, width=64, height=48))
    cached = build_frame_dataset([seq], "box", (64, 96), augment=Augment(), seed=3, progress=False)
    lazy = build_frame_dataset([seq], "box", (64, 96), augment=Augment(), seed=3, progress=False,
                               cache_frames=False)
    assert isinstance(lazy.images, LazyFrames) and not isinstance(cached.images, LazyFrames)
    assert len(lazy) == len(cached) == 4
    for i in range(4):
        a, b = cached[i], lazy[i]
        assert torch.equal(a["image"], b["image"]) and torch.equal(a["boxes"], b["boxes"])
