"""The typed request bodies and parameters of the annotation API (pydantic models).

The limits are the file readers' (:mod:`pstrack.data.motio`, :mod:`pstrack.labels.points`):
frames are integers >= 1, track ids integers in ``1 .. 2**53`` (what the tables hold
exactly), coordinates finite numbers (the store then checks they lie inside the frame and
that the frame has an image). Types are strict: ``true`` is no number, ``1.5`` or ``1e23``
no id, ``"3"`` no frame, and a key the route does not know is refused. A failed check is
answered 422 with a one-line ``detail`` (:func:`describe`).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pstrack.data.motio import MAX_EXACT_INT

MAX_FRAME = 2 ** 31
_STRICT = ConfigDict(extra="forbid", strict=True)

Frame = Annotated[int, Field(ge=1, le=MAX_FRAME, description="1-based frame")]
Trail = Annotated[int, Field(ge=0, le=50, description="frames of trail")]
Rev = Annotated[int, Field(ge=0, le=MAX_EXACT_INT, description="a revision of the store")]
TrackId = Annotated[int, Field(ge=1, le=MAX_EXACT_INT, description="track id")]
Pixel = Annotated[float, Field(allow_inf_nan=False, description="pixels")]
Client = Annotated[str, Field(max_length=64, description="the tab's id (its own undo history)")]


class FrameBody(BaseModel):
    """``{frame}``: preplace, accept."""

    model_config = _STRICT
    frame: Frame
    client: Client = ""


class TrackBody(FrameBody):
    """``{frame, id}``: delete."""

    id: TrackId


class PointBody(TrackBody):
    """``{frame, id, x, y}``: a click at ``(x, y)`` pixels."""

    x: Pixel
    y: Pixel


class BoxBody(TrackBody):
    """``{frame, id, box}``: a drawn box, top-left x, y, width, height (pixels)."""

    box: Annotated[list[Pixel], Field(min_length=4, max_length=4)]

    @model_validator(mode="after")
    def _box_size(self):
        if self.box[2] <= 0 or self.box[3] <= 0:
            raise ValueError("box: width and height must be > 0 pixels")
        return self


class HiddenBody(TrackBody):
    """``{frame, id, hidden}``: the not-visible mark set or cleared."""

    hidden: bool = True


class FlagBody(TrackBody):
    """``{frame, id, flagged, box, score, note}``: a pseudo box flagged as wrong; ``box`` is
    top-left ``x, y, w, h`` pixels (``w, h >= 0``), ``score`` its ``S_joint`` in [0, 1]."""

    flagged: bool = True
    box: Annotated[list[Pixel], Field(min_length=4, max_length=4)] | None = None
    score: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] | None = None
    note: Annotated[str, Field(max_length=200)] = ""

    @model_validator(mode="after")
    def _box_size(self):
        if self.box is not None and (self.box[2] < 0 or self.box[3] < 0):
            raise ValueError("box width and height must be >= 0")
        return self


class UndoBody(BaseModel):
    """``{client}``: undo this tab's last change."""

    model_config = _STRICT
    client: Client = ""


def describe(errors) -> str:
    """One line from pydantic's errors: ``frame: Input should be a valid integer (got 1e+23); ...``."""
    parts = []
    for e in errors:
        loc = ".".join(str(p) for p in e.get("loc", ()) if p != "body") or "body"
        got = f" (got {repr(e['input'])[:60]})" if "input" in e and e.get("type") != "missing" else ""
        parts.append(f"{loc}: {e.get('msg', 'invalid')}{got}")
    return "; ".join(parts)
