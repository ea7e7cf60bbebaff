"""Promptable segmenters behind one interface (:class:`Segmenter`).

- ``grabcut``: OpenCV GrabCut, offline, no weights (the default);
- ``sam``: segment-anything (SAM v1) with a user's checkpoint;
- ``sam2``: sam2's image predictor with a user's checkpoint;
- ``sam3``: SAM3's point/box-prompt image model with a user's ``sam3.pt``;
- ``blazepose``: BlazePose GHUM's person-segmentation output on a crop about each click
  (LiteRT, ``pip install pstrack[pretrained]``; the model file from an installed mediapipe,
  ``--segmenter-weights PATH`` or ``pstrack fetch-model blazepose``).

``sam`` and ``sam2`` need ``pip install pstrack[sam]``, ``sam3`` ``pip install pstrack[sam3]``.
"""

from __future__ import annotations

from pathlib import Path

from pstrack.errors import PstrackError
from pstrack.pseudo.segmenters.base import Prompt, Segmenter, SegResult  # noqa: F401

SEGMENTERS = ("grabcut", "sam", "sam2", "sam3", "blazepose")


def build_segmenter(name: str, checkpoint: str | Path | None = None, device: str = "auto",
                    **options) -> Segmenter:
    """The segmenter called ``name`` (one of :data:`SEGMENTERS`).

    Args:
        name: ``grabcut``, ``sam``, ``sam2``, ``sam3`` or ``blazepose``.
        checkpoint: weights file (required for ``sam`` / ``sam2`` / ``sam3``; for
            ``blazepose`` optional, see :func:`pstrack.pseudo.model_files.find_blazepose`).
        device: ``auto``, ``cpu`` or ``cuda`` (``sam`` / ``sam2`` / ``sam3``).
        options: keyword arguments of the segmenter's class (e.g. GrabCut's
            ``max_side``; SAM's ``model_type``; SAM2's ``config``).
    """
    if name == "grabcut":
        from pstrack.pseudo.segmenters.grabcut import GrabCutSegmenter

        return GrabCutSegmenter(**options)
    if name == "blazepose":
        from pstrack.pseudo.model_files import require_blazepose

        path = require_blazepose(checkpoint)
        try:
            import ai_edge_litert.interpreter  # noqa: F401  (fail here, not mid-run)
        except ImportError as exc:
            raise PstrackError("segmenter 'blazepose' needs LiteRT: pip install 'pstrack[pretrained]' "
                               f"({exc})") from None
        from pstrack.pseudo.segmenters.blazepose import BlazePoseSegmenter

        try:
            return BlazePoseSegmenter(path, **options)
        except ValueError as exc:
            raise PstrackError(str(exc), path) from None
    if name in ("sam", "sam2", "sam3"):
        if checkpoint is None:
            raise PstrackError(f"segmenter '{name}' needs --checkpoint PATH (its weights file)")
        if not Path(checkpoint).is_file():
            raise PstrackError("checkpoint file not found", checkpoint)
        try:
            if name == "sam":
                from pstrack.pseudo.segmenters.sam import SamSegmenter as cls
            elif name == "sam2":
                from pstrack.pseudo.segmenters.sam2 import Sam2Segmenter as cls
            else:
                import sam3.model_builder  # noqa: F401  (fail here, not mid-run)

                from pstrack.pseudo.segmenters.sam3 import Sam3Segmenter as cls
        except ImportError as exc:
            extra = "sam3" if name == "sam3" else "sam"
            raise PstrackError(f"segmenter '{name}' needs the optional packages: "
                               f"pip install 'pstrack[{extra}]' ({exc})") from None
        from pstrack.devices import resolve_device

        return cls.from_checkpoint(checkpoint, device=resolve_device(device), **options)
    raise PstrackError(f"unknown segmenter '{name}' (known: {', '.join(SEGMENTERS)})")
