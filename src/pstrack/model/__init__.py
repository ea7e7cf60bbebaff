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

__all__ = ["DetectorConfig", "PointDetector", "load_detector", "PEWA", "dwt2", "idwt2",
           "ugl_loss", "l1_box_loss", "giou_box_loss", "focal_heatmap_loss", "id_loss"]
