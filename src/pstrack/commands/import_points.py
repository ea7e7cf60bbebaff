"""``pstrack import``: clicks from a labelling tool -> a points folder.

``pstrack import --from cvat-video|label-studio|csv FILE [FILE ...] --data ROOT --out DIR``
writes ``<DIR>/<sequence>.txt`` (``frame,id,x,y[,conf]``, pixels, 1-based frames) for
every sequence the files label, ``<DIR>/classes.json`` (each track's label, its class)
and ``<DIR>/config.yaml``. The formats are described in :mod:`pstrack.formats`.

Python: :func:`import_points` ``(fmt, files, data, out, ...) -> dict``.
"""

from __future__ import annotations

import argparse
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


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="exported annotation file(s)")
    p.add_argument("--from", dest="fmt", required=True, choices=IMPORT_FORMATS,
                   help="cvat-video: CVAT for video 1.1 XML or its export zip; label-studio: JSON export "
                        "of keypoint tasks; csv: frame,id,x,y[,conf,label,sequence] with a header")
    p.add_argument("--data", required=True, help="dataset root (the sequences the clicks label)")
    p.add_argument("--out", required=True, help="points folder to write <sequence>.txt to")
    p.add_argument("--sequence", help="the sequence a file labels when its content and name do not tell")
    p.add_argument("--split", help="dataset split (e.g. train)")
    p.add_argument("--frame-offset", type=int, default=0,
                   help="CVAT: add N to every frame (a task cut from a later part of the video); default 0")
    p.add_argument("--keyframes-only", action="store_true",
                   help="CVAT: keep only the frames a person clicked (keyframe=1), dropping CVAT's "
                        "interpolation, for 'pstrack propagate'")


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
                  frame_offset: int = 0, keyframes_only: bool = False) -> dict:
    """Import clicks; write ``<out>/<seq>.txt``, ``classes.json`` and ``config.yaml``.

    Returns ``{sequence: {"points", "tracks", "frames": (first, last), "classes"}}``.
    Bad input (see :mod:`pstrack.formats`) raises :class:`PstrackError` naming the file
    and line or element.
    """
    from pstrack.config import save_config
    from pstrack.data.sequence import find_sequences
    from pstrack.formats.clicks import to_points, write_classes
    from pstrack.labels.points import points_path, write_points

    cfg = ImportConfig(fmt, [str(f) for f in files], str(data), str(out), sequence, split, frame_offset,
                       keyframes_only)
    by_name = {s.name: s for s in find_sequences(data, split=split)}
    tables, classes, sources = {}, {}, {}
    for f in files:
        for clicks in _read(cfg, Path(f)):
            seq = _match(clicks, by_name, cfg)
            if seq.name in tables:
                raise PstrackError(f"sequence '{seq.name}' is labelled twice: here and in {sources[seq.name]}",
                                   clicks.source)
            tables[seq.name] = to_points(clicks, seq)
            classes[seq.name] = {t: clicks.labels.get(t, "object") for t in set(tables[seq.name].id.tolist())}
            sources[seq.name] = clicks.source
    out = Path(out)
    summary = {}
    for name, pts in sorted(tables.items()):
        write_points(points_path(out, name), pts)
        summary[name] = {"points": len(pts), "tracks": len(set(pts.id.tolist())),
                         "frames": (int(pts.frame.min()), int(pts.frame.max())),
                         "classes": sorted(set(classes[name].values())),
                         "interpolated": int((pts.conf < 1).sum())}
    write_classes(out, classes)
    save_config(cfg, out / "config.yaml")
    return summary


def run(args: argparse.Namespace) -> int:
    summary = import_points(args.fmt, args.files, args.data, args.out, args.sequence, args.split,
                            args.frame_offset, args.keyframes_only)
    for name, s in summary.items():
        extra = f", {s['interpolated']} with conf < 1 (interpolated or occluded)" if s["interpolated"] else ""
        print(f"{name}: {s['points']} points, {s['tracks']} tracks, frames {s['frames'][0]}-{s['frames'][1]}, "
              f"classes {', '.join(s['classes'])}{extra} -> {Path(args.out) / (name + '.txt')}")
    return 0
