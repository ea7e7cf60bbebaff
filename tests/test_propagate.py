"""Keyframe points propagated through time (issue 8): linear, Kalman smoother, optical flow."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml
from helpers import make_sequence

from pstrack.cli import main
from pstrack.errors import PstrackError
from pstrack.eval.point_errors import point_errors
from pstrack.labels.points import PointTable, read_points
from pstrack.labels.propagate import (
    PropagateConfig,
    keyframe_spacing,
    propagate_dataset,
    propagate_points,
)
from pstrack.motion.fill import FlowParams, propagated_confidence


def _track(frames, xy, tid=1) -> PointTable:
    frames = np.asarray(frames)
    return PointTable.make(frames, np.full(len(frames), tid), np.asarray(xy, np.float64))


def _keyframes(truth: PointTable, every: int) -> PointTable:
    return truth.select((truth.frame - 1) % every == 0)


def _merge(*tables: PointTable) -> PointTable:
    return PointTable.make(np.concatenate([t.frame for t in tables]), np.concatenate([t.id for t in tables]),
                           np.concatenate([t.xy for t in tables]), np.concatenate([t.conf for t in tables]))


def _circle(frames, radius=40.0, centre=(80.0, 80.0), omega=2 * np.pi / 40) -> np.ndarray:
    """``(T, 2)`` pixels: uniform circular motion, ``omega`` radians per frame."""
    a = omega * np.asarray(frames, np.float64)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


def _lookup(table: PointTable, frame: int, tid: int) -> np.ndarray:
    row = np.flatnonzero((table.frame == frame) & (table.id == tid))
    assert len(row) == 1, (frame, tid)
    return table.xy[row[0]].astype(np.float64)


# -- linear motion ------------------------------------------------------------------------
def test_linear_motion_is_exact_with_linear_and_close_with_kalman():
    t = np.arange(1, 32)
    truth = _merge(_track(t, np.stack([10 + 2.5 * t, 200 - 1.25 * t], 1), tid=1),
                   _track(t[3:], np.stack([300 - 0.7 * t[3:], 40 + 0.3 * t[3:]], 1), tid=7))
    keys = _keyframes(truth, 5)
    lin = propagate_points(keys, "linear")
    assert len(lin) == len(truth) - 2          # id 7 starts at frame 4, first keyframe at 6
    err = point_errors(lin, truth)
    assert err["n"] == len(lin) and err["extra"] == 0
    assert err["max"] < 1e-4
    kal = propagate_points(keys, "kalman")
    assert np.array_equal(np.sort(kal.frame), np.sort(lin.frame))
    ek = point_errors(kal, truth)
    assert ek["propagated"]["max"] < 0.2
    # the clicks are kept as they are
    for f in (1, 6, 31):
        assert np.allclose(_lookup(kal, f, 1), _lookup(truth, f, 1), atol=1e-4)


def test_kalman_fill_does_not_depend_on_the_nominal_box_height(monkeypatch):
    import pstrack.motion.fill as prop

    t = np.arange(1, 22)
    keys = _keyframes(_track(t, _circle(t)), 4)
    a = propagate_points(keys, "kalman")
    monkeypatch.setattr(prop, "NOMINAL_BOX_HEIGHT", 7.0)
    b = propagate_points(keys, "kalman")
    assert np.allclose(a.xy, b.xy, atol=1e-3)


# -- curved motion ------------------------------------------------------------------------
def test_curved_motion_linear_error_within_the_sagitta():
    omega, radius, every = 2 * np.pi / 40, 40.0, 8
    t = np.arange(1, 42)
    truth = _track(t, _circle(t, radius, omega=omega))
    out = propagate_points(_keyframes(truth, every), "linear")
    err = point_errors(out, truth)
    sagitta = radius * (1 - np.cos(omega * every / 2))    # chord-to-arc distance at mid-gap
    assert err["max"] <= sagitta + 1e-3
    assert err["by_distance"][every // 2]["mean"] == pytest.approx(sagitta, abs=1e-3)
    # error grows towards the middle of the gap
    means = [err["by_distance"][d]["mean"] for d in range(every // 2 + 1)]
    assert means[0] < 1e-6 and all(b > a for a, b in zip(means, means[1:]))
    kal = point_errors(propagate_points(_keyframes(truth, every), "kalman"), truth)
    assert kal["propagated"]["max"] <= sagitta + 1e-3


def _render_blob(path_xy: np.ndarray, size=(160, 160), seed=0) -> dict[int, np.ndarray]:
    """RGB frames 1..T of a 41x41 textured square whose centre follows ``path_xy`` (sub-pixel,
    by an affine warp) over a smooth static background."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur((rng.random((41, 41)) * 255).astype(np.uint8), (3, 3), 0)
    bg = cv2.GaussianBlur((rng.random(size[::-1]) * 60 + 60).astype(np.uint8), (0, 0), 3)
    frames = {}
    for k, (x, y) in enumerate(path_xy, start=1):
        m = np.float32([[1, 0, x - 20], [0, 1, y - 20]])
        blob = cv2.warpAffine(tex, m, size)
        inside = cv2.warpAffine(np.full((41, 41), 255, np.uint8), m, size) > 128
        img = np.where(inside, blob, bg).astype(np.uint8)
        frames[k] = np.repeat(img[..., None], 3, axis=2)
    return frames


def test_flow_follows_a_curve_better_than_linear():
    every, t = 8, np.arange(1, 42)
    truth = _track(t, _circle(t))
    frames = _render_blob(truth.xy)
    keys = _keyframes(truth, every)
    lin = point_errors(propagate_points(keys, "linear"), truth)
    flow_pts = propagate_points(keys, "flow", frames_fn=frames.get)
    flow = point_errors(flow_pts, truth)
    assert np.array_equal(np.sort(flow_pts.frame), np.sort(truth.frame))
    assert flow["propagated"]["mean"] < 0.25 * lin["propagated"]["mean"]
    assert flow["propagated"]["max"] < 1.0 < lin["propagated"]["max"]
    for f in keys.frame:                      # meets every keyframe exactly
        assert np.allclose(_lookup(flow_pts, int(f), 1), _lookup(truth, int(f), 1), atol=1e-4)


def test_flow_falls_back_to_linear_without_image_evidence():
    t = np.arange(1, 22)
    keys = _keyframes(_track(t, _circle(t)), 5)
    flat = np.full((160, 160, 3), 128, np.uint8)          # no texture: LK cannot track
    lin = propagate_points(keys, "linear")
    for frames_fn in (lambda k: flat, lambda k: None):     # featureless frames, missing frames
        out = propagate_points(keys, "flow", frames_fn=frames_fn)
        assert np.allclose(out.xy, lin.xy, atol=1e-4)
        assert np.array_equal(out.frame, lin.frame)


def test_flow_drops_a_track_that_misses_the_other_click():
    every, t = 8, np.arange(1, 18)
    truth = _track(t, _circle(t))
    frames = _render_blob(truth.xy)
    keys = _keyframes(truth, every)
    keys.xy[1] += np.float32([0, 20])                   # the click on frame 9 is 20 px off the blob
    lin = propagate_points(keys, "linear")
    flow = propagate_points(keys, "flow", frames_fn=frames.get)
    # the forward track of 1-9 follows the blob and misses the click: not used. The backward
    # track from the wrong click stays on the static background (or fails) and misses the
    # click of frame 1: not used either, so the gap is linear.
    first = (flow.frame > 1) & (flow.frame < 9)
    assert np.allclose(flow.xy[first], lin.xy[first], atol=1e-4)
    loose = propagate_points(keys, "flow", frames_fn=frames.get, flow=FlowParams(end_max=50))
    assert not np.allclose(loose.xy[first], lin.xy[first], atol=0.5)


def test_flow_needs_frames():
    keys = _track([1, 5], [[0, 0], [4, 4]])
    with pytest.raises(PstrackError, match="frames_fn"):
        propagate_points(keys, "flow")
    with pytest.raises(PstrackError, match="unknown propagation method"):
        propagate_points(keys, "spline")


# -- spans, gaps, confidence ---------------------------------------------------------------
def test_nothing_outside_a_keyframe_span_and_long_gaps_left_empty():
    a = _track([1, 6, 11, 100, 105], [[0, 0], [5, 5], [10, 10], [99, 99], [104, 104]], tid=1)
    b = _track([21, 26], [[50, 50], [55, 40]], tid=2)
    keys = _merge(a, b)
    for method in ("linear", "kalman"):
        out = propagate_points(keys, method, max_gap=15)
        f1 = out.frame[out.id == 1]
        assert set(f1) == set(range(1, 12)) | set(range(100, 106))
        assert set(out.frame[out.id == 2]) == set(range(21, 27))
    # default max_gap = 3 * K, K = the most common spacing (5)
    assert keyframe_spacing(keys) == 5
    out = propagate_points(keys, "linear")
    assert not np.any((out.id == 1) & (out.frame > 11) & (out.frame < 100))
    out = propagate_points(keys, "linear", max_gap=89)
    assert len(out.frame[out.id == 1]) == 105


def test_confidence_is_one_at_keyframes_and_falls_with_distance():
    t = np.arange(1, 42)
    truth = _track(t, _circle(t))
    keys = _keyframes(truth, 10)
    keys.conf[2] = 0.8                                  # a keyframe with its own confidence
    out = propagate_points(keys, "linear", tau=4.0)
    is_key = np.isin(out.frame, keys.frame)
    assert np.allclose(out.conf[is_key], keys.conf)
    assert np.all(out.conf[~is_key] < 1)
    d = np.minimum((out.frame - 1) % 10, 10 - (out.frame - 1) % 10)
    full = (out.frame < 11) | (out.frame > 31)          # gaps between two clicks of conf 1
    assert np.allclose(out.conf[full], np.exp(-d[full] / 4.0), atol=1e-6)
    by_d = [out.conf[full & (d == k)] for k in range(6)]
    assert all(x.max() <= y.min() for x, y in zip(by_d[1:], by_d))  # non-increasing in d
    near = (out.frame > 11) & (out.frame < 31)          # next to the 0.8 keyframe at 21
    assert np.all(out.conf[near] <= 0.8)
    assert np.all(np.diff(propagated_confidence(np.arange(20), 1.0, 3.0)) <= 0)
    with pytest.raises(PstrackError, match="tau"):
        propagate_points(keys, "linear", tau=0)


def test_propagated_points_stay_in_the_image():
    keys = _track([1, 9], [[0.5, 47.5], [63.5, 0.5]])
    out = propagate_points(keys, "kalman", image_size=(64, 48))
    assert out.xy[:, 0].min() >= 0 and out.xy[:, 0].max() <= 64
    assert out.xy[:, 1].min() >= 0 and out.xy[:, 1].max() <= 48


def test_point_errors_by_distance_and_missing():
    t = np.arange(1, 12)
    truth = _track(t, np.stack([t * 1.0, t * 0.0], 1))
    prop = propagate_points(_keyframes(truth, 5), "linear")
    prop.xy[prop.frame == 3, 1] += 3.0            # keyframes 1, 6, 11: frames 3, 4, 8, 9 at d = 2
    e = point_errors(prop.select(prop.frame != 4), truth)
    assert e["missing"] == 1 and e["extra"] == 0
    assert e["by_distance"][2] == {"n": 3, "mean": pytest.approx(1.0), "median": pytest.approx(0.0)}
    assert e["by_distance"][0] == {"n": 3, "mean": 0.0, "median": 0.0}
    assert e["by_distance"][1]["n"] == 4
    assert e["propagated"]["n"] == 7 and e["propagated"]["max"] == pytest.approx(3.0)


# -- command line ---------------------------------------------------------------------------
def _moving_square_sequence(root, frames=11):
    """gt: a 10x10 square moving 1 px right per frame; a second id from frame 3 to 9."""
    rows = [f"{k},1,{5 + k},10,10,10,1,1,1" for k in range(1, frames + 1)]
    rows += [f"{k},2,{40 - 2 * k},{20 + k},8,12,1,1,1" for k in range(3, 10)]
    return make_sequence(root, "seq01", frames=frames, width=64, height=48, gt_rows=rows)


@pytest.mark.parametrize("method", ["linear", "flow"])
def test_cli_points_every_then_propagate_restores_the_frames(tmp_path, method):
    data = tmp_path / "data"
    _moving_square_sequence(data)
    dense, sparse, filled = tmp_path / "dense", tmp_path / "sparse", tmp_path / "filled"
    assert main(["points", "--data", str(data), "--out", str(dense)]) == 0
    assert main(["points", "--data", str(data), "--out", str(sparse), "--every", "5"]) == 0
    assert set(read_points(sparse / "seq01.txt").frame) == {1, 6, 11}
    assert main(["propagate", "--data", str(data), "--points", str(sparse), "--out", str(filled),
                 "--method", method, "--every", "5", "--tau", "5", "--flow-end-max", "6"]) == 0
    truth, out = read_points(dense / "seq01.txt"), read_points(filled / "seq01.txt", 64, 48)
    # id 1 is whole again; id 2 (frames 3-9) has keyframe 6 only: nothing is invented around it
    assert set(out.frame[out.id == 1]) == set(range(1, 12))
    assert set(out.frame[out.id == 2]) == {6}
    err = point_errors(out, truth)
    assert err["extra"] == 0 and err["missing"] == 6
    assert err["max"] < (0.01 if method == "linear" else 1.0)
    assert np.allclose(out.conf[(out.id == 1) & (out.frame == 3)], np.exp(-2 / 5), atol=1e-4)
    cfg = yaml.safe_load((filled / "config.yaml").read_text())
    assert cfg["method"] == method and cfg["tau"] == 5 and cfg["every"] == 5
    assert cfg["flow"]["grid"] == FlowParams().grid and cfg["flow"]["end_max"] == 6
    # the written config repeats the run
    again = tmp_path / "again"
    assert main(["propagate", "--config", str(filled / "config.yaml"), "--out", str(again)]) == 0
    assert (again / "seq01.txt").read_text() == (filled / "seq01.txt").read_text()


def test_cli_warns_when_every_disagrees_and_errors_on_bad_input(tmp_path, capsys):
    data = tmp_path / "data"
    _moving_square_sequence(data)
    sparse = tmp_path / "sparse"
    main(["points", "--data", str(data), "--out", str(sparse), "--every", "5"])
    with pytest.warns(UserWarning, match="keyframes every 5"):
        assert main(["propagate", "--data", str(data), "--points", str(sparse),
                     "--out", str(tmp_path / "o"), "--every", "3"]) == 0
    assert main(["propagate", "--data", str(data), "--points", str(tmp_path / "nowhere"),
                 "--out", str(tmp_path / "o2")]) == 2
    assert "no points file" in capsys.readouterr().err
    assert main(["propagate", "--data", str(data), "--points", str(sparse), "--out", str(sparse)]) == 2
    assert main(["propagate", "--data", str(data), "--points", str(sparse), "--out", str(tmp_path / "o3"),
                 "--max-gap", "0"]) == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text("flow: {radius: 4, sigma: 2}\n")
    assert main(["propagate", "--data", str(data), "--points", str(sparse), "--out", str(tmp_path / "o4"),
                 "--config", str(bad)]) == 2
    assert "unknown config key flow.sigma" in capsys.readouterr().err


def test_propagate_dataset_python_api(tmp_path):
    data = tmp_path / "data"
    _moving_square_sequence(data)
    main(["points", "--data", str(data), "--out", str(tmp_path / "sparse"), "--every", "5"])
    result = propagate_dataset(data, tmp_path / "sparse", tmp_path / "out", "kalman")
    assert result["sequences"]["seq01"] == {"keyframes": 4, "points": 12, "every": 5, "max_gap": 15}
    cfg = PropagateConfig(**yaml.safe_load((tmp_path / "out" / "config.yaml").read_text()))
    assert cfg.method == "kalman" and isinstance(cfg.flow, FlowParams)


@pytest.mark.parametrize("command", ["points", "propagate"])
def test_cli_refuses_to_replace_other_points_in_out_unless_overwrite(tmp_path, capsys, command):
    """Like ``pstrack import``: a points file in --out holding other points (hand clicks) is
    refused, never replaced silently; the same command again succeeds; --overwrite replaces."""
    data = tmp_path / "data"
    _moving_square_sequence(data)
    sparse, out = tmp_path / "sparse", tmp_path / "out"
    assert main(["points", "--data", str(data), "--out", str(sparse), "--every", "5"]) == 0
    args = (["points", "--data", str(data), "--out", str(out)] if command == "points" else
            ["propagate", "--data", str(data), "--points", str(sparse), "--out", str(out)])
    out.mkdir()
    (out / "notes.txt").write_text("unrelated\n")
    hand = "1,7,30.00,20.00\n"
    (out / "seq01.txt").write_text(hand)
    assert main(args) == 2
    assert "already holds other points for sequence 'seq01'" in capsys.readouterr().err
    assert (out / "seq01.txt").read_text() == hand
    assert main(args + ["--overwrite"]) == 0
    written = (out / "seq01.txt").read_text()
    assert written != hand and (out / "notes.txt").read_text() == "unrelated\n"
    assert main(args) == 0                               # a rerun writes the same points
    assert (out / "seq01.txt").read_text() == written
