"""Association and tracking: detections per frame -> tracks.

One interface (:class:`Tracker`) with BYTE (:class:`ByteTracker`) and the MOTIP arm's ID
decoder (:class:`~pstrack.track.motip_tracker.MotipTracker`) behind it; one per-sequence loop
(:func:`~pstrack.track.sequence.track_sequence`); tracking with a trained run
(:func:`~pstrack.track.dataset.track_dataset`).
"""

from pstrack.track.base import Detections, Tracker, Tracks  # noqa: F401
from pstrack.track.byte import ByteTracker  # noqa: F401
