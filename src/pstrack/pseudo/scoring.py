"""The Joint Quality Score of a pseudo box (TFP, paper eq. 4).

``S_joint = S_seg * (alpha * IoU(B_pseudo, B_prior) + beta)``. Without a prior (a track's
first appearance, or ``--no-prior``) the IoU term is the constant ``no_prior_iou``.
"""

from __future__ import annotations

import numpy as np


def joint_score(s_seg, iou_prior, alpha: float, beta: float, has_prior=True,
                no_prior_iou: float = 0.5) -> np.ndarray:
    """``S_seg * (alpha * IoU + beta)`` clipped into [0, 1], element-wise.

    Args:
        s_seg: segmenter confidences in [0, 1].
        iou_prior: IoU of each pseudo box with its prior box, in [0, 1].
        alpha, beta: the paper's scale and offset of the temporal-consistency term.
        has_prior: bool (per element or scalar); where false ``no_prior_iou`` replaces
            the IoU.
        no_prior_iou: the IoU term used without a prior.
    """
    s = np.asarray(s_seg, dtype=np.float64)
    iou = np.where(np.asarray(has_prior, bool), np.asarray(iou_prior, np.float64), no_prior_iou)
    return np.clip(s * (alpha * iou + beta), 0.0, 1.0).astype(np.float32)
