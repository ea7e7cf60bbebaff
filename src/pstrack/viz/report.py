"""The HTML report of a pipeline run: the results table, loss curves, the pseudo-label
picture and a rendered clip, in one self-describing page beside the files it links."""

from __future__ import annotations

import html
import os
from pathlib import Path

from pstrack.fsutil import atomic_write_text

METRICS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")


def _rel(path: Path | None, base: Path) -> str | None:
    if path is None or not Path(path).exists():
        return None
    return html.escape(os.path.relpath(path, base))


def results_table_html(rows: dict[str, dict], ratio: dict[str, float] | None = None) -> str:
    """An HTML table: one row per label mode (metrics in [0, 1] shown as percentages)."""
    head = "".join(f"<th>{m}</th>" for m in METRICS)
    body = []
    for name, m in rows.items():
        cells = "".join(f"<td>{100 * m[k]:.1f}</td>" for k in METRICS)
        body.append(f"<tr><th>{html.escape(name)}</th>{cells}</tr>")
    if ratio:
        cells = "".join(f"<td>{ratio[k]:.2f}</td>" for k in METRICS)
        body.append(f"<tr><th>ratio point / box</th>{cells}</tr>")
    return f"<table><tr><th></th>{head}</tr>{''.join(body)}</table>"


def write_report(path: str | Path, title: str, rows: dict[str, dict], ratio: dict[str, float] | None,
                 notes: list[str], images: list[tuple[str, Path]], videos: list[tuple[str, Path]]) -> Path:
    """Write ``path`` (HTML). ``images`` and ``videos`` are (caption, file) pairs, linked
    relative to the report so that the folder can be moved as a whole; videos should be
    written by :class:`~pstrack.viz.video.FrameWriter` (H.264 mp4) so that browsers play
    them. Files that do not exist are left out."""
    path = Path(path)
    base = path.parent
    parts = [f"<h1>{html.escape(title)}</h1>", results_table_html(rows, ratio)]
    parts += [f"<p>{html.escape(n)}</p>" for n in notes]
    for caption, img in images:
        src = _rel(img, base)
        if src:
            parts.append(f"<figure><img src='{src}'><figcaption>{html.escape(caption)}</figcaption></figure>")
    for caption, vid in videos:
        src = _rel(vid, base)
        if src:
            parts.append(f"<figure><video src='{src}' controls loop muted playsinline preload='metadata'></video>"
                         f"<figcaption>{html.escape(caption)} (<a href='{src}'>{src}</a>)</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:4px 10px;text-align:right}img,video{max-width:100%}")
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>{''.join(parts)}</body></html>\n")
    return atomic_write_text(path, page)
