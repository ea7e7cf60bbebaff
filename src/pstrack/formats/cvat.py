"""CVAT for video 1.1 XML: clicks in (``<points>`` tracks), boxes out (``<box>`` tracks).

The file (bare ``annotations.xml`` or CVAT's export zip holding it) is
``<annotations><version>1.1</version><meta><task>...<original_size>`` then one
``<track id label>`` per object. Each child row has ``frame`` (0-based task frame),
``outside`` (1: the object has left; the row ends the track's segment), ``occluded`` and
``keyframe`` (1: drawn by a person; 0: interpolated by CVAT between keyframes).

Import (``<points frame points="x,y" ...>``): CVAT frame ``f`` becomes MOT frame
``f + 1 + frame_offset``; outside rows are dropped; an occluded click's confidence is
multiplied by :data:`~pstrack.formats.clicks.OCCLUDED_CONF`; a row CVAT interpolated gets
the confidence ``pstrack propagate`` gives a linearly propagated point at that distance
from the segment's nearest keyframe (``keyframes_only`` drops those rows instead, ready for
``pstrack propagate``). The track's label is its class.

Box tracks (``<box frame xtl ytl xbr ybr ...>``) are read too: a keyframe box (``keyframe="1"``)
is a drawn box (:mod:`pstrack.labels.drawn_boxes`) and its centre a point of confidence 1; a
box CVAT interpolated gives a point at its centre, with the confidence of an interpolated
click. A box track and a points track are one object when they have the same label and the
same ``group_id`` (CVAT: select both, Group, or ``G``), or, without a group, the same value
of a ``track_id`` attribute on their rows; the object takes the smaller of the two track
ids. On a frame where both tracks have a row the point is, in this order, the click, the
drawn box's centre, the interpolated click, the interpolated box's centre.

Export: one ``<track>`` per id with ``<box frame xtl ytl xbr ybr outside occluded
keyframe>`` rows (pixels, xyxy), every row a keyframe, plus an ``outside="1"`` row on the
frame after each segment's last frame; the score is the box attribute ``S_joint`` (pseudo
boxes) or ``score`` (tracks).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

from pstrack.errors import PstrackError, warn
from pstrack.formats.boxes import BoxSet, segments
from pstrack.formats.clicks import OCCLUDED_CONF, ClickSet
from pstrack.formats.xmltree import LinedTree, parse_xml
from pstrack.fsutil import atomic_write_text

VERSION = "1.1"


def _load(path: Path) -> LinedTree:
    if not path.is_file():
        raise PstrackError("no such file", path)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as z:
            names = [n for n in z.namelist() if Path(n).name == "annotations.xml"]
            if not names:
                raise PstrackError("CVAT export zip holds no annotations.xml", path)
            try:
                data = z.read(min(names, key=len))
            except (zipfile.BadZipFile, OSError) as exc:
                raise PstrackError(f"truncated or damaged zip: {exc}", path) from None
        return parse_xml(data, Path(f"{path}:annotations.xml"))
    return parse_xml(path.read_bytes(), path)


def _attr(tree: LinedTree, el: ET.Element, name: str, kind=str, default=None):
    value = el.get(name)
    if value is None:
        if default is not None:
            return default
        raise tree.error(f"<{el.tag}> is missing the attribute '{name}'", el)
    try:
        if kind is bool:
            if value.strip().lower() not in ("0", "1", "true", "false"):
                raise ValueError(value)
            return value.strip().lower() in ("1", "true")
        return kind(value)
    except ValueError:
        raise tree.error(f"<{el.tag}> attribute {name}={value!r} is not {'an integer' if kind is int else 'valid'}",
                         el) from None


def _meta(tree: LinedTree):
    """(task name, (width, height) or None, the size element) from <meta>."""
    meta = tree.root.find("meta")
    if meta is None:
        return None, None, None
    task = meta.find("task")
    if task is None:
        task = meta.find("job")
    if task is None:
        return None, None, None
    name = (task.findtext("name") or "").strip() or None
    size_el = task.find("original_size")
    if size_el is None:
        return name, None, None
    try:
        size = (int(size_el.findtext("width")), int(size_el.findtext("height")))
    except (TypeError, ValueError):
        raise tree.error("<original_size> needs integer <width> and <height>", size_el) from None
    return name, size, size_el


def read_cvat_points(path: str | Path, frame_offset: int = 0, keyframes_only: bool = False) -> ClickSet:
    """Clicks (and drawn boxes) of a CVAT for video 1.1 file (XML or export zip), see the
    module docstring.

    Pixels, MOT frames (1-based). Raises :class:`PstrackError` naming the file and line
    for a truncated file, a missing attribute, a row that is not one point or one box, two
    point (or two box) tracks of one object, or an export in another CVAT format.
    """
    from pstrack.motion.fill import propagated_confidence

    path = Path(path)
    tree = _load(path)
    root = tree.root
    if root.tag != "annotations":
        raise tree.error(f"not a CVAT file: the root element is <{root.tag}>, not <annotations>", root)
    tracks = root.findall("track")
    if not tracks and root.findall("image"):
        raise tree.error("this is a 'CVAT for images' export; export the task as 'CVAT for video 1.1'",
                         root.find("image"))
    name, size, size_el = _meta(tree)
    labels: dict[int, str] = {}
    ignored: dict[str, int] = {}
    parsed = []                         # (track id, kind, items, element)
    for track in tracks:
        tid = _attr(tree, track, "id", int)
        if tid in labels:
            raise tree.error(f"a second <track id=\"{tid}\">: two tracks with one id would be merged into "
                             "one object (and one class)", track)
        labels[tid] = _attr(tree, track, "label")
        items, kinds = _track_items(tree, track, ignored)
        if len(kinds) > 1:
            raise tree.error(f"<track id=\"{tid}\"> mixes <points> and <box> rows; a track is one or the other",
                             track)
        parsed.append((tid, kinds.pop() if kinds else "points", items, track))
    identity = _identities(tree, parsed, labels)
    # per object and frame the best row: a click, a drawn box's centre, an interpolated
    # click, an interpolated box's centre (in that order)
    best: dict[tuple[int, int], tuple[int, dict]] = {}
    boxes: list[dict] = []
    for tid, kind, items, _ in parsed:
        obj = identity[tid]
        items.sort(key=lambda r: r[0])
        seg, seg_of = 0, []
        for it in items:
            seg_of.append(seg)
            seg += it[1]                # an outside row closes the segment
        keys = {}
        for it, s in zip(items, seg_of):
            if not it[1] and it[3]:
                keys.setdefault(s, []).append(it[0])
        for it, s in zip(items, seg_of):
            frame, outside, occluded, keyframe, xy, box, el = it
            if outside or (keyframes_only and not keyframe):
                continue
            conf = 1.0
            if not keyframe:
                near = keys.get(s)
                d = min(abs(frame - k) for k in near) if near else 1
                conf = float(propagated_confidence(np.array([d], np.float64))[0])
            if occluded:
                conf *= OCCLUDED_CONF
            where = f"track {tid} <{kind} frame=\"{frame}\">"
            row = {"frame": frame + 1 + frame_offset, "id": obj, "x": xy[0], "y": xy[1], "conf": conf,
                   "line": tree.line(el) or 0, "where": where, "source_frame": frame}
            if box is not None and keyframe:
                boxes.append({**row, "w": box[2] - box[0], "h": box[3] - box[1], "x": box[0], "y": box[1]})
            rank = (0 if keyframe else 2) + (box is not None)
            key = (row["frame"], obj)
            if key not in best or rank < best[key][0]:
                best[key] = (rank, row)
    if ignored:
        warn(f"{path}: ignored " + ", ".join(f"{n} <{t}> rows" for t, n in sorted(ignored.items()))
             + "; pstrack imports <points> and <box> tracks only")
    rows = [row for _, row in best.values()]
    if not rows:
        raise PstrackError("no visible <points> or <box> rows in any <track>", path)
    out = ClickSet.build(path, name, rows, {identity[t]: lab for t, lab in labels.items()}, size,
                         tree.line(size_el) if size_el is not None else None,
                         "<original_size>" if size_el is not None else "")
    out.boxes = boxes
    return out


def _track_items(tree: LinedTree, track: ET.Element, ignored: dict) -> tuple[list, set]:
    """A track's rows ``(frame, outside, occluded, keyframe, (x, y), xyxy box or None,
    element)`` and the kinds of row it holds (``points``, ``box``)."""
    items, kinds = [], set()
    for el in track:
        if el.tag == "attribute":
            continue
        if el.tag not in ("points", "box"):
            ignored[el.tag] = ignored.get(el.tag, 0) + 1
            continue
        kinds.add(el.tag)
        frame = _attr(tree, el, "frame", int)
        outside = _attr(tree, el, "outside", bool, default=False)
        occluded = _attr(tree, el, "occluded", bool, default=False)
        keyframe = _attr(tree, el, "keyframe", bool, default=True)
        if frame < 0:
            raise tree.error(f"<{el.tag}> frame {frame} is negative", el)
        if el.tag == "box":
            box = tuple(_attr(tree, el, k, float) for k in ("xtl", "ytl", "xbr", "ybr"))
            if not (box[2] > box[0] and box[3] > box[1]):
                raise tree.error(f"<box> has no area (xtl {box[0]:g} ytl {box[1]:g} xbr {box[2]:g} ybr {box[3]:g})", el)
            items.append((frame, outside, occluded, keyframe, ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2), box, el))
            continue
        pts = _attr(tree, el, "points").strip()
        if ";" in pts:
            raise tree.error(f"<points> holds {pts.count(';') + 1} points; pstrack wants one click "
                             "per object per frame", el)
        try:
            x, y = (float(v) for v in pts.split(","))
        except ValueError:
            raise tree.error(f"<points> attribute points={pts!r} is not 'x,y'", el) from None
        items.append((frame, outside, occluded, keyframe, (x, y), None, el))
    return items, kinds


def _object_key(track: ET.Element, label: str):
    """What says two tracks are one object: the track's ``group_id``, else the value of a
    ``track_id`` attribute on its rows (with its label); ``None``: the track alone."""
    group = track.get("group_id")
    if group not in (None, "", "0"):
        return (label, "group", group.strip())
    for el in track.iter("attribute"):
        if (el.get("name") or "").strip().lower() in ("track_id", "track id") and (el.text or "").strip():
            return (label, "track_id", el.text.strip())
    return None


def _identities(tree: LinedTree, parsed: list, labels: dict[int, str]) -> dict[int, int]:
    """CVAT track id -> object id: tracks of one :func:`_object_key` (at most one points and
    one box track) share the smallest of their ids; a second track of one kind is an error."""
    groups: dict = {}
    for tid, kind, _, el in parsed:
        key = _object_key(el, labels[tid])
        if key is None:
            continue
        other = groups.setdefault(key, {})
        if kind in other:
            raise tree.error(f"<track id=\"{tid}\"> is a second {kind} track of the object of track "
                             f"{other[kind]} ({key[1]} {key[2]}); one object has at most one points and one box track", el)
        other[kind] = tid
    out = {tid: tid for tid, *_ in parsed}
    for members in groups.values():
        for tid in members.values():
            out[tid] = min(members.values())
    return out


def _sub(parent: ET.Element, tag: str, text=None, **attrs) -> ET.Element:
    el = ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})
    if text is not None:
        el.text = str(text)
    return el


def format_cvat_video(seq, boxes: BoxSet) -> str:
    """CVAT for video 1.1 XML of one sequence's boxes (see the module docstring); task
    frames are MOT frames minus one, the task spans the whole sequence."""
    length = max(int(seq.length), int(boxes.frame.max(initial=0)))
    root = ET.Element("annotations")
    _sub(root, "version", VERSION)
    task = _sub(_sub(root, "meta"), "task")
    for tag, value in (("id", 0), ("name", seq.name), ("size", length), ("mode", "interpolation"),
                       ("overlap", 0), ("start_frame", 0), ("stop_frame", length - 1), ("frame_filter", "")):
        _sub(task, tag, value)
    labels = _sub(task, "labels")
    for cls in boxes.classes():
        lab = _sub(labels, "label")
        _sub(lab, "name", cls)
        _sub(lab, "type", "rectangle")
        attr = _sub(_sub(lab, "attributes"), "attribute")
        for tag, value in (("name", boxes.score_name), ("mutable", "True"), ("input_type", "number"),
                           ("default_value", 0), ("values", "0\n1\n0.0001")):
            _sub(attr, tag, value)
    size = _sub(task, "original_size")
    _sub(size, "width", seq.width)
    _sub(size, "height", seq.height)
    for tid, rows in boxes.tracks().items():
        track = _sub(root, "track", id=tid, label=boxes.label(tid), source="auto")
        for a, b in segments(boxes.frame[rows]):
            seg = rows[a:b]
            for r in seg:
                _box(track, int(boxes.frame[r]) - 1, boxes.xywh[r], boxes.score_name, boxes.score[r], outside=0)
            last = seg[-1]
            if int(boxes.frame[last]) < length:          # the object leaves after its last frame
                _box(track, int(boxes.frame[last]), boxes.xywh[last], boxes.score_name, boxes.score[last], outside=1)
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _box(track: ET.Element, frame: int, xywh, score_name: str, score: float, outside: int) -> None:
    x, y, w, h = (float(v) for v in xywh)
    box = _sub(track, "box", frame=frame, outside=outside, occluded=0, keyframe=1, xtl=f"{x:.2f}",
               ytl=f"{y:.2f}", xbr=f"{x + w:.2f}", ybr=f"{y + h:.2f}", z_order=0)
    _sub(box, "attribute", f"{score:.4f}", name=score_name)


def write_cvat_video(path: str | Path, seq, boxes: BoxSet) -> Path:
    """Write :func:`format_cvat_video` to ``path`` atomically."""
    return atomic_write_text(path, format_cvat_video(seq, boxes))
