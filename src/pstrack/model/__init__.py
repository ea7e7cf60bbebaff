"""The detector and its parts: Haar wavelets, PEWA (training-only point-excited wavelet
attention), backbone, neck and heads, losses (UGL, L1, GIoU, focal, identity) and decoding."""

from pstrack.model.detector import DetectorConfig, PointDetector, load_detector
from pstrack.model.losses import (
                                  focal_heatmap_loss,
                                  giou_box_loss,
                                  id_loss,
                                  l1_box_loss,
                                  ugl_loss,
)
from pstrack.model.pewa import PEWA
from pstrack.model.wavelets import dwt2, idwt2

__all__ = ["PEWA", "DetectorConfig", "PointDetector", "dwt2", "focal_heatmap_loss",
           "giou_box_loss", "id_loss", "idwt2", "l1_box_loss", "load_detector", "ugl_loss"]
