"""Plain CSV clicks, the fallback for any tool: a header, then one click per row.

Columns (by header name, any order): ``frame,id,x,y`` required (1-based MOT frames,
pixels), optional ``conf`` (in [0, 1], default 1), ``label`` (or ``class``: the object's
class) and ``sequence`` (the sequence name, for a file holding several).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from pstrack.data.motio import MAX_EXACT_INT
from pstrack.errors import PstrackError
from pstrack.formats.clicks import DEFAULT_CLASS, ClickSet

REQUIRED = ("frame", "id", "x", "y")


def read_csv_points(path: str | Path) -> list[ClickSet]:
    """Clicks of a CSV file with a header (see the module docstring), one
    :class:`ClickSet` per sequence named (``None`` where the file names none). A missing
    column, a short row or a value that is not a number is an error naming the line."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise PstrackError("no such file", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PstrackError(f"cannot read CSV file: {exc}", path) from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if not header:
        raise PstrackError("empty CSV file: expected a header 'frame,id,x,y'", path, 1)
    cols = [h.strip().lower() for h in header]
    missing = [c for c in REQUIRED if c not in cols]
    if missing:
        raise PstrackError(f"CSV header lacks the column(s) {', '.join(missing)} (need frame,id,x,y)", path, 1)
    idx = {c: i for i, c in enumerate(cols)}
    label_col = idx.get("label", idx.get("class"))
    groups: dict[str | None, dict] = {}
    for lineno, row in enumerate(reader, start=2):
        if not any(v.strip() for v in row):
            continue
        if len(row) < len(cols):
            raise PstrackError(f"row has {len(row)} values, the header {len(cols)}", path, lineno)
        try:
            frame = float(row[idx["frame"]])
            tid = float(row[idx["id"]])
            x, y = float(row[idx["x"]]), float(row[idx["y"]])
            conf = float(row[idx["conf"]]) if "conf" in idx and row[idx["conf"]].strip() else 1.0
        except ValueError:
            raise PstrackError(f"not a number in {','.join(row)!r}", path, lineno) from None
        if not all(math.isfinite(v) for v in (frame, tid, x, y, conf)):
            raise PstrackError(f"non-finite value in {','.join(row)!r}", path, lineno)
        if frame < 1 or frame != int(frame) or tid != int(tid) or max(frame, abs(tid)) > MAX_EXACT_INT:
            raise PstrackError(f"frame must be an integer in 1..{MAX_EXACT_INT} and id an integer", path, lineno)
        if not 0 <= conf <= 1:
            raise PstrackError(f"conf {conf:g} is not in [0, 1]", path, lineno)
        seq = row[idx["sequence"]].strip() if "sequence" in idx else None
        g = groups.setdefault(seq or None, {"rows": [], "labels": {}})
        label = row[label_col].strip() if label_col is not None else ""
        previous = g["labels"].setdefault(int(tid), label or DEFAULT_CLASS)
        if previous != (label or DEFAULT_CLASS):
            raise PstrackError(f"track {int(tid)} is '{label or DEFAULT_CLASS}' here but '{previous}' on an "
                               "earlier row: one track, one class", path, lineno)
        g["rows"].append({"frame": int(frame), "id": int(tid), "x": x, "y": y, "conf": conf,
                          "line": lineno, "where": ""})
    if not groups:
        raise PstrackError("CSV file has a header but no clicks", path)
    return [ClickSet.build(path, seq, g["rows"], g["labels"]) for seq, g in groups.items()]
