"""The labels of one sequence while it is annotated, saved on every change.

What the store holds (pixels, 1-based frames, integer track ids >= 1):

- **anchors**, the points the user owns: *clicks* (``conf = 1``) and points *pre-placed
  from motion* on a frame the user stepped to (``conf < 1``, see :meth:`SequenceStore.preplace`);
- **fills**: the frames between two anchors of a track filled by the propagation of
  ``pstrack propagate`` (:func:`~pstrack.labels.propagate.propagate_points`, ``conf < 1``),
  recomputed whenever an anchor of that track changes;
- **not-visible marks** ``(frame, id)``: the object is not on that frame; a mark removes
  the point there and cuts the track: no fill and no pre-placement crosses it;
- **flags** ``(frame, id)``: a pseudo box the user found wrong (the box as shown);
- **drawn boxes** ``(frame, id)``: a box the user dragged on the frame (top-left xywh pixels),
  with a click at its centre; TFP writes it as it is (:mod:`pstrack.pseudo.drawn_boxes`).

Files, all written atomically (temporary file, fsync, rename) on every change, before the
change is acknowledged:

- ``<points>/<seq>.txt``: the points file every pstrack command reads, ``frame,id,x,y[,conf]``
  (the text of :func:`~pstrack.labels.points.write_points`): anchors and fills; a click has
  ``conf = 1``, every machine-placed point ``conf < 1``, so ``pstrack pseudo`` weighs its box
  down. Coordinates are kept at the file's 0.01 px, confidences at its 1e-4;
- ``<points>/annotate/<seq>.json``, written next: what the points file cannot say (which
  ``conf < 1`` rows are pre-placed rather than filled, the not-visible marks, the flags, the
  counters) and the hash of the points file it goes with;
- ``<points>/annotate/<seq>.flags.txt``: ``frame,id,x,y,w,h,score`` of the flagged pseudo
  boxes (top-left xywh pixels, ``score`` the ``S_joint`` shown);
- ``<points>/drawn/<seq>.txt``: the drawn boxes, ``frame,id,x,y,w,h`` (the file ``pstrack
  pseudo`` reads, :mod:`pstrack.labels.drawn_boxes`), read back on opening.

On opening, a points file whose hash is the one the state file names is read back exactly
(fills recomputed, the same values). A points file that differs (changed by someone else, or
the server stopped between the two renames) or has no state file (e.g. one written by
``pstrack points``) is imported with every row kept as an anchor (``conf = 1`` a click,
``conf < 1`` a pre-placed point), so nothing in it is lost; a warning says so.

Several tabs: every change names one ``(frame, id)`` and is applied to the server's state
as it arrives, so tabs never overwrite each other's other points; on the *same* point the
last write wins. Each tab (``client``) has its own undo history (in memory, not kept over a
restart); undoing a change is refused with :class:`ConflictError` when another tab has
written that point since. One server per points folder: a second store on the same
folder is refused (an ``flock`` on ``<points>/annotate/.lock``).
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pstrack.data.motio import MAX_EXACT_INT
from pstrack.errors import PstrackError, warn
from pstrack.fsutil import atomic_write_text, check_name
from pstrack.labels.drawn_boxes import DrawnBoxes, drawn_boxes_path, format_drawn_boxes, read_drawn_boxes
from pstrack.labels.points import (
    PointTable,
    annotation_cost,
    format_points,
    points_path,
    read_points,
)
from pstrack.labels.propagate import METHODS, default_max_gap, propagate_points
from pstrack.motion.fill import DEFAULT_TAU, propagated_confidence

STATE_VERSION = 2
IDLE_CAP_S = 60.0          # a pause longer than this between two changes is not counted as work
KINDS = ("click", "motion", "fill")


class ConflictError(PstrackError):
    """A change refused because another tab changed the same point since (undo)."""


@dataclass
class Anchor:
    """A point the user owns: ``kind`` ``click`` (conf 1) or ``motion`` (pre-placed, conf < 1);
    ``x, y`` pixels."""

    x: float
    y: float
    conf: float
    kind: str


def state_dir(points_dir: str | Path) -> Path:
    """Folder of the annotation state files inside a points folder."""
    return Path(points_dir) / "annotate"


def state_path(points_dir: str | Path, name: str) -> Path:
    return state_dir(points_dir) / f"{check_name(name, 'sequence name')}.json"


def flags_path(points_dir: str | Path, name: str) -> Path:
    return state_dir(points_dir) / f"{check_name(name, 'sequence name')}.flags.txt"


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


class FolderLock:
    """An exclusive ``flock`` on ``<points>/annotate/.lock`` for the life of a server."""

    def __init__(self, points_dir: str | Path):
        import fcntl

        path = state_dir(points_dir) / ".lock"
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(path, "a+")  # noqa: SIM115 -- held open: the flock lives as long as the file
        try:
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._fh.close()
            raise PstrackError("another pstrack annotate is serving this points folder "
                               "(two servers would overwrite each other)", path) from None

    def release(self) -> None:
        if not self._fh.closed:
            self._fh.close()      # closing the file drops the flock


class SequenceStore:
    """The annotation of one sequence (see the module docstring).

    Args:
        name: sequence name (the points file is ``<points_dir>/<name>.txt``).
        width, height: image size (pixels); points must lie in ``[0, width] x [0, height]``.
        frames: 1-based frame numbers that have an image.
        points_dir: the points folder.
        every: keyframe spacing K (the page steps K frames; fills span up to ``max_gap``).
        method: propagation method of the fills (``linear``, ``kalman``, ``flow``).
        tau: confidence decay of fills and pre-placed points, frames.
        max_gap: longest gap filled or pre-placed across, frames (default ``3 * K``).
        frames_fn: frame number -> RGB image (needed by ``flow`` only).
        clock: seconds (``time.monotonic`` by default; tests pass their own).
    """

    def __init__(self, name: str, width: int, height: int, frames, points_dir: str | Path,
                 every: int = 1, method: str = "linear", tau: float = DEFAULT_TAU,
                 max_gap: int | None = None, frames_fn=None, clock=time.monotonic):
        if every < 1:
            raise PstrackError(f"--every must be >= 1 (got {every})")
        if method not in METHODS:
            raise PstrackError(f"unknown propagation method {method!r} (known: {', '.join(METHODS)})")
        self.name, self.width, self.height = name, int(width), int(height)
        self.frames = sorted(int(k) for k in frames)
        self._frame_set = set(self.frames)
        self.points_dir = Path(points_dir)
        self.every, self.method, self.tau = int(every), method, float(tau)
        self.max_gap = int(max_gap) if max_gap is not None else default_max_gap(self.every)
        self.frames_fn = frames_fn
        self.clock = clock
        self.lock = threading.RLock()
        self.anchors: dict[tuple[int, int], Anchor] = {}
        self.hidden: set[tuple[int, int]] = set()
        self.flags: dict[tuple[int, int], dict] = {}
        self.boxes: dict[tuple[int, int], list[float]] = {}   # drawn boxes, top-left xywh pixels
        self.versions: dict[tuple[str, int, int], int] = {}   # (what, frame, id) -> rev of its last write
        self.fills: dict[int, dict[int, tuple[float, float, float]]] = {}   # id -> frame -> (x, y, conf)
        self.frame_rev: dict[int, int] = {}
        self.rev = 0
        self.clicks = 0
        self.seconds = 0.0
        self._last_change: float | None = None
        self._undo: dict[str, list[dict]] = {}
        self._prev_versions: dict = {}
        self._points_sha = ""
        self._chunks: dict[int, tuple[str, bool]] = {}    # frame -> (format_points text, any conf < 1)
        self._load()

    # ------------------------------------------------------------------------------
    # paths
    @property
    def points_file(self) -> Path:
        return points_path(self.points_dir, self.name)

    @property
    def state_file(self) -> Path:
        return state_path(self.points_dir, self.name)

    @property
    def flags_file(self) -> Path:
        return flags_path(self.points_dir, self.name)

    @property
    def drawn_file(self) -> Path:
        return drawn_boxes_path(self.points_dir, self.name)

    def drawn(self) -> DrawnBoxes | None:
        """The drawn boxes (pixels), or ``None`` when there are none."""
        with self.lock:
            items = sorted(self.boxes.items())
        if not items:
            return None
        return DrawnBoxes.make([f for (f, _), _ in items], [i for (_, i), _ in items], [b for _, b in items])

    # ------------------------------------------------------------------------------
    # reading
    def table(self) -> PointTable:
        """Every point (anchors and fills) as a :class:`PointTable` (pixels), sorted."""
        with self.lock:
            rows = [(f, i, a.x, a.y, a.conf) for (f, i), a in self.anchors.items()]
            rows += [(f, i, x, y, c) for i, fr in self.fills.items() for f, (x, y, c) in fr.items()]
        if not rows:
            return PointTable.make([], [], np.zeros((0, 2)), [])
        arr = np.array(rows, dtype=np.float64)
        return PointTable.make(arr[:, 0], arr[:, 1], arr[:, 2:4], arr[:, 4]).sorted()

    def ids(self) -> list[int]:
        """Every track id that has an anchor, a mark or a flag, sorted."""
        with self.lock:
            keys = set(self.anchors) | self.hidden | set(self.flags) | set(self.boxes)
            return sorted({i for _, i in keys})

    def frame_points(self, k: int) -> list[dict]:
        """The points of frame ``k``: ``{"id", "x", "y", "conf", "kind"}`` (pixels), by id."""
        with self.lock:
            out = [{"id": i, "x": a.x, "y": a.y, "conf": a.conf, "kind": a.kind}
                   for (f, i), a in self.anchors.items() if f == k]
            for i, fr in self.fills.items():
                if k in fr:
                    x, y, c = fr[k]
                    out.append({"id": i, "x": x, "y": y, "conf": c, "kind": "fill"})
        return sorted(out, key=lambda p: p["id"])

    def trails(self, k: int, length: int = 5) -> dict[int, list[list[float]]]:
        """Per id, ``[frame, x, y]`` of its points on the ``length`` frames before ``k``
        (pixels, oldest first)."""
        out: dict[int, list[list[float]]] = {}
        with self.lock:
            for (f, i), a in self.anchors.items():
                if k - length <= f < k:
                    out.setdefault(i, []).append([f, a.x, a.y])
            for i, fr in self.fills.items():
                for f, (x, y, _) in fr.items():
                    if k - length <= f < k:
                        out.setdefault(i, []).append([f, x, y])
        return {i: sorted(v) for i, v in sorted(out.items())}

    def frame_state(self, k: int, trail: int = 5) -> dict:
        """Everything the page draws for frame ``k`` (JSON-ready)."""
        self.check_frame(k)
        with self.lock:
            return {"frame": k, "rev": self.rev, "points": self.frame_points(k),
                    "hidden": sorted(i for f, i in self.hidden if f == k),
                    "flags": sorted(i for f, i in self.flags if f == k),
                    "boxes": [{"id": i, "x": b[0], "y": b[1], "w": b[2], "h": b[3]}
                              for (f, i), b in sorted(self.boxes.items()) if f == k],
                    "trails": {str(i): v for i, v in self.trails(k, trail).items()},
                    "ids": self.ids(), "stats": self.stats()}

    def changed_since(self, rev: int) -> list[int]:
        """Frames changed after revision ``rev`` (for other tabs to redraw)."""
        with self.lock:
            return sorted(f for f, r in self.frame_rev.items() if r > rev)

    def stats(self) -> dict:
        """The counters the page shows: clicks, objects, frames done, seconds spent, points
        in the file, and :func:`~pstrack.labels.points.annotation_cost` of the user's clicks
        against one box per point."""
        with self.lock:
            n_points = len(self.anchors) + sum(len(fr) for fr in self.fills.values())
            done = {f for f, _ in self.anchors} | {f for f, _ in self.hidden}
            return {"clicks": self.clicks, "objects": len({i for _, i in self.anchors}),
                    "frames_done": len(done), "frames": len(self.frames),
                    "seconds": round(self.seconds, 1), "points": n_points,
                    "motion_points": sum(a.kind == "motion" for a in self.anchors.values()),
                    "cost": annotation_cost(self.clicks, n_points)}

    # ------------------------------------------------------------------------------
    # changes (each: one undo step, written before it returns)
    def set_point(self, frame: int, tid: int, x: float, y: float, client: str = "") -> dict:
        """A click: the point of ``tid`` on ``frame`` is ``(x, y)`` pixels (added, moved, or a
        pre-placed / filled point corrected: it becomes a click). Clears a not-visible mark."""
        self.check_frame(frame)
        self._check_id(tid)
        x, y = self._check_xy(x, y)
        x, y = round(x, 2), round(y, 2)          # what the points file holds
        with self.lock:
            before = self.clicks
            self.clicks += 1
            return self._apply(client, [(frame, tid, Anchor(x, y, 1.0, "click"), False)], before)

    def set_box(self, frame: int, tid: int, box, client: str = "") -> dict:
        """A drawn box: ``tid``'s box on ``frame`` is ``box`` (top-left x, y, width, height,
        pixels; centre inside the image), and its point a click at the box's centre. Deleting
        the point (or marking it not visible) removes the box too."""
        self.check_frame(frame)
        self._check_id(tid)
        b = [float(v) for v in box]
        if len(b) != 4 or not all(math.isfinite(v) for v in b) or b[2] <= 0 or b[3] <= 0:
            raise PstrackError("a drawn box is 4 numbers x, y, w, h (pixels) with w, h > 0", frame=frame)
        x, y = self._check_xy(b[0] + b[2] / 2, b[1] + b[3] / 2)
        b = [round(v, 2) for v in b]
        with self.lock:
            before = self.clicks
            self.clicks += 1
            return self._apply(client, [(frame, tid, Anchor(round(x, 2), round(y, 2), 1.0, "click"), False)], before,
                               boxes={(frame, tid): b})

    def delete_point(self, frame: int, tid: int, client: str = "") -> dict:
        """Remove the point of ``tid`` on ``frame``: an anchor is deleted; a filled point,
        which would come back from its keyframes, becomes a not-visible mark."""
        self.check_frame(frame)
        with self.lock:
            if (frame, tid) in self.anchors:
                return self._apply(client, [(frame, tid, None, False)])
            if frame in self.fills.get(tid, {}):
                return self._apply(client, [(frame, tid, None, True)])
        raise PstrackError(f"id {tid} has no point on this frame", frame=frame)

    def set_hidden(self, frame: int, tid: int, hidden: bool = True, client: str = "") -> dict:
        """Mark ``tid`` as not visible on ``frame`` (its point there is removed) or unmark it."""
        self.check_frame(frame)
        self._check_id(tid)
        with self.lock:
            if hidden:
                return self._apply(client, [(frame, tid, None, True)])
            cur = self.anchors.get((frame, tid))
            return self._apply(client, [(frame, tid, cur, False)])

    def preplace(self, frame: int, client: str = "") -> dict:
        """Identity help on a frame the user steps to: every track whose last anchor lies
        before ``frame`` (at most ``max_gap`` frames, no not-visible mark in between) and that
        has no point or mark on ``frame`` gets a point moved on by its motion: constant
        velocity from its last two anchors (one anchor: the same position), clipped into
        the image, ``conf = c_last * exp(-d / tau)`` with ``d`` frames from its last anchor.
        Returns the change (``placed``: the ids placed)."""
        self.check_frame(frame)
        with self.lock:
            changes = []
            for tid, rows in self._anchor_frames().items():
                before = [f for f in rows if f < frame]
                if not before or any(f >= frame for f in rows):
                    continue
                if (frame, tid) in self.hidden or frame in self.fills.get(tid, {}):
                    continue
                f1 = before[-1]
                if frame - f1 > self.max_gap or self._hidden_between(tid, f1, frame):
                    continue
                a1 = self.anchors[(f1, tid)]
                x, y = a1.x, a1.y
                if len(before) > 1:
                    f0 = before[-2]
                    a0 = self.anchors[(f0, tid)]
                    if f1 - f0 <= self.max_gap and not self._hidden_between(tid, f0, f1):
                        vx, vy = (a1.x - a0.x) / (f1 - f0), (a1.y - a0.y) / (f1 - f0)
                        x, y = a1.x + vx * (frame - f1), a1.y + vy * (frame - f1)
                x = round(float(np.clip(x, 0, self.width)), 2)
                y = round(float(np.clip(y, 0, self.height)), 2)
                conf = round(float(propagated_confidence(frame - f1, a1.conf, self.tau)), 4)
                changes.append((frame, tid, Anchor(x, y, conf, "motion"), False))
            if not changes:
                return {"rev": self.rev, "frames": [], "placed": []}
            out = self._apply(client, changes)
            out["placed"] = [c[1] for c in changes]
            return out

    def accept(self, frame: int, client: str = "") -> dict:
        """The user confirms the pre-placed and filled points of ``frame``: they become
        clicks (``conf = 1``) where they are."""
        self.check_frame(frame)
        with self.lock:
            changes = [(frame, p["id"], Anchor(round(p["x"], 2), round(p["y"], 2), 1.0, "click"), False)
                       for p in self.frame_points(frame) if p["kind"] != "click"]
            if not changes:
                return {"rev": self.rev, "frames": []}
            return self._apply(client, changes)

    def set_flag(self, frame: int, tid: int, flagged: bool = True, box=None, score: float | None = None,
                 note: str = "", client: str = "") -> dict:
        """Flag (or unflag) the pseudo box of ``tid`` on ``frame``; ``box`` is the box as shown,
        top-left xywh pixels, ``score`` its ``S_joint``."""
        self.check_frame(frame)
        self._check_id(tid)
        value = None
        if flagged:
            b = [float(v) for v in (box if box is not None else [math.nan] * 4)]
            if len(b) != 4:
                raise PstrackError("a flagged box needs 4 numbers x, y, w, h (pixels)", frame=frame)
            value = {"box": b, "score": float("nan") if score is None else float(score), "note": str(note)[:200]}
        with self.lock:
            return self._apply_flag(client, frame, tid, value)

    def undo(self, client: str = "") -> dict:
        """Undo the last change of ``client``; refused (:class:`ConflictError`) when another
        tab wrote one of its points since. ``{"undone": False}`` when there is nothing to undo."""
        with self.lock:
            stack = self._undo.get(client) or []
            if not stack:
                return {"undone": False, "rev": self.rev, "frames": []}
            step = stack[-1]
            for key in step["keys"]:
                if self.versions.get(key, 0) != step["rev"]:
                    what, f, i = key
                    raise ConflictError(f"cannot undo: another tab changed id {i} on frame {f} since",
                                        frame=f)
            stack.pop()
            rev = self._next_rev()
            touched = set()
            for (what, f, i), before in step["before"].items():
                key = (what, f, i)
                if what == "pt":
                    if before is None:
                        self.anchors.pop((f, i), None)
                    else:
                        self.anchors[(f, i)] = Anchor(**before)
                elif what == "hid":
                    (self.hidden.add if before else self.hidden.discard)((f, i))
                elif what == "box":
                    if before is None:
                        self.boxes.pop((f, i), None)
                    else:
                        self.boxes[(f, i)] = list(before)
                else:
                    if before is None:
                        self.flags.pop((f, i), None)
                    else:
                        self.flags[(f, i)] = dict(before)
                # the key is back at its version before the step, so that this tab's earlier
                # steps on it stay undoable while a write by another tab still blocks them
                prev = step["prev_versions"].get(key, 0)
                if prev:
                    self.versions[key] = prev
                else:
                    self.versions.pop(key, None)
                touched.add((f, i))
            self.clicks = step["clicks_before"]
            frames = self._after_change(touched, rev)
            return {"undone": True, "rev": rev, "frames": frames}

    # ------------------------------------------------------------------------------
    # internals
    def check_frame(self, k: int) -> None:
        """Raise :class:`PstrackError` unless frame ``k`` (an integer) has an image."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise PstrackError(f"frames are integers (got {k!r})")
        if int(k) not in self._frame_set:
            raise PstrackError(f"frame {k} has no image (frames {self.frames[0]}-{self.frames[-1]})"
                               if self.frames else "the sequence has no frames", frame=int(k))

    @staticmethod
    def _check_id(tid: int) -> None:
        if isinstance(tid, bool) or not isinstance(tid, (int, np.integer)) or not 1 <= tid <= MAX_EXACT_INT:
            raise PstrackError(f"track ids are integers in 1..{MAX_EXACT_INT} (got {tid!r})")

    def _check_xy(self, x: float, y: float) -> tuple[float, float]:
        if any(isinstance(v, bool) or not isinstance(v, (int, float, np.number)) for v in (x, y)):
            raise PstrackError(f"point coordinates are numbers of pixels (got {x!r}, {y!r})")
        x, y = float(x), float(y)
        if not (math.isfinite(x) and math.isfinite(y)) or not (0 <= x <= self.width and 0 <= y <= self.height):
            raise PstrackError(f"point ({x:g}, {y:g}) lies outside the {self.width}x{self.height} image")
        return x, y

    def _next_rev(self) -> int:
        self.rev += 1
        now = self.clock()
        if self._last_change is not None:
            self.seconds += min(max(now - self._last_change, 0.0), IDLE_CAP_S)
        self._last_change = now
        return self.rev

    def _apply(self, client: str, changes, clicks_before: int | None = None, boxes: dict | None = None) -> dict:
        """Apply ``[(frame, id, Anchor or None, hidden)]`` as one undo step and save;
        ``clicks_before`` is the click count an undo restores; ``boxes``: ``{(frame, id): xywh}``
        drawn boxes set by the step (a point removed takes its drawn box with it)."""
        boxes = boxes or {}
        clicks_before = self.clicks if clicks_before is None else clicks_before
        before: dict = {}
        rev = self._next_rev()
        touched = set()
        self._prev_versions = {}
        for f, i, anchor, hide in changes:
            box_changes = (f, i) in boxes or (anchor is None and (f, i) in self.boxes)
            for what in ("pt", "hid") + (("box",) if box_changes else ()):
                self._prev_versions[(what, f, i)] = self.versions.get((what, f, i), 0)
            a_old = self.anchors.get((f, i))
            before[("pt", f, i)] = None if a_old is None else dict(vars(a_old))
            before[("hid", f, i)] = (f, i) in self.hidden
            if box_changes:
                old_box = self.boxes.get((f, i))
                before[("box", f, i)] = None if old_box is None else list(old_box)
                if (f, i) in boxes:
                    self.boxes[(f, i)] = boxes[(f, i)]
                else:
                    self.boxes.pop((f, i), None)
                self.versions[("box", f, i)] = rev
            if anchor is None:
                self.anchors.pop((f, i), None)
            else:
                self.anchors[(f, i)] = anchor
            (self.hidden.add if hide else self.hidden.discard)((f, i))
            self.versions[("pt", f, i)] = rev
            self.versions[("hid", f, i)] = rev
            touched.add((f, i))
        self._push_undo(client, before, rev, clicks_before)
        return {"rev": rev, "frames": self._after_change(touched, rev)}

    def _apply_flag(self, client: str, frame: int, tid: int, value) -> dict:
        old = self.flags.get((frame, tid))
        self._prev_versions = {("flag", frame, tid): self.versions.get(("flag", frame, tid), 0)}
        rev = self._next_rev()
        if value is None:
            self.flags.pop((frame, tid), None)
        else:
            self.flags[(frame, tid)] = value
        self.versions[("flag", frame, tid)] = rev
        self._push_undo(client, {("flag", frame, tid): None if old is None else dict(old)}, rev, self.clicks)
        return {"rev": rev, "frames": self._after_change({(frame, tid)}, rev, refill=False)}

    def _push_undo(self, client: str, before: dict, rev: int, clicks_before: int) -> None:
        stack = self._undo.setdefault(client, [])
        stack.append({"before": before, "keys": list(before), "rev": rev, "clicks_before": clicks_before,
                      "prev_versions": dict(self._prev_versions)})
        del stack[:-500]

    def _after_change(self, touched, rev: int, refill: bool = True) -> list[int]:
        """Recompute the fills of the touched tracks, note the changed frames, save."""
        frames = {f for f, _ in touched}
        if refill:
            for tid in {i for _, i in touched}:
                old = dict(self.fills.get(tid, {}))
                self._refill(tid)
                new = self.fills.get(tid, {})
                frames |= {f for f in set(old) | set(new) if old.get(f) != new.get(f)}
        for f in frames:
            self.frame_rev[f] = rev
        self._save(frames)
        return sorted(frames)

    def _anchor_frames(self) -> dict[int, list[int]]:
        out: dict[int, list[int]] = {}
        for f, i in self.anchors:
            out.setdefault(i, []).append(f)
        return {i: sorted(v) for i, v in out.items()}

    def _hidden_between(self, tid: int, f1: int, f2: int) -> bool:
        """Whether ``tid`` has a not-visible mark on a frame in ``(f1, f2]``."""
        return any(i == tid and f1 < f <= f2 for f, i in self.hidden)

    def _refill(self, tid: int) -> None:
        """The fills of one track: :func:`propagate_points` over each run of its anchors that
        no not-visible mark cuts; nothing on a frame with a mark or without image."""
        frames = sorted(f for f, i in self.anchors if i == tid)
        self.fills.pop(tid, None)
        if len(frames) < 2:
            return
        marks = sorted(f for f, i in self.hidden if i == tid)
        run, runs = 0, []
        for n, f in enumerate(frames):
            if n and any(frames[n - 1] < m < f for m in marks):
                run += 1
            runs.append(run + 1)
        xy = np.array([[self.anchors[(f, tid)].x, self.anchors[(f, tid)].y] for f in frames])
        conf = np.array([self.anchors[(f, tid)].conf for f in frames])
        table = PointTable.make(frames, runs, xy, conf)
        frames_fn = None
        if self.method == "flow":
            frames_fn = (lambda k: self.frames_fn(k) if k in self._frame_set else None)
        full = propagate_points(table, self.method, frames_fn, max_gap=self.max_gap, tau=self.tau,
                                image_size=(self.width, self.height))
        new = {}
        anchor_set = set(frames)
        for f, (x, y), c in zip(full.frame, full.xy, full.conf):
            f = int(f)
            if f in anchor_set or f not in self._frame_set or (f, tid) in self.hidden:
                continue
            new[f] = (float(x), float(y), float(c))
        if new:
            self.fills[tid] = new

    # ------------------------------------------------------------------------------
    # files
    def _state_dict(self, points_sha: str) -> dict:
        """What the points file cannot say: which rows are pre-placed (the other rows with
        ``conf < 1`` are fills), the marks, the flags, the counters."""
        motion = [v for (f, i), a in sorted(self.anchors.items()) if a.kind == "motion" for v in (f, i)]
        return {
            "version": STATE_VERSION, "sequence": self.name, "rev": self.rev,
            "every": self.every, "method": self.method,
            "motion": motion, "hidden": [v for f, i in sorted(self.hidden) for v in (f, i)],
            "flags": [[f, i, v["box"], v["score"], v["note"]] for (f, i), v in sorted(self.flags.items())],
            "clicks": self.clicks, "seconds": self.seconds, "points_sha": points_sha,
        }

    def _flags_text(self) -> str:
        lines = []
        for (f, i), v in sorted(self.flags.items()):
            x, y, w, h = v["box"]
            lines.append(f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{v['score']:.4f}\n")
        return "".join(lines)

    def _points_text(self, changed=None) -> str:
        """The text :func:`~pstrack.labels.points.write_points` writes for :meth:`table`,
        made of per-frame :func:`~pstrack.labels.points.format_points` chunks of which only
        the ``changed`` frames (all when ``None``) are formatted again."""
        if changed is None:
            self._chunks.clear()
            changed = {f for f, _ in self.anchors} | {f for fr in self.fills.values() for f in fr}
        changed = set(changed)
        rows: dict[int, list] = {f: [] for f in changed}
        for (f, i), a in self.anchors.items():
            if f in rows:
                rows[f].append((i, a.x, a.y, a.conf))
        for i, fr in self.fills.items():
            for f in changed.intersection(fr):
                x, y, c = fr[f]
                rows[f].append((i, x, y, c))
        for f, r in rows.items():
            if not r:
                self._chunks.pop(f, None)
                continue
            arr = np.array(r, np.float64)
            table = PointTable.make(np.full(len(r), f), arr[:, 0], arr[:, 1:3], arr[:, 3])
            self._chunks[f] = (format_points(table), bool(np.any(table.conf < 1)))
        with_conf = any(has for _, has in self._chunks.values())
        # format_points writes the conf column on every row when any row has conf < 1
        return "".join(text if has or not with_conf else text.replace("\n", ",1.0000\n")
                       for _, (text, has) in sorted(self._chunks.items()))

    def _save(self, changed=None) -> None:
        """The points file (the text :func:`~pstrack.labels.points.write_points` writes, see
        :meth:`_points_text`), then the state file naming the points file's hash, then the
        flags file; each atomically."""
        text = self._points_text(changed)
        sha = _sha(text)
        if sha != self._points_sha or not self.points_file.is_file():
            atomic_write_text(self.points_file, text)
        self._points_sha = sha
        atomic_write_text(self.state_file, json.dumps(self._state_dict(sha), separators=(",", ":")))
        flags_text = self._flags_text()
        if flags_text or self.flags_file.is_file():
            atomic_write_text(self.flags_file, flags_text)
        drawn = self.drawn()
        if drawn is not None:
            atomic_write_text(self.drawn_file, format_drawn_boxes(drawn))
        elif self.drawn_file.is_file():
            self.drawn_file.unlink()

    def _load(self) -> None:
        if self.drawn_file.is_file():
            b = read_drawn_boxes(self.drawn_file, self.width, self.height)
            self.boxes = {(int(f), int(i)): [round(float(v), 2) for v in row]
                          for f, i, row in zip(b.frame, b.id, b.xywh)}
        state = None
        if self.state_file.is_file():
            try:
                state = json.loads(self.state_file.read_text())
            except (OSError, ValueError) as exc:
                raise PstrackError(f"unreadable annotation state ({exc}); move it away to start "
                                   "again from the points file", self.state_file) from None
            if not isinstance(state, dict):
                raise PstrackError("malformed annotation state: not a JSON object; move it away to start "
                                   "again from the points file", self.state_file)
            if state.get("version") != STATE_VERSION or state.get("sequence") != self.name:
                raise PstrackError("annotation state of another version or sequence", self.state_file)
        text = self.points_file.read_text() if self.points_file.is_file() else None
        if state is None:
            if text is not None:
                self._import(text, set())
                self._save()
            return
        try:
            motion = self._read_state(state)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise PstrackError(f"malformed annotation state ({type(exc).__name__}: {exc}); move it away to "
                               "start again from the points file", self.state_file) from None
        if text is None:
            self._save()
            return
        if _sha(text) == state["points_sha"]:
            self._import(text, motion, fills_known=True)
            self._points_sha = _sha(text)
            if self._points_text() != text:      # fills of another --every / --method: rewrite
                self._save()
            return
        warn(f"{self.points_file}: differs from the annotation state (changed outside pstrack annotate, or "
             "the server stopped between two writes); every row is kept as a label "
             "(conf 1: a click, conf < 1: a pre-placed point)")
        self._import(text, None)
        self._save()

    def _read_state(self, state: dict) -> set:
        """Counters, not-visible marks and flags of a state file; returns the pre-placed
        ``(frame, id)``. A value of the wrong type raises ``TypeError`` / ``ValueError``."""
        def whole(v) -> int:
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_EXACT_INT:
                raise ValueError(f"{v!r} is not an integer in 0..{MAX_EXACT_INT}")
            return v

        def pairs(key) -> set:
            flat = state[key]
            if not isinstance(flat, list) or len(flat) % 2:
                raise ValueError(f"'{key}' is not a list of frame, id pairs")
            return {(whole(flat[n]), whole(flat[n + 1])) for n in range(0, len(flat), 2)}

        self.rev = whole(state["rev"])
        self.hidden = pairs("hidden")
        self.flags = {(whole(f), whole(i)): {"box": [float(v) for v in b], "score": float(sc), "note": str(n)}
                      for f, i, b, sc, n in state["flags"]}
        self.clicks = whole(state["clicks"])
        self.seconds = float(state["seconds"])
        if not math.isfinite(self.seconds) or self.seconds < 0:
            raise ValueError(f"seconds {self.seconds!r} is not a time")
        return pairs("motion")

    def _import(self, text: str, motion: set | None, fills_known: bool = False) -> None:
        """The anchors of a points file (checked like any points file): ``conf = 1`` rows are
        clicks; with ``fills_known`` the ``conf < 1`` rows in ``motion`` are pre-placed points
        and the others fills (recomputed here); else every ``conf < 1`` row is a pre-placed
        point."""
        pts = read_points(self.points_file, self.width, self.height) if text.strip() else None
        if pts is None:
            return
        off = np.flatnonzero(~np.isin(pts.frame, self.frames))
        if len(off):
            raise PstrackError(f"points row labels frame {int(pts.frame[off[0]])}, which has no image",
                               self.points_file, int(pts.line[off[0]]))
        for f, i, (x, y), c in zip(pts.frame, pts.id, pts.xy, pts.conf):
            key = (int(f), int(i))
            if c >= 1:
                self.anchors[key] = Anchor(round(float(x), 2), round(float(y), 2), 1.0, "click")
            elif not fills_known or key in motion:
                self.anchors[key] = Anchor(round(float(x), 2), round(float(y), 2), round(float(c), 4), "motion")
        for tid in {int(i) for i in pts.id}:
            self._refill(tid)
