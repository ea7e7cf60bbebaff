"""Boxes and tracks on their way out to a labelling tool or a training format.

:func:`load_boxes` reads a pseudo-box folder (``pstrack pseudo``) or a tracks folder
(``pstrack track``) into one :class:`BoxSet` per sequence: top-left xywh pixels, 1-based
frames, a score per box (``S_joint`` for pseudo boxes, the tracker's score for tracks) and
a class per track id. Failed pseudo boxes (``score = 0``, no usable box) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path

import numpy as np

from pstrack.errors import PstrackError
from pstrack.formats.clicks import CLASSES_FILE, DEFAULT_CLASS, read_classes


@dataclass
class BoxSet:
    """Boxes of one sequence.

    Attributes:
        frame: ``(N,)`` int, 1-based frames; id: ``(N,)`` int, track ids.
        xywh: ``(N, 4)`` float64 top-left x, y, width, height (pixels).
        score: ``(N,)`` float64 (``S_joint`` or the tracker's score).
        score_name: what ``score`` is (``"S_joint"`` or ``"score"``).
        labels: track id -> class name (``DEFAULT_CLASS`` where none is known).
        dropped: failed pseudo boxes left out.
    """

    frame: np.ndarray
    id: np.ndarray
    xywh: np.ndarray
    score: np.ndarray
    score_name: str
    labels: dict[int, str] = field(default_factory=dict)
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.frame)

    def label(self, tid: int) -> str:
        return self.labels.get(int(tid), DEFAULT_CLASS)

    def classes(self) -> list[str]:
        """Class names in use, sorted."""
        return sorted({self.label(t) for t in np.unique(self.id)})

    def tracks(self) -> dict[int, np.ndarray]:
        """Track id -> row indices ordered by frame."""
        order = np.lexsort((self.frame, self.id))
        ids = self.id[order]
        return {int(t): order[ids == t] for t in np.unique(ids)}

    def in_frame(self, k: int) -> np.ndarray:
        """Row indices of frame ``k``, ordered by id."""
        rows = np.flatnonzero(self.frame == k)
        return rows[np.argsort(self.id[rows], kind="stable")]


def segments(frames: np.ndarray) -> list[tuple[int, int]]:
    """Runs of consecutive frames in a sorted frame array, as ``(start, stop)`` index pairs
    (``stop`` exclusive): a gap of one frame or more ends a track's segment."""
    frames = np.asarray(frames)
    if not len(frames):
        return []
    cuts = np.flatnonzero(np.diff(frames) > 1) + 1
    edges = [0, *cuts.tolist(), len(frames)]
    return list(pairwise(edges))


def _find_classes(folder: Path, classes: str | Path | None) -> dict[str, dict[int, str]]:
    """The classes of ``folder``'s tracks: ``classes`` if given, else the first
    ``classes.json`` found going up the chain of ``config.yaml`` ``points`` entries
    (pseudo folder -> propagated points -> imported points), else none."""
    import yaml

    if classes is not None:
        return read_classes(classes)
    seen = set()
    while folder is not None and folder.resolve() not in seen:
        seen.add(folder.resolve())
        if (folder / CLASSES_FILE).is_file():
            return read_classes(folder / CLASSES_FILE)
        cfg, folder = folder / "config.yaml", None
        if cfg.is_file():
            try:
                points = (yaml.safe_load(cfg.read_text()) or {}).get("points")
            except (yaml.YAMLError, AttributeError):
                points = None
            folder = Path(points) if points else None
    return {}


def load_boxes(seqs, pseudo: str | Path | None = None, tracks: str | Path | None = None,
               classes: str | Path | None = None) -> dict[str, BoxSet]:
    """One :class:`BoxSet` per sequence of ``seqs`` that has a file in the folder.

    Exactly one of ``pseudo`` (pseudo-box folder) and ``tracks`` (tracks folder) is
    given. Classes come from ``classes`` (a ``classes.json``), else from the folder's
    ``classes.json``, else from the points folder its ``config.yaml`` names, and so on
    (``pstrack import`` writes ``classes.json`` into the points folder it makes). Every
    row's frame must have an image.
    """
    from pstrack.data.motio import read_mot
    from pstrack.labels.pseudo_boxes import read_pseudo

    if (pseudo is None) == (tracks is None):
        raise PstrackError("give exactly one of --pseudo and --tracks")
    folder = Path(pseudo if pseudo is not None else tracks)
    if not folder.is_dir():
        raise PstrackError("no such folder", folder)
    names = _find_classes(folder, classes)
    out: dict[str, BoxSet] = {}
    for seq in seqs:
        path = folder / f"{seq.name}.txt"
        if not path.is_file():
            continue
        if pseudo is not None:
            t = read_pseudo(path)
            seq.check_labelled_boxes(t.frame, t.xywh, t.line, path, "pseudo-box")
            ok = ~t.failed
            box = BoxSet(t.frame[ok], t.id[ok], t.xywh[ok].astype(np.float64), t.score[ok].astype(np.float64),
                         "S_joint", names.get(seq.name, {}), int((~ok).sum()))
        else:
            t = read_mot(path, "tracks")
            seq.check_labelled_boxes(t.frame, t.xywh, t.line, path, "tracks")
            box = BoxSet(t.frame, t.id, t.xywh.astype(np.float64), t.score.astype(np.float64), "score",
                         names.get(seq.name, {}))
        out[seq.name] = box
    if not out:
        raise PstrackError("no sequence of the dataset has a file here (<sequence>.txt)", folder)
    return out
