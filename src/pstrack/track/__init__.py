"""Association: detections per frame -> tracks. One interface (:class:`Tracker`), BYTE
(:class:`ByteTracker`); :mod:`pstrack.track.tracker` runs a model plus an association."""

from pstrack.track.base import Detections, Tracker, Tracks  # noqa: F401
from pstrack.track.byte import ByteTracker  # noqa: F401
