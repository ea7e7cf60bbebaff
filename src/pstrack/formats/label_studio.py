"""Label Studio JSON: keypoint clicks in, ``videorectangle`` tracks out.

Import — a Label Studio JSON export of an image project labelled with ``KeyPointLabels``,
one task per frame::

    [{"id": 7, "data": {"image": ".../PETS09-S2L1/img1/000001.jpg"},
      "annotations": [{"result": [
         {"id": "r1", "type": "keypointlabels", "original_width": 768, "original_height": 576,
          "value": {"x": 41.2, "y": 60.5, "keypointlabels": ["person"]}},
         {"id": "r1", "type": "number", "value": {"number": 3}}]}]}]

``x`` / ``y`` are percent of the image. A ``rectanglelabels`` region (a box drawn with
``RectangleLabels``, ``x, y, width, height`` percent, no rotation) is a drawn box
(:mod:`pstrack.labels.drawn_boxes`) of its track, its centre the track's point on that frame
unless a keypoint of the track is there. The **track id** is a per-region ``Number`` (or
``TextArea``) result sharing the keypoint's region ``id`` (labelling config:
``<Number name="track" toName="image" perRegion="true"/>``); without one, a label ending in a
number is read as class and id (``person-3``, ``person 3``, ``3``). The **frame** is
``data.frame`` when given, else the last run of digits in the image file name (``000001.jpg``
and Label Studio's uploaded ``1a2b3c4d-000001.jpg`` are frame 1). The **sequence** is
``data.sequence`` when given, else the folder above ``img1/`` in the image path, else the
one the command names. A cancelled annotation is skipped; a task with two annotations is
an error.

Export — one task per sequence holding one ``videorectangle`` result per track: its
``sequence`` lists ``{frame, x, y, width, height, enabled, rotation, time}`` keyframes
(frames 1-based, box in percent, ``time = frame / fps`` seconds) with ``enabled: false`` on
each segment's last frame, which ends the box's lifespan there.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path, PurePosixPath
from urllib.parse import parse_qs, unquote, urlparse

from pstrack.data.motio import MAX_EXACT_INT
from pstrack.errors import PstrackError
from pstrack.formats.boxes import BoxSet, segments
from pstrack.formats.clicks import DEFAULT_CLASS, ClickSet
from pstrack.fsutil import atomic_write_text

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
_TRAILING_ID = re.compile(r"^(.*?)[\s_#:\-]*(\d+)$")
_DIGITS = re.compile(r"(\d+)")


def _load_json(path: Path):
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise PstrackError("no such file", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PstrackError(f"cannot read Label Studio file: {exc}", path) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        ends = exc.pos >= len(text.rstrip()) or exc.msg.startswith("Unterminated string")
        what = "truncated JSON file" if ends else "malformed JSON"
        raise PstrackError(f"{what}: {exc.msg} (column {exc.colno})", path, exc.lineno) from None


def _image_ref(data: dict) -> str | None:
    if isinstance(data.get("image"), str):
        return data["image"]
    for v in data.values():
        if isinstance(v, str) and PurePosixPath(urlparse(v).path).suffix.lower() in IMAGE_EXTS:
            return v
    return None


def _image_path(ref: str) -> PurePosixPath:
    """The file path inside an image reference (URL, Label Studio local-files ``?d=``)."""
    url = urlparse(ref)
    d = parse_qs(url.query).get("d")
    return PurePosixPath(unquote(d[0] if d else url.path))


def _is_number(v) -> bool:
    """A JSON number (``true`` / ``false`` are not), finite."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _integer(v, what: str, where: str, path: Path, text: bool = False) -> int:
    """``v`` as an int: a JSON number that is one (``3``, ``3.0``), with ``text`` also a text
    holding one (``"3"``); ``3.7``, ``true``, ``nan`` or a list are errors naming ``what``."""
    if isinstance(v, str) and text:
        try:
            v = float(v.strip())
        except ValueError:
            raise PstrackError(f"{where}: {what} {v!r} is not an integer", path) from None
    if not _is_number(v) or v != int(v) or abs(v) > MAX_EXACT_INT:
        raise PstrackError(f"{where}: {what} {v!r} is not an integer", path)
    return int(v)


def _frame_and_sequence(task: dict, where: str, path: Path) -> tuple[int, str | None]:
    data = task["data"]
    ref = _image_ref(data)
    img = _image_path(ref) if ref else None
    frame = data.get("frame")
    if frame is None:
        runs = _DIGITS.findall(img.stem) if img else []
        if not runs:
            raise PstrackError(f"{where}: cannot tell the frame: give data.frame or name the images by "
                               "frame number (000001.jpg)", path)
        frame = int(runs[-1])
    frame = _integer(frame, "data.frame", where, path, text=True)
    seq = data.get("sequence")
    if seq is not None and not isinstance(seq, str):
        raise PstrackError(f"{where}: data.sequence {seq!r} is not a text", path)
    if seq is None and img is not None and "img1" in img.parts[:-1]:
        i = len(img.parts) - 1 - img.parts[::-1].index("img1")
        seq = img.parts[i - 1] if i >= 1 else None
    return frame, (str(seq) if seq is not None else None)


def _track_id(region: dict, extras: list[dict], where: str, path: Path) -> tuple[int, str]:
    value = region["value"]
    labels = value.get("keypointlabels") or value.get("rectanglelabels") or value.get("labels") or []
    if not isinstance(labels, list) or not all(isinstance(s, str) for s in labels):
        raise PstrackError(f"{where}: keypointlabels {labels!r} is not a list of label names", path)
    if len(set(labels)) > 1:
        raise PstrackError(f"{where}: keypoint has {len(labels)} labels {labels!r}; give one", path)
    label = labels[0].strip() if labels else ""
    for ex in extras:
        v = ex.get("value", {}) if isinstance(ex, dict) else None
        if not isinstance(v, dict):
            raise PstrackError(f"{where}: a per-region result has no 'value' object", path)
        text = v.get("text")
        if isinstance(text, list):
            if len(text) > 1:
                raise PstrackError(f"{where}: per-region track id {text!r} holds {len(text)} texts", path)
            text = text[0] if text else None
        if "number" in v:
            return _integer(v["number"], "per-region track id", where, path), label or DEFAULT_CLASS
        if text is not None:
            return _integer(text, "per-region track id", where, path, text=True), label or DEFAULT_CLASS
    m = _TRAILING_ID.match(label)
    if not m:
        raise PstrackError(f"{where}: keypoint has no track id: add a per-region Number named e.g. 'track', "
                           "or use labels ending in the id ('person-3')", path)
    return int(m.group(2)), m.group(1).strip() or DEFAULT_CLASS


_REGIONS = ("keypointlabels", "keypoint", "rectanglelabels", "rectangle")


def _box_row(r: dict, value: dict, frame: int, tid: int, size, where: str, path: Path) -> dict:
    """A drawn box (top-left xywh pixels) from a rectangle result (percent of the image)."""
    for key in ("width", "height"):
        if not _is_number(value.get(key)) or value[key] <= 0:
            raise PstrackError(f"{where}: rectangle '{key}' {value.get(key)!r} is not a positive percent "
                               "of the image", path)
    if _is_number(value.get("rotation")) and value["rotation"] != 0:
        raise PstrackError(f"{where}: a rotated rectangle ({value['rotation']} degrees); pstrack boxes are upright",
                           path)
    w, h = size
    return {"frame": frame, "id": tid, "x": value["x"] / 100 * w, "y": value["y"] / 100 * h,
            "w": value["width"] / 100 * w, "h": value["height"] / 100 * h, "conf": 1.0, "line": 0,
            "where": where, "source_frame": frame}


def read_label_studio_points(path: str | Path) -> list[ClickSet]:
    """Clicks of a Label Studio JSON export of keypoint tasks (see the module docstring),
    one :class:`ClickSet` per sequence named (``sequence`` ``None`` where none is).
    Pixels (percent times ``original_width`` / ``original_height``) and 1-based frames."""
    path = Path(path)
    tasks = _load_json(path)
    if isinstance(tasks, dict):
        tasks = [tasks]
    if not isinstance(tasks, list):
        raise PstrackError("not a Label Studio export: expected a list of tasks", path)
    by_seq: dict[str | None, dict] = {}
    for n, task in enumerate(tasks):
        tid_name = task.get("id", n) if isinstance(task, dict) else n
        where = f"task {tid_name}"
        if not isinstance(task, dict) or not isinstance(task.get("data"), dict):
            raise PstrackError(f"{where}: a task needs a 'data' object", path)
        anns = task.get("annotations") or []
        if not isinstance(anns, list) or not all(isinstance(a, dict) for a in anns):
            raise PstrackError(f"{where}: 'annotations' is not a list of objects", path)
        anns = [a for a in anns if not a.get("was_cancelled")]
        if not anns:
            continue
        if len(anns) > 1:
            raise PstrackError(f"{where} has {len(anns)} annotations; keep one per task before exporting", path)
        frame, seq = _frame_and_sequence(task, where, path)
        results = anns[0].get("result") or []
        if not isinstance(results, list) or not all(isinstance(r, dict) for r in results):
            raise PstrackError(f"{where}: 'result' is not a list of objects", path)
        extras: dict[str, list[dict]] = {}
        for r in results:
            if r.get("type") not in _REGIONS:
                extras.setdefault(str(r.get("id")), []).append(r)
        group = by_seq.setdefault(seq, {"rows": [], "labels": {}, "size": None, "size_where": "", "boxes": []})
        for r in results:
            if r.get("type") not in _REGIONS:
                continue
            rw = f"{where} result '{r.get('id')}'"
            value = r.get("value")
            if not isinstance(value, dict):
                raise PstrackError(f"{rw}: missing 'value'", path)
            for key in ("x", "y"):
                if key not in value:
                    raise PstrackError(f"{rw}: value is missing '{key}' (percent of the image)", path)
                if not _is_number(value[key]):
                    raise PstrackError(f"{rw}: value '{key}' {value[key]!r} is not a finite number "
                                       "(percent of the image)", path)
            for key in ("original_width", "original_height"):
                if key not in r:
                    raise PstrackError(f"{rw}: missing '{key}' (the image size in pixels)", path)
                if _integer(r[key], key, rw, path) <= 0:
                    raise PstrackError(f"{rw}: '{key}' {r[key]!r} is not a positive image size in pixels", path)
            size = (int(r["original_width"]), int(r["original_height"]))
            if group["size"] is None:
                group["size"], group["size_where"] = size, f"{rw} original_width/height"
            elif size != group["size"]:
                raise PstrackError(f"{rw}: image size {size[0]}x{size[1]} differs from "
                                   f"{group['size'][0]}x{group['size'][1]} ({group['size_where']})", path)
            tid, cls = _track_id(r, extras.get(str(r.get("id")), []), rw, path)
            previous = group["labels"].setdefault(tid, cls)
            if previous != cls:
                raise PstrackError(f"{rw}: track {tid} is '{cls}' here but '{previous}' elsewhere", path)
            if r["type"] in ("rectanglelabels", "rectangle"):
                group["boxes"].append(_box_row(r, value, frame, tid, size, rw, path))
                continue
            group["rows"].append({"frame": frame, "id": tid, "x": value["x"] / 100 * size[0],
                                  "y": value["y"] / 100 * size[1], "conf": 1.0, "line": 0, "where": rw})
    sets = []
    for seq, g in by_seq.items():
        clicked = {(r["frame"], r["id"]) for r in g["rows"]}
        g["rows"] += [{**b, "x": b["x"] + b["w"] / 2, "y": b["y"] + b["h"] / 2} for b in g["boxes"]
                      if (b["frame"], b["id"]) not in clicked]
        if g["rows"]:
            sets.append(ClickSet.build(path, seq, g["rows"], g["labels"], g["size"], None, g["size_where"]))
            sets[-1].boxes = g["boxes"]
    if not sets:
        raise PstrackError("no keypoint results in any annotation", path)
    return sets


def label_config(boxes: BoxSet | None = None, classes: list[str] | None = None, fps: float = 25.0) -> str:
    """The Label Studio labelling config the exported video tasks fit."""
    names = classes if classes is not None else (boxes.classes() if boxes is not None else [DEFAULT_CLASS])
    labels = "".join(f'\n    <Label value="{n}"/>' for n in names)
    return (f'<View>\n  <Labels name="videoLabels" toName="video" allowEmpty="true">{labels}\n  </Labels>\n'
            f'  <Video name="video" value="$video" framerate="{fps:g}"/>\n'
            f'  <VideoRectangle name="box" toName="video"/>\n</View>\n')


def video_task(seq, boxes: BoxSet, video_url: str) -> dict:
    """One Label Studio video task (dict) holding the tracks of ``boxes`` on ``seq``."""
    length = max(int(seq.length), int(boxes.frame.max(initial=0)))
    fps = float(seq.fps)
    results = []
    for tid, rows in boxes.tracks().items():
        items = []
        for a, b in segments(boxes.frame[rows]):
            for j, r in enumerate(rows[a:b]):
                x, y, w, h = (float(v) for v in boxes.xywh[r])
                k = int(boxes.frame[r])
                items.append({"frame": k, "enabled": j < b - a - 1, "rotation": 0,
                              "x": 100 * x / seq.width, "y": 100 * y / seq.height,
                              "width": 100 * w / seq.width, "height": 100 * h / seq.height,
                              "time": k / fps})
        results.append({"id": f"track-{tid}", "type": "videorectangle", "from_name": "box", "to_name": "video",
                        "origin": "prediction", "score": round(float(boxes.score[rows].mean()), 4),
                        "meta": {"text": [(f"pstrack track {tid}, mean {boxes.score_name} "
                                           f"{float(boxes.score[rows].mean()):.3f}")]},
                        "value": {"framesCount": length, "duration": length / fps, "sequence": items,
                                  "labels": [boxes.label(tid)]}})
    return {"data": {"video": video_url, "sequence": seq.name},
            "annotations": [{"result": results, "was_cancelled": False, "ground_truth": False}]}


def write_label_studio_video(path: str | Path, seq, boxes: BoxSet, video_url: str) -> Path:
    """Write ``[video_task(...)]`` as JSON to ``path`` atomically (Label Studio's import)."""
    return atomic_write_text(path, json.dumps([video_task(seq, boxes, video_url)], indent=1) + "\n")
