"""Importing clicks: files from a labelling tool -> a points folder.

:func:`import_points` reads CVAT for video (:mod:`.cvat`), Label Studio (:mod:`.label_studio`)
or CSV (:mod:`.csv_points`) files, matches each click set to a sequence of the dataset,
checks it (:func:`~pstrack.formats.clicks.to_points`) and writes ``<out>/<sequence>.txt``
(``frame,id,x,y[,conf]``, pixels, 1-based frames), the drawn boxes (CVAT box tracks, Label Studio rectangles) to
``<out>/drawn/<sequence>.txt`` (:mod:`pstrack.labels.drawn_boxes`), ``<out>/classes.json`` and
``<out>/config.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pstrack.errors import PstrackError
from pstrack.formats import IMPORT_FORMATS


@dataclass
class ImportConfig:
    """What ``pstrack import`` was asked (written beside the points it makes)."""

    fmt: str = "cvat-video"
    files: list[str] = field(default_factory=list)
    data: str = ""
    out: str = ""
    sequence: str | None = None
    split: str | None = None
    frame_offset: int = 0
    keyframes_only: bool = False
    overwrite: bool = False


def _read(cfg: ImportConfig, path: Path):
    if cfg.fmt == "cvat-video":
        from pstrack.formats.cvat import read_cvat_points

        return [read_cvat_points(path, cfg.frame_offset, cfg.keyframes_only)]
    if cfg.fmt == "label-studio":
        from pstrack.formats.label_studio import read_label_studio_points

        return read_label_studio_points(path)
    if cfg.fmt == "csv":
        from pstrack.formats.csv_points import read_csv_points

        return read_csv_points(path)
    raise PstrackError(f"unknown import format '{cfg.fmt}' (one of {', '.join(IMPORT_FORMATS)})")


def _match(clicks, by_name: dict, cfg: ImportConfig):
    """The sequence a click set labels: the name inside the file, --sequence, the file's
    name, or the dataset's only sequence."""
    if clicks.sequence in by_name:
        return by_name[clicks.sequence]
    if cfg.sequence:
        if cfg.sequence not in by_name:
            raise PstrackError(f"--sequence {cfg.sequence}: no such sequence under {cfg.data} "
                               f"(found: {', '.join(sorted(by_name))})")
        return by_name[cfg.sequence]
    stem = Path(str(clicks.source).split(":")[0]).stem
    if stem in by_name:
        return by_name[stem]
    if len(by_name) == 1:
        return next(iter(by_name.values()))
    named = f" (it names '{clicks.sequence}')" if clicks.sequence else ""
    raise PstrackError(f"cannot tell which sequence these clicks label{named}; pass --sequence NAME "
                       f"(sequences: {', '.join(sorted(by_name))})", clicks.source)


def import_points(fmt: str, files, data, out, sequence: str | None = None, split: str | None = None,
                  frame_offset: int = 0, keyframes_only: bool = False, overwrite: bool = False) -> dict:
    """Import clicks; write ``<out>/<seq>.txt``, ``classes.json`` and ``config.yaml``.

    Returns ``{sequence: {"points", "tracks", "frames": (first, last), "classes"}}``.
    Bad input (see :mod:`pstrack.formats`) raises :class:`PstrackError` naming the file
    and line or element. A points file already in ``out`` that holds other points (an
    earlier import, clicks made with ``pstrack annotate``) is not replaced unless
    ``overwrite``; then its sequence's classes are replaced too, not merged.
    """
    from pstrack.config import save_config
    from pstrack.data.sequence import find_sequences
    from pstrack.formats.clicks import to_drawn_boxes, to_points, write_classes
    from pstrack.labels.drawn_boxes import drawn_boxes_path, format_drawn_boxes, write_drawn_boxes
    from pstrack.labels.points import write_point_files

    cfg = ImportConfig(fmt, [str(f) for f in files], str(data), str(out), sequence, split, frame_offset,
                       keyframes_only, overwrite)
    by_name = {s.name: s for s in find_sequences(data, split=split)}
    tables, classes, sources, drawn = {}, {}, {}, {}
    for f in files:
        for clicks in _read(cfg, Path(f)):
            seq = _match(clicks, by_name, cfg)
            if seq.name in tables:
                raise PstrackError(f"sequence '{seq.name}' is labelled twice: here and in {sources[seq.name]}",
                                   clicks.source)
            tables[seq.name] = to_points(clicks, seq)
            drawn[seq.name] = to_drawn_boxes(clicks, seq)
            classes[seq.name] = {t: clicks.labels.get(t, "object") for t in set(tables[seq.name].id.tolist())}
            sources[seq.name] = clicks.source
    out = Path(out)
    if not overwrite:
        for name in sorted(tables):
            box_path = drawn_boxes_path(out, name)
            boxes = "" if drawn[name] is None else format_drawn_boxes(drawn[name])
            if box_path.exists() and box_path.read_text() != boxes:
                raise PstrackError(f"already holds other drawn boxes for sequence '{name}'; pass --overwrite to "
                                   "replace them, or import into another --out", box_path)
    write_point_files(out, tables, overwrite)
    summary = {}
    for name, pts in sorted(tables.items()):
        if drawn[name] is not None:
            write_drawn_boxes(drawn_boxes_path(out, name), drawn[name])
        else:                           # an earlier import's boxes must not outlive it
            drawn_boxes_path(out, name).unlink(missing_ok=True)
        summary[name] = {"points": len(pts), "tracks": len(set(pts.id.tolist())),
                         "frames": (int(pts.frame.min()), int(pts.frame.max())),
                         "classes": sorted(set(classes[name].values())),
                         "interpolated": int((pts.conf < 1).sum()),
                         "drawn": 0 if drawn[name] is None else len(drawn[name])}
    write_classes(out, classes, replace=overwrite)
    save_config(cfg, out / "config.yaml")
    return summary
