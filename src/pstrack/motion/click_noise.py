"""Noisy clicks: estimate the noise from the clicks themselves and smooth it out per track.

TFP centres its boxes on the object's point, which is right for exact clicks and wrong
by the full click error for noisy ones (a user clicking "somewhere on the person"). The
clicks of one track over consecutive frames tell how noisy they are: for a smooth path
``p_t`` seen through white noise ``e_t`` of std ``s`` (pixels, per axis), the second
differences ``d_t = x_{t+1} - 2 x_t + x_{t-1}`` have lag-1 covariance
``cov(d_t, d_{t+1}) = -4 s^2``, whatever the (nearly white) accelerations of the path
add at lag 0. :func:`estimate_click_noise` pools that over a sequence's tracks;
:func:`smooth_clicks` runs a constant-velocity Rauch-Tung-Striebel smoother per track
with that measurement noise, which brings e.g. 16 px clicks on PETS09-S2L1 to about 5 px
of the true centres. :func:`fuse_centres` then weighs the smoothed clicks against another
estimate of the centres (the segmenter's mask boxes) by their variances.

The smoother is not :class:`~pstrack.motion.kalman.KalmanBoxFilter`: that filter (ByteTrack's
model) gives position the same process noise as measurement noise, so it follows the clicks
almost step for step; smoothing clicks needs white-acceleration process noise well below
the click noise.
"""

from __future__ import annotations

import numpy as np

from pstrack.motion.tracks import rows_by_track


def estimate_click_noise(frame, track_id, xy, min_pairs: int = 20) -> float:
    """Std of the click noise (pixels, per axis) of one sequence's clicks.

    ``frame`` ``(N,)`` 1-based frames, ``track_id`` ``(N,)``, ``xy`` ``(N, 2)`` pixels: the
    clicks (the caller leaves out propagated points). Uses each track's runs of four
    consecutive frames (see the module docstring). Returns NaN when fewer than ``min_pairs`` such runs
    exist (e.g. clicks on keyframes only), and 0 when the estimate is negative (paths
    whose accelerations are correlated, no measurable noise).
    """
    prods = []
    frame, xy_all = np.asarray(frame), np.asarray(xy, np.float64).reshape(-1, 2)
    for rows in rows_by_track(track_id, frame).values():
        if len(rows) < 4:
            continue
        f = frame[rows]
        xy = xy_all[rows]
        d2 = xy[2:] - 2 * xy[1:-1] + xy[:-2]                  # at rows 1 .. n-2
        step = np.diff(f)
        ok2 = (step[1:] == 1) & (step[:-1] == 1)              # d2 over three consecutive frames
        pair = ok2[1:] & ok2[:-1]                             # d2_t and d2_{t+1} both valid
        if pair.any():
            prods.append((d2[:-1][pair] * d2[1:][pair]).ravel())
    if not prods:
        return float("nan")
    prods = np.concatenate(prods)
    if len(prods) < 2 * min_pairs:                            # two axes per run
        return float("nan")
    return float(np.sqrt(max(-prods.mean() / 4.0, 0.0)))


def smooth_clicks(frame, track_id, xy, noise_px: float, accel_px: float = 0.5, max_gap: int = 30,
                  width: float | None = None, height: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Each track's positions replaced by a constant-velocity RTS smoother's.

    Args:
        frame, track_id, xy: one sequence's points: ``(N,)`` 1-based frames, ``(N,)`` track
            ids, ``(N, 2)`` pixels; order is kept.
        noise_px: measurement noise std of a click (pixels, per axis).
        accel_px: process noise: std of the acceleration (pixels / frame^2).
        max_gap: a track is smoothed in pieces split at gaps longer than this (frames).
        width, height: when given, smoothed points are clipped into the image (pixels).

    Returns:
        ``(N, 2)`` float32 smoothed positions (pixels) and ``(N,)`` the smoother's posterior
        variance of each (pixels^2, per axis; ``noise_px^2`` for a track of one point).
    """
    frame = np.asarray(frame)
    var = np.full(len(frame), float(noise_px) ** 2)
    xy = np.asarray(xy, np.float64).reshape(-1, 2).copy()
    if noise_px <= 0 or len(frame) == 0:
        return xy.astype(np.float32), var
    for rows in rows_by_track(track_id, frame).values():
        f = frame[rows]
        for piece in np.split(np.arange(len(rows)), np.flatnonzero(np.diff(f) > max_gap) + 1):
            if len(piece) > 1:
                r = rows[piece]
                xy[r], var[r] = _rts_constant_velocity(frame[r], xy[r], noise_px, accel_px)
    if width is not None and height is not None:
        np.clip(xy[:, 0], 0, width - 1, out=xy[:, 0])
        np.clip(xy[:, 1], 0, height - 1, out=xy[:, 1])
    return xy.astype(np.float32), var


def _rts_constant_velocity(frames: np.ndarray, z: np.ndarray, r: float, q: float
                           ) -> tuple[np.ndarray, np.ndarray]:
    """RTS smoother of ``(T, 2)`` positions ``z`` at increasing ``frames``; state
    (position, velocity) per axis, both axes sharing one covariance (same model).
    Returns the smoothed positions and their variances ``(T,)``."""
    T = len(z)
    fm = np.zeros((T, 2, 2))            # filtered mean: [state, axis]
    fP = np.zeros((T, 2, 2))
    pm = np.zeros((T, 2, 2))
    pP = np.zeros((T, 2, 2))
    Fs = np.zeros((T, 2, 2))
    m = np.stack([z[0], np.zeros(2)])
    P = np.diag([r * r, 1e6])           # velocity: diffuse (no prior pull towards 0)
    fm[0], fP[0], pm[0], pP[0], Fs[0] = m, P, m, P, np.eye(2)
    for t in range(1, T):
        dt = float(frames[t] - frames[t - 1])
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = q * q * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        mp = F @ m
        Pp = F @ P @ F.T + Q
        gain = Pp[:, 0] / (Pp[0, 0] + r * r)
        m = mp + np.outer(gain, z[t] - mp[0])
        P = Pp - np.outer(gain, Pp[0])
        fm[t], fP[t], pm[t], pP[t], Fs[t] = m, P, mp, Pp, F
    sm, sP = fm[-1], fP[-1]
    out = np.zeros((T, 2))
    var = np.zeros(T)
    out[-1], var[-1] = sm[0], sP[0, 0]
    for t in range(T - 2, -1, -1):
        G = fP[t] @ Fs[t + 1].T @ np.linalg.inv(pP[t + 1])
        sm = fm[t] + G @ (sm - pm[t + 1])
        sP = fP[t] + G @ (sP - pP[t + 1]) @ G.T
        out[t], var[t] = sm[0], sP[0, 0]
    return out, var


def fuse_centres(smoothed: np.ndarray, smoothed_var: np.ndarray, other: np.ndarray, ok: np.ndarray,
                 min_rows: int = 20) -> tuple[np.ndarray, float]:
    """Inverse-variance mean of smoothed clicks and a second, independent estimate of
    the same centres (e.g. mask-box centres), all ``(N, 2)`` pixels.

    The second estimate's variance is not known: it is the robust variance of
    ``other - smoothed`` over the ``ok`` rows less the smoother's mean posterior variance
    (both per axis, pixels^2). Rows not ``ok`` keep ``smoothed``. Returns the fused
    centres and the weight given to the smoothed clicks (1 when fewer than ``min_rows``
    rows are ``ok``).
    """
    ok = np.asarray(ok, bool)
    if ok.sum() < min_rows:
        return smoothed.copy(), 1.0
    res = (other[ok] - smoothed[ok]).ravel()
    var_res = (1.4826 * np.median(np.abs(res - np.median(res)))) ** 2
    var_click = float(np.mean(smoothed_var[ok]))
    var_other = max(var_res - var_click, 1e-6)
    w = var_other / (var_other + var_click)
    out = smoothed.astype(np.float64).copy()
    out[ok] = w * smoothed[ok] + (1 - w) * other[ok]
    return out.astype(np.float32), float(w)
