"""Noisy clicks: estimate the noise from the clicks themselves and smooth it out per track.

TFP centres its boxes on the object's point, which is right for exact clicks and wrong
by the full click error for noisy ones (a user clicking "somewhere on the person"). The
clicks of one track over consecutive frames tell how noisy they are: for a smooth path
``p_t`` seen through white noise ``e_t`` of std ``s`` (pixels, per axis), the second
differences ``d_t = x_{t+1} - 2 x_t + x_{t-1}`` have lag-1 covariance
``cov(d_t, d_{t+1}) = -4 s^2``, whatever the (nearly white) accelerations of the path
add at lag 0. :func:`estimate_click_noise` pools that over a sequence's tracks.
Keyframe clicks (every K-th frame, K > 1, the frames between filled by ``propagate``) are
too far apart for the path's motion to be negligible at lag 1: for white accelerations of
std ``q`` the second differences over K frames have ``var = 6 s^2 + (2/3) Q`` and
``cov(lag 1) = -4 s^2 + Q / 6`` with ``Q = q^2 K^3``, so both are used,
``s^2 = (var - 4 cov) / 22`` (:func:`estimate_keyframe_noise`; on PETS09-S2L1 with K = 10
and 8 px noise it gives 7.3 px, the lag-1 formula alone 6.2 px, and 0.0 on exact clicks);
:func:`smooth_clicks` runs a constant-velocity Rauch-Tung-Striebel smoother per track
with that measurement noise, which brings e.g. 16 px clicks on PETS09-S2L1 to about 5 px
of the true centres. :func:`fuse_centres` then weighs the smoothed clicks against another
estimate of the centres (the segmenter's mask boxes) by their variances, and
:func:`smooth_with_centres` smooths both kinds of measurement together (clicks where there
are clicks, mask centres on every frame), per track and axis, leaving out mask centres far
from the clicks.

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
                  width: float | None = None, height: float | None = None, observed=None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Each track's positions replaced by a constant-velocity RTS smoother's.

    Args:
        frame, track_id, xy: one sequence's points: ``(N,)`` 1-based frames, ``(N,)`` track
            ids, ``(N, 2)`` pixels; order is kept.
        noise_px: measurement noise std of a click (pixels, per axis).
        accel_px: process noise: std of the acceleration (pixels / frame^2).
        max_gap: a track is smoothed in pieces split at gaps longer than this (frames).
        width, height: when given, smoothed points are clipped into the image (pixels).
        observed: ``(N,)`` bool, the rows that are measurements (default: all); the others
            (e.g. points ``propagate`` filled between keyframe clicks) only receive the
            smoothed position at their frame.

    Returns:
        ``(N, 2)`` float32 smoothed positions (pixels) and ``(N,)`` the smoother's posterior
        variance of each (pixels^2, per axis; ``noise_px^2`` for a track of one point).
    """
    frame = np.asarray(frame)
    var = np.full(len(frame), float(noise_px) ** 2)
    xy = np.asarray(xy, np.float64).reshape(-1, 2).copy()
    if noise_px <= 0 or len(frame) == 0:
        return xy.astype(np.float32), var
    obs = np.ones(len(frame), bool) if observed is None else np.asarray(observed, bool)
    for rows in rows_by_track(track_id, frame).values():
        f = frame[rows]
        for piece in np.split(np.arange(len(rows)), np.flatnonzero(np.diff(f) > max_gap) + 1):
            r = rows[piece]
            if obs[r].sum() > 1:
                xy[r], var[r] = _rts_constant_velocity(frame[r], xy[r], noise_px, accel_px, obs[r])
    if width is not None and height is not None:
        np.clip(xy[:, 0], 0, width - 1, out=xy[:, 0])
        np.clip(xy[:, 1], 0, height - 1, out=xy[:, 1])
    return xy.astype(np.float32), var


def _rts_constant_velocity(frames: np.ndarray, z: np.ndarray, r, q: float,
                           observed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """RTS smoother of ``(T, 2)`` positions ``z`` at increasing ``frames``; state
    (position, velocity) per axis, both axes sharing one covariance (same model). ``r``
    is the measurement std (pixels), one for all rows or ``(T,)``. Rows not ``observed``
    are predicted only (no update). Returns the smoothed positions and their variances
    ``(T,)``."""
    if observed is not None and not np.all(observed):
        keep = np.asarray(observed, bool)
        first = int(np.argmax(keep))
        if first > 0:                   # start the filter at the first measurement
            r_arr = np.broadcast_to(np.asarray(r, np.float64), (len(z),))
            sm, var = _rts_constant_velocity(frames[first:], z[first:], r_arr[first:], q, keep[first:])
            lead_sm, lead_var = _rts_constant_velocity(frames[:first + 1][::-1], z[:first + 1][::-1],
                                                       r_arr[:first + 1][::-1], q, keep[:first + 1][::-1])
            return (np.concatenate([lead_sm[::-1][:-1], sm]), np.concatenate([lead_var[::-1][:-1], var]))
    T = len(z)
    r_rows = np.broadcast_to(np.asarray(r, np.float64), (T,))
    fm = np.zeros((T, 2, 2))            # filtered mean: [state, axis]
    fP = np.zeros((T, 2, 2))
    pm = np.zeros((T, 2, 2))
    pP = np.zeros((T, 2, 2))
    Fs = np.zeros((T, 2, 2))
    m = np.stack([z[0], np.zeros(2)])
    P = np.diag([r_rows[0] ** 2, 1e6])  # velocity: diffuse (no prior pull towards 0)
    fm[0], fP[0], pm[0], pP[0], Fs[0] = m, P, m, P, np.eye(2)
    for t in range(1, T):
        dt = float(frames[t] - frames[t - 1])
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = q * q * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        mp = F @ m
        Pp = F @ P @ F.T + Q
        if observed is None or observed[t]:
            gain = Pp[:, 0] / (Pp[0, 0] + r_rows[t] ** 2)
            m = mp + np.outer(gain, z[t] - mp[0])
            P = Pp - np.outer(gain, Pp[0])
        else:
            m, P = mp, Pp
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


def smooth_track(frames, z, std, accel: float, observed=None) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity RTS smoother of one track's ``(T, 2)`` measurements ``z`` at increasing
    ``frames`` (any unit: pixels, log sizes): ``std`` the measurement std, one or ``(T,)``;
    ``accel`` the acceleration std (units / frame^2); rows not ``observed`` are predicted only.
    Returns the ``(T, 2)`` smoothed values and their ``(T,)`` variances."""
    return _rts_constant_velocity(np.asarray(frames), np.asarray(z, np.float64).reshape(-1, 2), std, accel,
                                  None if observed is None else np.asarray(observed, bool))


def fuse_centres(smoothed: np.ndarray, smoothed_var: np.ndarray, other: np.ndarray, ok: np.ndarray,
                 min_rows: int = 20, per_row: bool = False) -> tuple[np.ndarray, float]:
    """Inverse-variance mean of smoothed clicks and a second, independent estimate of
    the same centres (e.g. mask-box centres), all ``(N, 2)`` pixels.

    The second estimate's variance is not known: it is the robust variance of
    ``other - smoothed`` over the ``ok`` rows less the smoother's mean posterior variance
    (both per axis, pixels^2). Rows not ``ok`` keep ``smoothed``. With ``per_row`` each
    row's weight uses its own posterior variance, else their mean. Returns the fused
    centres and the (mean) weight given to the smoothed clicks (1 when fewer than
    ``min_rows`` rows are ``ok``).
    """
    ok = np.asarray(ok, bool)
    if ok.sum() < min_rows:
        return smoothed.copy(), 1.0
    res = (other[ok] - smoothed[ok]).ravel()
    var_res = (1.4826 * np.median(np.abs(res - np.median(res)))) ** 2
    var_click = float(np.mean(smoothed_var[ok]))
    var_other = max(var_res - var_click, 1e-6)
    w = var_other / (var_other + (smoothed_var[ok] if per_row else var_click))
    out = smoothed.astype(np.float64).copy()
    w_col = np.asarray(w, np.float64).reshape(-1, 1) if per_row else w
    out[ok] = w_col * smoothed[ok] + (1 - w_col) * other[ok]
    return out.astype(np.float32), float(np.mean(w))


def click_spacing(frame, track_id) -> int:
    """The most common frame step between consecutive clicks of a track (``(N,)`` frames
    and track ids of the clicks): 1 for dense clicks, K for clicks on every K-th frame, 1
    when no track has two."""
    frame = np.asarray(frame)
    diffs = [np.diff(frame[rows]) for rows in rows_by_track(track_id, frame).values()]
    diffs = np.concatenate(diffs) if diffs else np.zeros(0, np.int64)
    if not len(diffs):
        return 1
    vals, counts = np.unique(diffs, return_counts=True)
    return int(vals[np.argmax(counts)])


def estimate_keyframe_noise(frame, track_id, xy, spacing: int, min_pairs: int = 20) -> float:
    """Std of the click noise (pixels, per axis) from clicks ``spacing`` frames apart
    (``(N,)`` frames, ``(N,)`` track ids, ``(N, 2)`` pixels; the caller leaves out
    propagated points): runs of four clicks of a track at that step give the variance and
    the lag-1 covariance of the second differences, ``s^2 = (var - 4 cov) / 22`` (module
    docstring). NaN with fewer than ``min_pairs`` runs; 0 when the estimate is negative."""
    frame, xy_all = np.asarray(frame), np.asarray(xy, np.float64).reshape(-1, 2)
    v0, c1 = [], []
    for rows in rows_by_track(track_id, frame).values():
        if len(rows) < 4:
            continue
        f = frame[rows]
        p = xy_all[rows]
        d2 = p[2:] - 2 * p[1:-1] + p[:-2]
        step = np.diff(f)
        ok2 = (step[1:] == spacing) & (step[:-1] == spacing)
        pair = ok2[1:] & ok2[:-1]
        if pair.any():
            v0.append((d2[:-1][pair] ** 2).ravel())
            c1.append((d2[:-1][pair] * d2[1:][pair]).ravel())
    if not c1:
        return float("nan")
    v0, c1 = np.concatenate(v0), np.concatenate(c1)
    if len(c1) < 2 * min_pairs:
        return float("nan")
    return float(np.sqrt(max((v0.mean() - 4.0 * c1.mean()) / 22.0, 0.0)))


def smooth_with_centres(frame, track_id, xy, noise_px: float, centres: np.ndarray, ok: np.ndarray,
                        accel_px: float = 0.5, max_gap: int = 30, observed=None, min_rows: int = 20,
                        outlier: float = 3.0) -> tuple[np.ndarray, float]:
    """One constant-velocity RTS smoother per track and axis over two kinds of measurement
    of the object's centre: the clicks (``observed`` rows of ``xy``, std ``noise_px``) and a
    second estimate on the ``ok`` rows (``centres``, e.g. mask-box centres).

    Args:
        frame, track_id, xy: ``(N,)`` frames, ``(N,)`` track ids, ``(N, 2)`` click positions
            (pixels; rows not ``observed`` are placeholders, e.g. propagated points).
        noise_px: click noise std (pixels, per axis).
        centres: ``(N, 2)`` the second estimate (pixels); ``ok``: ``(N,)`` where it exists.
        accel_px, max_gap: as :func:`smooth_clicks`.
        observed: ``(N,)`` bool, the click rows (default: all).
        min_rows: fewer ``ok`` rows: the clicks are smoothed alone.
        outlier: a centre further than this many spreads from the clicks smoothed alone (a
            mask merged with a neighbour or cut by an occluder) is not used.

    The second estimate's std, per axis, is the robust spread of ``centres`` minus the
    clicks smoothed alone, less those clicks' mean posterior variance. Where a row has
    both, they enter as their inverse-variance mean. Returns ``(N, 2)`` float32 smoothed
    centres (pixels) and the second estimate's std (pixels, mean of the axes; NaN when the
    clicks were smoothed alone).
    """
    frame = np.asarray(frame)
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    ok = np.asarray(ok, bool).copy()
    obs = np.ones(len(frame), bool) if observed is None else np.asarray(observed, bool)
    alone, var_alone = smooth_clicks(frame, track_id, xy, noise_px, accel_px, max_gap, observed=obs)
    if ok.sum() < min_rows or noise_px <= 0:
        return alone, float("nan")
    res = centres - alone
    med = np.median(res[ok], axis=0)
    spread = 1.4826 * np.median(np.abs(res[ok] - med), axis=0)
    sd_total = np.sqrt(spread[None, :] ** 2 + var_alone[:, None])
    ok &= np.all(np.abs(res - med) <= outlier * np.maximum(sd_total, 1e-3), axis=1)
    var_c = np.maximum(spread ** 2 - float(np.mean(var_alone[ok])), 1e-2)      # per axis
    click_var = float(noise_px) ** 2
    out = alone.astype(np.float64).copy()
    tracks = rows_by_track(track_id, frame)
    both, only_c, only_k = ok & obs, ok & ~obs, obs & ~ok
    for axis in (0, 1):
        vc = float(var_c[axis])
        z = xy[:, axis].copy()
        r2 = np.full(len(frame), np.inf)
        z[both] = (xy[both, axis] / click_var + centres[both, axis] / vc) / (1 / click_var + 1 / vc)
        r2[both] = 1.0 / (1 / click_var + 1 / vc)
        z[only_c], r2[only_c] = centres[only_c, axis], vc
        r2[only_k] = click_var
        meas = np.isfinite(r2)
        for rows in tracks.values():
            f = frame[rows]
            for piece in np.split(np.arange(len(rows)), np.flatnonzero(np.diff(f) > max_gap) + 1):
                r = rows[piece]
                if meas[r].sum() > 1:
                    rr = np.sqrt(np.where(meas[r], r2[r], 1.0))
                    sm, _ = _rts_constant_velocity(frame[r], np.stack([z[r], z[r]], 1), rr, accel_px, meas[r])
                    out[r, axis] = sm[:, 0]
    return out.astype(np.float32), float(np.sqrt(var_c).mean())
