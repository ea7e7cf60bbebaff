"""The pixel error of propagated points against true points (scoring ``pstrack propagate``)."""

from __future__ import annotations

import numpy as np

from pstrack.labels.points import PointTable
from pstrack.labels.propagate import keyframe_distance


def point_errors(prop: PointTable, truth: PointTable, keyframes: PointTable | None = None) -> dict:
    """Pixel error of propagated points against true points, by distance to the keyframe.

    Rows are matched on (frame, id). ``keyframes`` are the clicks the propagation started
    from; by default the rows of ``prop`` with confidence 1 (a propagated point always has
    conf < 1). Returns ``{"n", "mean", "median", "max"}`` over all matched rows, the same
    under ``"propagated"`` for rows with distance >= 1, ``"by_distance": {d: {"n", "mean",
    "median"}}`` (d in frames), ``"missing"`` (truth rows without a point in ``prop``) and
    ``"extra"`` (rows of ``prop`` with no truth). Errors are Euclidean, pixels.
    """
    keyframes = prop.select(prop.conf >= 1) if keyframes is None else keyframes

    def keys(t: PointTable) -> np.ndarray:
        return t.frame.astype(np.int64) * (2 ** 32) + t.id.astype(np.int64)

    kp, kt = keys(prop), keys(truth)
    common, ip, it = np.intersect1d(kp, kt, return_indices=True)
    err = np.linalg.norm(prop.xy[ip].astype(np.float64) - truth.xy[it].astype(np.float64), axis=1)
    dist = keyframe_distance(prop.select(ip), keyframes)

    def summary(e: np.ndarray) -> dict:
        if not len(e):
            return {"n": 0, "mean": float("nan"), "median": float("nan"), "max": float("nan")}
        return {"n": int(len(e)), "mean": float(e.mean()), "median": float(np.median(e)),
                "max": float(e.max())}

    out = summary(err)
    out["propagated"] = summary(err[dist >= 1])
    out["by_distance"] = {int(d): {k: v for k, v in summary(err[dist == d]).items() if k != "max"}
                          for d in np.unique(dist)}
    out["missing"] = int(len(kt) - len(common))
    out["extra"] = int(len(kp) - len(common))
    return out
