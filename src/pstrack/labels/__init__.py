"""Labels: point and pseudo-box tables, their matching, and the training targets of both modes.

- :mod:`~pstrack.labels.points`: point labels (``frame,id,x,y[,conf]``), synthesised from gt
  boxes by the caller, read and written;
- :mod:`~pstrack.labels.pseudo_boxes`: pseudo boxes (``frame,id,x,y,w,h,score,s_seg,iou_prior``);
- :mod:`~pstrack.labels.propagate`: keyframe points filled through time (``pstrack propagate``);
- :mod:`~pstrack.labels.targets`, :mod:`~pstrack.labels.point_targets`,
  :mod:`~pstrack.labels.box_targets`, :mod:`~pstrack.labels.modes`: per-frame training targets.
"""
