"""Drawing boxes, ids and points on frames, and writing frames as PNG files or a video.

Reused by ``pstrack show`` (pseudo boxes) and by the tracker's renderer.
"""

from pstrack.viz.draw import GREEN, RED, YELLOW, draw_boxes, draw_points, id_color  # noqa: F401
from pstrack.viz.video import FrameWriter  # noqa: F401
