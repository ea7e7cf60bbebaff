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
    """xyxy pixels ``(..., 4)`` -> ``(cx, cy, w/h, h)`` (pixels, ratio, pixels), float64."""
    b = np.asarray(boxes, dtype=np.float64)
    out = np.empty(b.shape[:-1] + (4,))
    out[..., :2] = b[..., :2] + b[..., 2:4]
    out[..., :2] *= 0.5
    out[..., 3] = np.maximum(b[..., 3] - b[..., 1], 1e-6)
    out[..., 2] = (b[..., 2] - b[..., 0]) / out[..., 3]
    return out


def xyah_to_xyxy(xyah: np.ndarray) -> np.ndarray:
    """``(cx, cy, w/h, h)`` ``(..., >=4)`` (pixels, ratio, pixels) -> xyxy pixels ``(..., 4)``,
    float64 (columns past the 4th, e.g. velocities, are ignored)."""
    s = np.asarray(xyah, dtype=np.float64)
    half = np.empty(s.shape[:-1] + (2,))
    half[..., 1] = s[..., 3] * 0.5
    half[..., 0] = s[..., 2] * half[..., 1]
    out = np.empty(s.shape[:-1] + (4,))
    np.subtract(s[..., :2], half, out=out[..., :2])
    np.add(s[..., :2], half, out=out[..., 2:])
    return out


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
        """``(N, 8)`` standard deviations: position/velocity entries scale with the box
        height ``h`` (pixels); the aspect entries are the constants given."""
        sp, sv = self.std_position * pos_scale, self.std_velocity * vel_scale
        scale = np.array([sp, sp, 0.0, sp, sv, sv, 0.0, sv])
        offset = np.array([0.0, 0.0, aspect, 0.0, 0.0, 0.0, aspect_v, 0.0])
        return np.asarray(h, dtype=np.float64)[:, None] * scale + offset

    def initiate(self, measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New tracks from ``(N, 4)`` ``(cx, cy, a, h)`` measurements; zero velocity.

        Returns ``mean (N, 8)`` and ``cov (N, 8, 8)`` (diagonal: position std ``2 h / 20``,
        velocity std ``10 h / 160``, aspect std ``1e-2``, aspect-velocity std ``1e-5``).
        """
        z = np.atleast_2d(np.asarray(measurement, dtype=np.float64))
        mean = np.concatenate([z, np.zeros_like(z)], axis=1)
        std = self._std(z[:, 3], 2.0, 10.0, 1e-2, 1e-5)
        return mean, _diag(std ** 2)

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One frame ahead: ``x' = F x``, ``P' = F P F^T + Q`` (Q from the height).

        ``F = [[I, I], [0, I]]`` (constant velocity, one frame). Inputs are not modified.
        """
        mean = np.atleast_2d(np.asarray(mean, dtype=np.float64))
        cov = np.asarray(cov, dtype=np.float64).reshape(-1, 8, 8)
        new_mean = mean.copy()
        new_mean[:, :4] += mean[:, 4:]
        new_cov = self.F @ cov @ self.F.T
        q = self._std(mean[:, 3], 1.0, 1.0, 1e-2, self.std_aspect_velocity) ** 2
        new_cov.reshape(-1, 64)[:, ::9] += q         # the diagonal
        return new_mean, new_cov

    def _measurement_var(self, h: np.ndarray) -> np.ndarray:
        """``(N, 4)`` measurement variances R for boxes of height ``h`` (pixels)."""
        sp = self.std_position
        return (h[:, None] * np.array([sp, sp, 0.0, sp]) + np.array([0.0, 0.0, self.std_aspect, 0.0])) ** 2

    def project(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State -> measurement space: ``(N, 4)`` mean and ``(N, 4, 4)`` innovation cov
        ``S = H P H^T + R`` (R: std ``h / 20`` on cx, cy, h; ``std_aspect`` on a)."""
        mean = np.atleast_2d(mean)
        cov = np.asarray(cov, dtype=np.float64).reshape(-1, 8, 8)
        s = cov[:, :4, :4].copy()
        s.reshape(-1, 16)[:, ::5] += self._measurement_var(mean[:, 3])
        return mean[:, :4], s

    def update(self, mean: np.ndarray, cov: np.ndarray, measurement: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Correct ``N`` predicted states with ``(N, 4)`` ``(cx, cy, a, h)`` measurements.

        ``K = P H^T S^-1``, ``x' = x + K (z - H x)``, ``P' = P - K S K^T`` (written as
        ``P - (H P)^T S^-1 (H P)``). Returns the new ``(N, 8)`` means and ``(N, 8, 8)`` covs.
        """
        mean = np.atleast_2d(np.asarray(mean, dtype=np.float64))
        cov = np.asarray(cov, dtype=np.float64).reshape(-1, 8, 8)
        z = np.atleast_2d(np.asarray(measurement, dtype=np.float64))
        if len(mean) == 0:
            return mean.copy(), cov.copy()
        proj_mean, s = self.project(mean, cov)
        hp = cov[:, :4, :]                                   # H P, (N, 4, 8)
        flat = s.reshape(-1, 16)
        if flat[:, _OFF4].any():
            x = np.linalg.solve(s, hp)                       # S^-1 H P = K^T
        else:
            # S is diagonal whenever P is the model's own (cx, cy, a, h are independent
            # coordinates: F, Q, H and R never couple them), so S^-1 is a division.
            x = hp / flat[:, ::5, None]
        innov = (z - proj_mean)[:, None, :]                  # (N, 1, 4)
        new_mean = mean + (innov @ x)[:, 0, :]
        new_cov = cov - hp.transpose(0, 2, 1) @ x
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
        # RTS gains G_t = P_{t|t} F^T P_{t+1|t}^-1 depend on the forward pass only: one batch.
        gains = fc[:-1] @ self.F.T @ np.linalg.inv(pc[1:]) if T > 1 else np.zeros((0, 8, 8))
        for t in range(T - 2, -1, -1):
            gain = gains[t]
            sm[t] = fm[t] + gain @ (sm[t + 1] - pm[t + 1])
            sc[t] = fc[t] + gain @ (sc[t + 1] - pc[t + 1]) @ gain.T
        return sm, sc


_OFF4 = np.flatnonzero(~np.eye(4, dtype=bool))   # off-diagonal entries of a flat 4x4


def _diag(std2: np.ndarray) -> np.ndarray:
    """``(N, D)`` -> ``(N, D, D)`` diagonal matrices."""
    n, d = std2.shape
    out = np.zeros((n, d, d))
    idx = np.arange(d)
    out[:, idx, idx] = std2
    return out
