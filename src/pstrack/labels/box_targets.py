"""Labels of the ``box`` mode, the box-supervised baseline: gt boxes.

The only module of the labelling and training layers that reads ground truth
(``lint-imports`` checks it).
"""

from __future__ import annotations

import numpy as np

from pstrack.data.groundtruth import read_gt
from pstrack.data.ranges import in_range
from pstrack.labels.targets import FrameLabels, group_by_frame


def box_labels(seq, frame_range: tuple[int, int] | None = None) -> dict[int, FrameLabels]:
    """Labels of the ``box`` mode (box-supervised baseline): gt rows with conf != 0, box
    score 1, points at the box centres. Frame pixels; ``frame_range`` as in :func:`~pstrack.labels.point_targets.point_labels`."""
    gt = read_gt(seq, evaluated_only=True)
    gt = gt.select(in_range(gt.frame, frame_range))
    boxes = gt.xyxy.astype(np.float32)
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    return group_by_frame(gt.frame, FrameLabels(centres.astype(np.float32), gt.id.astype(np.int64), boxes,
                                        np.ones(len(gt), np.float32)))
