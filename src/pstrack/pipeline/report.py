"""The pipeline's results as a Markdown table (:func:`results_table`) and an HTML page
(:func:`write_pipeline_report`): the scores where there is gt, and everywhere the tracks
and boxes per sequence, the loss curves, the pseudo-box pictures and a tracked clip."""

from __future__ import annotations

from pathlib import Path

from pstrack.pipeline.plan import METRIC_KEYS
from pstrack.viz.report import write_report


def _counts_lines(results: dict) -> list[str]:
    lines = []
    for mode, s in results["scores"].items():
        for name, c in s.get("counts", {}).items():
            lines.append(f"| {mode} | {name} | {c['tracks']} | {c['boxes']} |")
    return lines


def results_table(results: dict) -> str:
    """Markdown: the scores of the scored label modes (metrics as percentages, the ratio
    as is), then the tracks and boxes per sequence of each mode that was not scored (no gt)."""
    lines = []
    scored = {m: s for m, s in results["scores"].items() if s.get("combined")}
    if scored:
        lines += ["| supervision | " + " | ".join(METRIC_KEYS) + " |", "|---|" + "---|" * len(METRIC_KEYS)]
        for mode, s in scored.items():
            c = s["combined"]
            lines.append(f"| {mode} | " + " | ".join(f"{100 * c[k]:.1f}" for k in METRIC_KEYS) + " |")
        if "ratio" in results:
            lines.append("| ratio point/box | " + " | ".join(f"{results['ratio'][k]:.2f}" for k in METRIC_KEYS)
                         + " |")
    unscored = {m: s for m, s in results["scores"].items() if not s.get("combined")}
    if unscored:
        if lines:
            lines.append("")
        lines += ["Not scored (no gt): tracks and boxes per sequence", "",
                  "| supervision | sequence | tracks | boxes |", "|---|---|---|---|"]
        lines += _counts_lines({"scores": unscored})
    return "\n".join(lines)


def write_pipeline_report(pipe, results: dict) -> Path:
    """``work/report.html``: the table, counts, loss curves, a pseudo-label picture, a tracked clip."""
    work = pipe.work
    scores = results["scores"]
    rows = {f"{m}-supervised": s["combined"] for m, s in scores.items() if s.get("combined")}
    split = results.get("split", {})
    notes = list(results.get("skipped", []))
    if scores:
        first = next(iter(scores.values()))
        notes.append((f"Scored on {', '.join(first['sequences'])}" if rows else
                      f"Not scored (no gt); tracked {', '.join(first['counts'])}")
                     + (f", frames {split['score']}" if split.get("score") else ", all frames")
                     + (f"; thresholds and checkpoint chosen on frames {split['val']}" if split.get("val") else "")
                     + ".")
    for mode, s in scores.items():
        t = s["timing"]
        counts = ", ".join(f"{n} {c['tracks']} tracks / {c['boxes']} boxes" for n, c in s.get("counts", {}).items())
        notes.append(f"{mode}: detector {t['detector_fps']:.1f} fps, association {t['association_fps']:.0f} fps, "
                     f"end to end {t['fps']:.1f} fps on {t['frames']} frames; {counts}.")
    for mode, files in results.get("exports", {}).items():
        notes.append(f"{mode} tracks exported: " + ", ".join(f"{fmt} ({len(f)} files)" for fmt, f in files.items()))
    notes.append("Time per step (s): " + ", ".join(f"{k} {v:.0f}" for k, v in results["timings"].items()))
    images = [(f"loss curves, {m}-supervised", work / f"run_{m}" / "losses.png") for m in scores]
    images += [("pseudo boxes: naive (red) and TFP (green), points in yellow", p)
               for p in sorted((work / "pseudo_picture").rglob("*.png"))[:2]]
    videos = [(f"{m}-supervised tracks on {p.stem}", p)
              for m in scores for p in sorted((work / f"tracks_{m}").glob("*.mp4"))[:1]]
    return write_report(work / "report.html", "pstrack: point- vs box-supervised tracking", rows,
                        results.get("ratio"), notes, images, videos)
