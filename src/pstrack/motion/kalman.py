"""The project's one Kalman filter, on boxes: state ``(cx, cy, a, h, vcx, vcy, va, vh)``.

Constant-velocity model in image space as in SORT/ByteTrack: ``cx, cy`` box centre
(pixels), ``a = w / h`` aspect ratio, ``h`` height (pixels), and their velocities per
frame. Noise scales with the box height (ByteTrack's choice): position std ``h / 20``,
velocity std ``h / 160``. TFP uses it for the motion prior ``B_{t|t-1}`` (and, offline,
a Rauch-Tung-Striebel smoother); BYTE uses it to predict tracks.

Every method works on a batch: ``mean`` is ``(N, 8)``, ``cov`` is ``(N, 8, 8)``,
measurements are ``(N, 4)`` as ``(cx, cy, a, h)``. Use :func:`xyxy_to_xyah` and
:func:`xyah_to_xyxy` to convert from and to xyxy pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def xyxy_to_xyah(boxes: np.ndarray) -> np.ndarray:
    """xyxy pixels ``(..., 4)`` -> ``(cx, cy, w/h, h)`` (pixels, ratio, pixels)."""
    b = np.asarray(boxes, dtype=np.float64)
    w = b[..., 2] - b[..., 0]
    h = np.maximum(b[..., 3] - b[..., 1], 1e-6)
    return np.stack([(b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2, w / h, h], axis=-1)


def xyah_to_xyxy(xyah: np.ndarray) -> np.ndarray:
    """``(cx, cy, w/h, h)`` ``(..., >=4)`` -> xyxy pixels ``(..., 4)``."""
    s = np.asarray(xyah, dtype=np.float64)
    h = s[..., 3]
    w = s[..., 2] * h
    return np.stack([s[..., 0] - w / 2, s[..., 1] - h / 2, s[..., 0] + w / 2, s[..., 1] + h / 2], axis=-1)


@dataclass
class KalmanBoxFilter:
    """Constant-velocity Kalman filter on ``(cx, cy, a, h)`` boxes.

    Args:
        std_position: position noise as a fraction of box height (ByteTrack: 1/20).
        std_velocity: velocity noise as a fraction of box height (ByteTrack: 1/160).
        std_aspect: measurement noise of the aspect ratio (ByteTrack: 1e-1).
        std_aspect_velocity: process noise of the aspect-ratio velocity (ByteTrack: 1e-5).
    """

    std_position: float = 1.0 / 20
    std_velocity: float = 1.0 / 160
    std_aspect: float = 1e-1
    std_aspect_velocity: float = 1e-5

    def __post_init__(self):
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)
        self.H = np.eye(4, 8)

    # -- noise models ---------------------------------------------------------------
    def _std(self, h: np.ndarray, pos_scale: float, vel_scale: float, aspect: float, aspect_v: float):
        sp, sv = self.std_position * pos_scale, self.std_velocity * vel_scale
        return np.stack([sp * h, sp * h, np.full_like(h, aspect), sp * h,
                         sv * h, sv * h, np.full_like(h, aspect_v), sv * h], axis=-1)

    def initiate(self, measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New tracks from ``(N, 4)`` ``(cx, cy, a, h)`` measurements; zero velocity.

        Returns ``mean (N, 8)`` and ``cov (N, 8, 8)``.
        """
        z = np.atleast_2d(np.asarray(measurement, dtype=np.float64))
        mean = np.concatenate([z, np.zeros_like(z)], axis=1)
        std = self._std(z[:, 3], 2.0, 10.0, 1e-2, 1e-5)
        return mean, _diag(std ** 2)

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One frame ahead: ``x' = F x``, ``P' = F P F^T + Q`` (Q from the height)."""
        mean = np.atleast_2d(mean)
        q = _diag(self._std(mean[:, 3], 1.0, 1.0, 1e-2, self.std_aspect_velocity) ** 2)
        new_mean = mean @ self.F.T
        new_cov = self.F @ cov @ self.F.T + q
        return new_mean, new_cov

    def project(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State -> measurement space: ``(N, 4)`` mean and ``(N, 4, 4)`` innovation cov."""
        mean = np.atleast_2d(mean)
        h = mean[:, 3]
        sp = self.std_position
        r = np.stack([sp * h, sp * h, np.full_like(h, self.std_aspect), sp * h], axis=-1) ** 2
        return mean[:, :4], cov[:, :4, :4] + _diag(r)

    def update(self, mean: np.ndarray, cov: np.ndarray, measurement: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Correct ``N`` predicted states with ``(N, 4)`` ``(cx, cy, a, h)`` measurements."""
        mean = np.atleast_2d(mean)
        z = np.atleast_2d(np.asarray(measurement, dtype=np.float64))
        proj_mean, s = self.project(mean, cov)
        pht = cov[:, :, :4]                                   # P H^T, (N, 8, 4)
        gain = np.linalg.solve(s, pht.transpose(0, 2, 1)).transpose(0, 2, 1)   # P H^T S^-1
        innov = z - proj_mean
        new_mean = mean + np.einsum("nij,nj->ni", gain, innov)
        new_cov = cov - gain @ s @ gain.transpose(0, 2, 1)
        return new_mean, new_cov

    def smooth(self, measurements: np.ndarray, observed: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Rauch-Tung-Striebel smoother over one track.

        Args:
            measurements: ``(T, 4)`` ``(cx, cy, a, h)`` per frame of the track's span
                (rows where ``observed`` is false are ignored).
            observed: ``(T,)`` bool, whether frame t has a measurement; ``observed[0]``
                must be true.

        Returns:
            ``(T, 8)`` smoothed means and ``(T, 8, 8)`` covariances (every frame of the
            span, gaps filled by the model).
        """
        z = np.asarray(measurements, dtype=np.float64)
        obs = np.asarray(observed, dtype=bool)
        T = len(z)
        if T == 0:
            return np.zeros((0, 8)), np.zeros((0, 8, 8))
        if not obs[0]:
            raise ValueError("smooth: the first frame of a track must be observed")
        fm = np.zeros((T, 8)); fc = np.zeros((T, 8, 8))
        pm = np.zeros((T, 8)); pc = np.zeros((T, 8, 8))
        m, c = self.initiate(z[:1])
        pm[0], pc[0] = m[0], c[0]
        fm[0], fc[0] = m[0], c[0]
        for t in range(1, T):
            m, c = self.predict(fm[t - 1:t], fc[t - 1:t])
            pm[t], pc[t] = m[0], c[0]
            if obs[t]:
                m, c = self.update(m, c, z[t:t + 1])
            fm[t], fc[t] = m[0], c[0]
        sm = fm.copy(); sc = fc.copy()
        for t in range(T - 2, -1, -1):
            gain = fc[t] @ self.F.T @ np.linalg.inv(pc[t + 1])
            sm[t] = fm[t] + gain @ (sm[t + 1] - pm[t + 1])
            sc[t] = fc[t] + gain @ (sc[t + 1] - pc[t + 1]) @ gain.T
        return sm, sc


def _diag(std2: np.ndarray) -> np.ndarray:
    """``(N, D)`` -> ``(N, D, D)`` diagonal matrices."""
    n, d = std2.shape
    out = np.zeros((n, d, d))
    idx = np.arange(d)
    out[:, idx, idx] = std2
    return out
