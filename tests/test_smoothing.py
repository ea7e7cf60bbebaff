"""Smoothing each track's boxes over time (pstrack.track.smoothing): the boxes written, where
it applies (validation's linking, track_dataset, ``pstrack track --smooth-seconds``, the
pipeline's ``smooth_seconds``) and what it leaves alone."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.track.smoothing import check_smooth_seconds, smooth_track_boxes


def test_a_straight_track_is_kept_and_jitter_is_averaged_away():
    # track 1 walks right at 5 px per frame, its width jittering by +-2 px; track 2 stands
    frames = np.arange(1, 12)
    jitter = np.where(frames % 2, 2.0, -2.0)
    walker = np.stack([5.0 * frames, 0 * frames, 5.0 * frames + 20 + jitter, 0 * frames + 40], 1)
    still = np.tile([100.0, 0, 110, 30], (len(frames), 1))
    frame = np.concatenate([frames, frames])
    ids = np.repeat([1, 2], len(frames))
    xyxy = np.concatenate([walker, still]).astype(np.float32)
    out = smooth_track_boxes(frame, ids, xyxy, sigma_frames=1.0)
    assert out.shape == xyxy.shape and out.dtype == np.float32
    # straight motion is kept everywhere, at the track's ends too; the jitter shrinks inside
    inner = (frames >= 4) & (frames <= 8)
    np.testing.assert_allclose(out[:11, 0], walker[:, 0], atol=1e-4)
    np.testing.assert_allclose(out[:11, 1], 0.0, atol=1e-4)
    width = out[:11, 2] - out[:11, 0]
    assert np.abs(width[inner] - 20).max() < 0.5 * np.abs(jitter).max()
    # another track is never mixed in; a box more than 3 sigma away counts for nothing
    np.testing.assert_allclose(out[11:], still, atol=1e-5)
    far = smooth_track_boxes(np.array([1, 2, 9]), np.array([4, 4, 4]),
                             np.array([[0, 0, 10, 10], [2, 0, 12, 10], [50, 0, 60, 10]], np.float32), 2.0)
    np.testing.assert_allclose(far[2], [50, 0, 60, 10])
    np.testing.assert_allclose(far[:2], [[0, 0, 10, 10], [2, 0, 12, 10]], atol=1e-4)   # a line through two
    # a weighted mean would pull a track's last box back towards its inside; the line does not,
    # across a gap too
    gap = np.array([1, 2, 3, 4, 7, 8])
    moving = np.stack([10.0 * gap, 0 * gap, 10.0 * gap + 20, 0 * gap + 40], 1).astype(np.float32)
    np.testing.assert_allclose(smooth_track_boxes(gap, np.ones(6), moving, 3.0), moving, atol=1e-3)
    # 0 frames: the boxes as given; any row order gives the same boxes row for row
    np.testing.assert_array_equal(smooth_track_boxes(frame, ids, xyxy, 0.0), xyxy)
    order = np.random.default_rng(0).permutation(len(frame))
    np.testing.assert_allclose(smooth_track_boxes(frame[order], ids[order], xyxy[order], 1.0), out[order], atol=1e-4)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="track 3 has two boxes in one frame"):
        smooth_track_boxes(np.array([5, 5]), np.array([3, 3]), np.zeros((2, 4)), 1.0)
    with pytest.raises(ValueError, match=">= 0 frames"):
        smooth_track_boxes(np.array([5]), np.array([3]), np.zeros((1, 4)), -1.0)
    for bad in (-0.1, True, "0.2", float("nan")):
        with pytest.raises(ValueError, match="number of seconds >= 0"):
            check_smooth_seconds(bad)
    assert smooth_track_boxes(np.zeros(0), np.zeros(0), np.zeros((0, 4)), 2.0).shape == (0, 4)


def test_validation_links_with_the_boxes_smoothed():
    """The width is in seconds: the same setting smooths over more frames at a higher frame
    rate; the tracks keep their frames and IDs."""
    from helpers import walker_missed

    from pstrack.eval.validation import link

    dets, _ = walker_missed()
    plain = link(dets, 25.0, {}, fill_gaps=5)
    smooth = link(dets, 25.0, {}, fill_gaps=5, smooth_seconds=0.08)          # 2 frames at 25 fps
    assert smooth.frame.tolist() == plain.frame.tolist() and smooth.id.tolist() == plain.id.tolist()
    xyxy = plain.xywh.astype(np.float64)
    xyxy[:, 2:] += xyxy[:, :2]
    want = smooth_track_boxes(plain.frame, plain.id, xyxy, 2.0)
    np.testing.assert_allclose(smooth.xywh[:, :2], want[:, :2], atol=1e-3)
    np.testing.assert_allclose(smooth.xywh[:, 2:], want[:, 2:] - want[:, :2], atol=1e-3)


def test_cli_smooth_seconds_reaches_track_dataset_and_bad_values_are_refused(monkeypatch, tmp_path, capsys):
    import pstrack.commands.track as cmd
    from pstrack.cli import main

    got = {}
    monkeypatch.setattr(cmd, "track_dataset", lambda *a, **kw: got.update(kw) or {})
    monkeypatch.setattr(cmd, "read_run_config", lambda path: {"arch": "dense"})
    monkeypatch.setattr(cmd, "tracks_record", lambda *a: {"settings": {}})   # no data to digest
    base = ["track", "--run", str(tmp_path / "run"), "--data", str(tmp_path / "d"), "--out", str(tmp_path / "o")]
    assert main([*base, "--smooth-seconds", "0.2"]) == 0 and got["smooth_seconds"] == 0.2
    with pytest.raises(SystemExit):
        main([*base, "--smooth-seconds", "-1"])
    assert "number of seconds >= 0" in capsys.readouterr().err


@pytest.mark.parametrize("value", [-1, True, "0.2"])
def test_pipeline_refuses_a_bad_smooth_seconds(value):
    from pstrack.errors import PstrackError
    from pstrack.pipeline import PipelineConfig

    with pytest.raises(PstrackError, match="smooth_seconds: the smoothing width must be"):
        PipelineConfig(smooth_seconds=value)
