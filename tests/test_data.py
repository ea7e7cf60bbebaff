"""Sequences, MOT files and point labels: real data read right, bad input named clearly."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest
from helpers import SHARED_DATA, make_sequence, write_seqinfo

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.motio import read_mot
from pstrack.data.sequence import find_sequences, open_sequence
from pstrack.errors import PstrackError, PstrackWarning
from pstrack.labels.points import (
    PointTable,
    read_points,
    synthesize_points,
    write_points,
)

needs_data = pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="../shared/data is absent")


# -- real sequences -------------------------------------------------------------------
@needs_data
@pytest.mark.parametrize("name,frames,size,boxes", [
    ("PETS09-S2L1", 795, (576, 768), 4476),
    ("TUD-Campus", 71, (480, 640), 359),
])
def test_video_sequences(name, frames, size, boxes):
    (seq,) = find_sequences(SHARED_DATA / name)
    assert seq.name == name and seq.num_frames == frames == seq.length
    assert (seq.height, seq.width) == size
    last = seq.frame(frames)
    assert last.shape == (*size, 3) and last.dtype == np.uint8
    first = seq.frame(1)                       # backwards: cached, not re-decoded
    assert first.shape == (*size, 3)
    assert not np.array_equal(first, last)
    assert len(read_gt(seq)) == boxes


@needs_data
def test_mot17_mini_layout_and_seqlength_warning():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PstrackWarning)
        seqs = find_sequences(SHARED_DATA / "MOT17-mini")
    assert any("seqLength=600 but 4 frames" in str(w.message) for w in caught)
    counts = {s.name: s.num_frames for s in seqs}
    assert counts == {"MOT17-02-FRCNN": 4, "MOT17-04-FRCNN": 8, "MOT17-05-FRCNN": 6, "MOT17-09-FRCNN": 4,
                      "MOT17-10-FRCNN": 5, "MOT17-11-FRCNN": 7, "MOT17-13-FRCNN": 5}
    assert sum(counts.values()) == 39
    by = {s.name: s for s in seqs}
    assert by["MOT17-05-FRCNN"].frame(6).shape == (480, 640, 3)
    assert by["MOT17-02-FRCNN"].frame(1).shape == (1080, 1920, 3)
    # one call also finds them by split
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PstrackWarning)
        assert [s.name for s in find_sequences(SHARED_DATA / "MOT17-mini", split="train")] == sorted(counts)


def test_frames_from_img1_any_padding_and_ext(tmp_path):
    folder = make_sequence(tmp_path, pad=8, ext=".png")
    seq = open_sequence(folder)
    assert seq.frame_numbers == [1, 2, 3, 4, 5]
    img = seq.frame(3)
    assert img.shape == (48, 64, 3)
    assert img[15, 10].tolist() == [255, 255, 255]       # the square (frame 3 spans x 8..17)


def test_rgb_channel_order(tmp_path):
    folder = make_sequence(tmp_path, ext=".png")
    img = open_sequence(folder).frame(1)
    # the writer put the gradient in BGR channel 0 (blue); read as RGB it is channel 2
    assert img[40, 63, 2] > 200 and img[40, 63, 0] == 0


def test_video_in_folder_and_bare_video(tmp_path):
    folder = make_sequence(tmp_path, video=True, frames=6)
    seq = open_sequence(folder)
    assert seq.num_frames == 6 and seq.frame(6).shape == (48, 64, 3)
    bare = open_sequence(folder / "seq01.avi")
    assert bare.gt_path is None and bare.num_frames == 6


def test_image_folder_is_a_sequence(tmp_path):
    d = tmp_path / "shots"
    d.mkdir()
    for i, name in enumerate(["b.jpg", "a.jpg", "c.jpg"]):
        cv2.imwrite(str(d / name), np.full((20, 30, 3), 40 * i, np.uint8))
    (seq,) = find_sequences(d)
    assert seq.num_frames == 3 and seq.gt_path is None and (seq.height, seq.width) == (20, 30)


def test_dataset_root_with_splits_and_seqmap(tmp_path):
    make_sequence(tmp_path / "train", "a")
    make_sequence(tmp_path / "train", "b")
    make_sequence(tmp_path / "val", "c")
    assert [s.name for s in find_sequences(tmp_path)] == ["a", "b", "c"]
    assert [s.name for s in find_sequences(tmp_path, split="val")] == ["c"]
    (tmp_path / "seqmaps").mkdir()
    (tmp_path / "seqmaps" / "mini.txt").write_text("name\nb\n")
    assert [s.name for s in find_sequences(tmp_path, seqmap="mini")] == ["b"]


def test_video_cache_is_bounded(tmp_path, monkeypatch):
    import pstrack.data.sequence as sequence

    monkeypatch.setenv("PSTRACK_FRAME_CACHE_MB", str(2 * 48 * 64 * 3 / 2 ** 20))
    monkeypatch.setattr(sequence, "_SHARED_CACHE", None)       # a new cache under that budget
    seq = open_sequence(make_sequence(tmp_path, video=True, frames=6))
    for k in range(1, 7):
        seq.frame(k)
    assert len(seq._cache._items) == 2
    assert seq.frame(1).shape == (48, 64, 3)     # evicted frame decodes again


def test_a_sequence_gone_takes_its_frames_out_of_the_shared_cache(tmp_path, monkeypatch):
    import gc

    import pstrack.data.sequence as sequence

    monkeypatch.setattr(sequence, "_SHARED_CACHE", None)
    keep = open_sequence(make_sequence(tmp_path, "keep", frames=3))
    gone = open_sequence(make_sequence(tmp_path, "gone", frames=3))
    for k in (1, 2, 3):
        keep.frame(k), gone.frame(k)
    cache = sequence.shared_frame_cache()
    assert cache.nbytes == 6 * 48 * 64 * 3
    del gone
    gc.collect()
    # nothing could read them again (a sequence opened anew gets a new key)
    assert cache.nbytes == 3 * 48 * 64 * 3 and len(cache._items) == 3
    assert keep.frame(2) is cache.get((keep._key, 2))


# -- points -----------------------------------------------------------------------------
def test_points_are_exact_centres(tmp_path):
    gt = read_mot(make_sequence(tmp_path) / "gt" / "gt.txt")
    pts = synthesize_points(gt, 64, 48)
    assert np.allclose(pts.xy[:, 0], gt.xywh[:, 0] + 5) and np.allclose(pts.xy[:, 1], 15)
    assert pts.id.tolist() == [1] * 5 and pts.frame.tolist() == [1, 2, 3, 4, 5]


def test_points_skip_conf_zero_rows(tmp_path):
    rows = ["1,1,10,10,10,10,1,1,1", "1,2,30,10,10,10,0,1,1"]
    gt = read_mot(make_sequence(tmp_path, frames=1, gt_rows=rows) / "gt" / "gt.txt")
    assert synthesize_points(gt, 64, 48).id.tolist() == [1]


def test_point_noise_mean_and_std():
    n = 20000
    from pstrack.data.motio import MotTable
    gt = MotTable(np.arange(1, n + 1), np.ones(n, int), np.tile([[400, 300, 20, 40]], (n, 1)).astype(np.float32),
                  np.ones(n, np.float32), np.zeros((n, 0)), np.arange(1, n + 1))
    pts = synthesize_points(gt, 1000, 800, noise_sigma=8.0, rng=np.random.default_rng(1))
    err = pts.xy - np.array([410, 320])
    assert np.all(np.abs(err.mean(0)) < 0.2)
    assert np.all(np.abs(err.std(0) - 8.0) < 0.2)
    again = synthesize_points(gt, 1000, 800, noise_sigma=8.0, rng=np.random.default_rng(1))
    assert np.array_equal(pts.xy, again.xy)


def test_noisy_points_clipped_into_image():
    from pstrack.data.motio import MotTable
    n = 500
    gt = MotTable(np.arange(1, n + 1), np.ones(n, int), np.tile([[0, 0, 4, 4]], (n, 1)).astype(np.float32),
                  np.ones(n, np.float32), np.zeros((n, 0)), np.arange(1, n + 1))
    pts = synthesize_points(gt, 50, 40, noise_sigma=30, rng=np.random.default_rng(0))
    assert pts.xy.min() >= 0 and pts.xy[:, 0].max() <= 49 and pts.xy[:, 1].max() <= 39


def test_points_roundtrip_with_confidence(tmp_path):
    pts = PointTable.make([2, 1], [5, 3], [[1.5, 2.25], [10, 20]], conf=[0.5, 1.0])
    write_points(tmp_path / "p.txt", pts)
    back = read_points(tmp_path / "p.txt", 64, 48)
    assert back.frame.tolist() == [1, 2] and back.id.tolist() == [3, 5]
    assert np.allclose(back.xy, [[10, 20], [1.5, 2.25]]) and np.allclose(back.conf, [1.0, 0.5])


def test_points_command(tmp_path, capsys):
    make_sequence(tmp_path / "data")
    assert main(["points", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "pts")]) == 0
    out = capsys.readouterr().out
    assert "5 points" in out and "annotation cost" in out
    assert (tmp_path / "pts" / "seq01.txt").read_text().splitlines()[0] == "1,1,11.00,15.00"


def test_points_every_k_keeps_keyframes(tmp_path):
    make_sequence(tmp_path / "data", frames=7)
    main(["points", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "pts"), "--every", "3"])
    assert read_points(tmp_path / "pts" / "seq01.txt").frame.tolist() == [1, 4, 7]


# -- bad input: one clear line naming file and line, exit 2 ------------------------------
def _fails(capsys, argv, *needles):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err


def test_malformed_gt_line(tmp_path, capsys):
    rows = ["1,1,10,10,10,10,1,1,1", "2,1,10,ten,10,10,1,1,1"]
    make_sequence(tmp_path, frames=2, gt_rows=rows)
    _fails(capsys, ["points", "--data", str(tmp_path), "--out", str(tmp_path / "p")], "gt.txt:2", "not a number")


def test_short_gt_line(tmp_path, capsys):
    make_sequence(tmp_path, frames=2, gt_rows=["1,1,10,10,10,10,1", "2,1,10"])
    _fails(capsys, ["points", "--data", str(tmp_path), "--out", str(tmp_path / "p")], "gt.txt:2", "at least 6")


def test_missing_seqinfo_key(tmp_path, capsys):
    folder = make_sequence(tmp_path)
    write_seqinfo(folder, "seq01", 5, 64, 48, drop="imWidth")
    _fails(capsys, ["points", "--data", str(tmp_path), "--out", str(tmp_path / "p")], "seqinfo.ini", "'imWidth'")


def test_labelled_frame_without_image(tmp_path, capsys):
    rows = [f"{k},1,10,10,10,10,1,1,1" for k in (1, 2, 9)]
    make_sequence(tmp_path, frames=3, gt_rows=rows)
    _fails(capsys, ["points", "--data", str(tmp_path), "--out", str(tmp_path / "p")], "gt.txt:3", "frame 9")


def test_points_row_without_image(tmp_path):
    folder = make_sequence(tmp_path, frames=3)
    (tmp_path / "pts").mkdir()
    (tmp_path / "pts" / "seq01.txt").write_text("1,1,5,5\n4,1,5,5\n")
    from pstrack.labels.points import load_sequence_points
    with pytest.raises(PstrackError, match=r"seq01.txt:2: .*frame 4"):
        load_sequence_points(tmp_path / "pts", open_sequence(folder))


def test_point_outside_image(tmp_path):
    p = tmp_path / "p.txt"
    p.write_text("1,1,5,5\n1,2,70,5\n")
    with pytest.raises(PstrackError, match=r"p.txt:2: point \(70, 5\) lies outside the 64x48 image"):
        read_points(p, 64, 48)


def test_malformed_points_line(tmp_path):
    p = tmp_path / "p.txt"
    p.write_text("1,1,5,5\n\n2,1,5\n")
    with pytest.raises(PstrackError, match=r"p.txt:3: malformed points line"):
        read_points(p)


def test_unreadable_frame(tmp_path):
    folder = make_sequence(tmp_path, frames=3)
    (folder / "img1" / "000002.jpg").write_bytes(b"not a jpeg")
    seq = open_sequence(folder)
    with pytest.raises(PstrackError, match=r"000002.jpg: frame 2: unreadable frame image"):
        seq.frame(2)


def test_unreadable_video(tmp_path, capsys):
    folder = tmp_path / "vid"
    folder.mkdir()
    write_seqinfo(folder, "vid", 5, 64, 48)
    (folder / "vid.mp4").write_bytes(b"\x00" * 1000)
    _fails(capsys, ["points", "--data", str(folder), "--out", str(tmp_path / "p")], "vid.mp4", "unreadable video")


def test_frame_size_disagrees_with_seqinfo(tmp_path):
    folder = make_sequence(tmp_path)
    write_seqinfo(folder, "seq01", 5, 100, 48)
    with pytest.raises(PstrackError, match=r"frame 1: frame is 64x48 but seqinfo declares 100x48"):
        open_sequence(folder).frame(1)


def test_empty_dataset_root(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    _fails(capsys, ["points", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "p")],
           "empty", "no sequence")


def test_seqlength_mismatch_is_a_warning(tmp_path):
    folder = make_sequence(tmp_path, frames=3)
    write_seqinfo(folder, "seq01", 10, 64, 48)
    with pytest.warns(PstrackWarning, match=r"seqLength=10 but 3 frames were found"):
        seq = open_sequence(folder)
    assert seq.num_frames == 3


def test_the_frame_cache_stays_bounded_across_many_sequences(tmp_path, monkeypatch):
    import pstrack.data.sequence as sequence

    monkeypatch.setenv("PSTRACK_FRAME_CACHE_MB", str(5 * 64 * 48 * 3 / 2 ** 20))   # five 64x48 frames
    monkeypatch.setattr(sequence, "_SHARED_CACHE", None)
    seqs = [open_sequence(make_sequence(tmp_path / f"s{i}", frames=4, width=64, height=48)) for i in range(6)]
    for s in seqs:
        for k, img in s:
            assert img.shape == (48, 64, 3)
    cache = sequence.shared_frame_cache()
    assert all(s._cache is cache for s in seqs)
    assert 0 < cache.nbytes <= 5 * 64 * 48 * 3                 # 24 frames read, at most 5 kept
    first, last = seqs[0], seqs[-1]
    assert cache.get((last._key, 4)) is not None and cache.get((first._key, 1)) is None
    np.testing.assert_array_equal(first.frame(1), first.frame(1))   # evicted frames decode again


def test_atomic_writes_give_ordinary_file_permissions(tmp_path):
    import os
    import stat

    from pstrack.fsutil import atomic_save, atomic_write_text

    umask = os.umask(0o022)
    try:
        a = atomic_write_text(tmp_path / "a.txt", "x")
        b = atomic_save(tmp_path / "b.bin", lambda tmp: open(tmp, "wb").close())
    finally:
        os.umask(umask)
    assert stat.S_IMODE(os.stat(a).st_mode) == stat.S_IMODE(os.stat(b).st_mode) == 0o644
