"""Motion models: the project's one Kalman filter (used by TFP and by BYTE)."""

from pstrack.motion.kalman import KalmanBoxFilter  # noqa: F401
