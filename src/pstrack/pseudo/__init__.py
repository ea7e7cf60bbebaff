"""Pseudo boxes from points: Temporal-Feedback Prompting (TFP), its segmenters, the Joint
Quality Score, and the labelling of a whole dataset (:mod:`pstrack.pseudo.labelling`).

The pseudo-box file format lives in :mod:`pstrack.labels.pseudo_boxes`.
"""
