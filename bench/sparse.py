"""Points on keyframes only, propagated through time (issue 8), on PETS09-S2L1.

Protocol of bench/pets.py (training frames 1-397: fit on 1-317, choose on 318-397; score on
frames 398-795). For each K in
{1, 2, 5, 10}: the points a user would click on the keyframes 1, 1+K, ... of the training
frames (gt box centres plus ``--noise-sigma`` px, the same noise draws for every K) ->
``pstrack propagate`` (``--method``, default kalman) fills the frames between -> TFP ->
point-supervised training (PEWA + UGL) -> BYTE tracking of frames 398-795. Reports per K:

- clicks and annotation time by the paper's 0.7-0.9 s per point (7-10 s per box for
  comparison);
- point error of the propagated points against the true box centres (mean px, over all
  points and over the propagated ones only) and the true points lost (objects that enter
  or leave between keyframes, gaps longer than ``max_gap``);
- pseudo-box mean IoU against gt on the training frames (a lost point counts 0);
- HOTA, DetA, AssA, MOTA, IDF1 on frames 398-795 and the HOTA change against K = 1.

Every K runs in its own folder ``<work>/k<K>-<method>-noise<sigma>`` and resumes step by
step; ``--smoke`` runs the same on a tiny synthetic dataset (plumbing only). Writes
``<work>/sparse.md`` and ``<work>/sparse.json``.

Usage::

    .venv/bin/python bench/sparse.py [--work runs/sparse] [--ks 1,2,5,10] [--method kalman]
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ablations import (
    DATA,
    METRICS,
    add_schedule_arguments,
    check_row,
    data_label,
    markdown,
    parse_size,
    pct,
    protocol,
    run_row,
    write_report,
)

KS = (1, 2, 5, 10)
TARGET_K, TARGET_LOSS = 5, 2.0        # issue 8: K = 5 loses < 2 HOTA against K = 1


def in_range(table, frames: tuple[int, int] | None):
    """Rows of a table (anything with ``frame`` and ``select``) whose frame lies in ``frames``."""
    if frames is None:
        return table
    return table.select((table.frame >= frames[0]) & (table.frame <= frames[1]))


def make_keyframes(seqs, out: Path, every: int, frames: tuple[int, int] | None, noise_sigma: float,
                   seed: int) -> dict:
    """Write ``<out>/<seq>.txt``: the points (pixels) of keyframes 1, 1+K, ... within the
    training ``frames``, gt centres plus ``noise_sigma`` px of noise (the noise of every
    point is drawn before the keyframes are picked, so each K sees the same clicks).
    Returns the clicks, the gt boxes of the training frames and the annotation cost."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.labels.points import (
        annotation_cost,
        points_path,
        synthesize_points,
        write_points,
    )

    rng = np.random.default_rng(seed)
    clicks = boxes = 0
    for seq in seqs:
        pts = in_range(synthesize_points(read_gt(seq), seq.width, seq.height, noise_sigma, rng), frames)
        keys = pts.select((pts.frame - 1) % every == 0)
        write_points(points_path(out, seq.name), keys)
        clicks += len(keys)
        boxes += len(pts)
    return {"clicks": clicks, "boxes": boxes, "cost": annotation_cost(clicks, boxes)}


def propagate_and_score(data: str, seqs, keyframes: Path, out: Path, every: int, method: str,
                        max_gap: int | None, frames: tuple[int, int] | None) -> dict:
    """``pstrack propagate`` of ``keyframes`` into ``out``, then the point error (pixels)
    of the result against the true centres of the training ``frames``: per sequence
    (:func:`~pstrack.eval.point_errors.point_errors`) and pooled (``mean``, ``propagated_mean``,
    ``n``, ``n_propagated``, ``missing``, ``extra``)."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.eval.point_errors import point_errors
    from pstrack.labels.points import load_sequence_points, synthesize_points
    from pstrack.labels.propagate import default_max_gap, propagate_dataset

    # K is known here: pass the gap it implies rather than let propagate infer the spacing
    # (a track with a single keyframe would look like K = 1 to it)
    info = propagate_dataset(data, keyframes, out, method=method, max_gap=max_gap or default_max_gap(every))
    per_seq = {}
    for seq in seqs:
        truth = in_range(synthesize_points(read_gt(seq), seq.width, seq.height, 0.0), frames)
        keys = load_sequence_points(keyframes, seq)
        prop = load_sequence_points(out, seq)
        per_seq[seq.name] = point_errors(prop, truth, keys)
    n = sum(e["n"] for e in per_seq.values())
    n_prop = sum(e["propagated"]["n"] for e in per_seq.values())
    pooled = {
        "n": n,
        "mean": sum(e["n"] * e["mean"] for e in per_seq.values() if e["n"]) / n if n else float("nan"),
        "n_propagated": n_prop,
        "propagated_mean": (sum(e["propagated"]["n"] * e["propagated"]["mean"] for e in per_seq.values()
                                if e["propagated"]["n"]) / n_prop) if n_prop else float("nan"),
        "missing": sum(e["missing"] for e in per_seq.values()),
        "extra": sum(e["extra"] for e in per_seq.values()),
    }
    return {"pooled": pooled, "sequences": per_seq, "propagate": info["sequences"]}


def run_k(k: int, args, proto: dict, work: Path) -> dict:
    """Keyframes -> propagate -> pipeline (TFP, train, track, eval) for one K, resumable;
    returns ``{"keyframes", "propagation", "results"}``."""
    from pstrack.data.ranges import parse_frame_range
    from pstrack.pipeline import Pipeline

    cfg = k_config(k, args, proto, work)
    check_row(cfg, claim=True)
    kdir = Path(cfg.work)
    pipe = Pipeline(cfg, log=print if not args.smoke else (lambda *a: None))
    seqs = pipe.sequences(cfg.train_sequences)
    frames = parse_frame_range(cfg.train_frames)
    keys = pipe.step("keyframes", lambda: make_keyframes(seqs, kdir / "keyframes", k, frames,
                                                         args.noise_sigma, args.seed))
    prop = pipe.step("propagate", lambda: propagate_and_score(
        proto["data"], seqs, kdir / "keyframes", kdir / "points", k, args.method, args.max_gap, frames))
    results = run_row(cfg, log=pipe.log)
    return {"keyframes": keys, "propagation": prop, "results": results}


def k_folder(k: int, args) -> str:
    """Folder name of one K's run (K, method, noise and max_gap: what makes its points)."""
    gap = f"-gap{args.max_gap}" if args.max_gap else ""
    return f"k{k}-{args.method}-noise{args.noise_sigma:g}{gap}"


def k_config(k: int, args, proto: dict, work: Path):
    """The :class:`~pstrack.pipeline.PipelineConfig` of one K (points mode, own points folder)."""
    from pstrack.pipeline import PipelineConfig

    kdir = work / k_folder(k, args)
    return PipelineConfig(work=str(kdir), data=proto["data"], train_frames=proto["train_frames"],
                          eval_frames=proto["eval_frames"], points_dir=str(kdir / "points"),
                          seed=proto["seed"], train={**proto["train"], "model": dict(proto["model"])},
                          modes=["points"], render=False, device=args.device, progress=not args.smoke,
                          # docs/results.md's K table was linked without gap filling or smoothing, in
                          # float32, by validation's argmax, from pseudo boxes made before TFP's
                          # width_scale (default 0.85 since)
                          fill_gaps=0, smooth_seconds=0.0, precision="fp32", association_choice="argmax",
                          pseudo={"width_scale": 1.0})


def record(k: int, outcome: dict) -> dict:
    """One row of the table for the JSON (or the error)."""
    if "error" in outcome:
        return {"K": k, "error": outcome["error"]}
    res = outcome["results"]
    combined = res["scores"]["points"]["combined"]
    return {"K": k, "keyframes": outcome["keyframes"], "point_error": outcome["propagation"]["pooled"],
            "point_error_sequences": outcome["propagation"]["sequences"],
            "pseudo_quality": res["pseudo_quality"].get("tfp"),
            "metrics": {m: combined[m] for m in (*METRICS, "IDSW") if m in combined},
            "timings": res["timings"]}


def format_table(rows: list[dict]) -> str:
    """Markdown of the K table (metrics in %, errors in px, annotation time in minutes)."""
    header = ["K", "clicks", "clicks / K=1", "annotation min", "point error px (all)", "(propagated)",
              "points lost", "pseudo mean IoU", *METRICS, "dHOTA vs K=1"]
    base = next((r for r in rows if r["K"] == 1 and "metrics" in r), None)
    out = []
    for r in rows:
        if "error" in r:
            out.append([str(r["K"]), f"failed: {r['error']}"] + [""] * (len(header) - 2))
            continue
        c, e, m = r["keyframes"], r["point_error"], r["metrics"]
        cost = c["cost"]
        frac = f"{c['clicks'] / base['keyframes']['clicks']:.2f}" if base and base["keyframes"]["clicks"] else "-"
        prop = "-" if not e["n_propagated"] else f"{e['propagated_mean']:.2f}"
        lost = f"{e['missing']} ({e['missing'] / max(c['boxes'], 1):.1%})"
        d = f"{100 * (m['HOTA'] - base['metrics']['HOTA']):+.1f}" if base else "-"
        out.append([str(r["K"]), str(c["clicks"]), frac,
                     f"{60 * cost['point_hours_low']:.1f}-{60 * cost['point_hours_high']:.1f}", f"{e['mean']:.2f}", prop,
                     lost, f"{(r['pseudo_quality'] or {}).get('mean_iou', float('nan')):.3f}",
                     *(pct(m[k]) for k in METRICS), d])
    return markdown(header, out)


def checks(rows: list[dict]) -> list[str]:
    """Issue 8's target against the measured figures."""
    by = {r["K"]: r for r in rows if "metrics" in r}
    if 1 not in by or TARGET_K not in by:
        return []
    d = 100 * (by[TARGET_K]["metrics"]["HOTA"] - by[1]["metrics"]["HOTA"])
    frac = by[TARGET_K]["keyframes"]["clicks"] / max(by[1]["keyframes"]["clicks"], 1)
    ok = -d < TARGET_LOSS
    return [(f"K = {TARGET_K} against K = 1: {d:+.1f} HOTA with {frac:.2f} of the clicks "
             f"(target: a loss under {TARGET_LOSS:g} HOTA) -> {'met' if ok else 'NOT met'}")]


def build_parser() -> argparse.ArgumentParser:
    from pstrack.labels.propagate import METHODS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="the PETS09-S2L1 sequence folder")
    ap.add_argument("--work", default="runs/sparse", help="output folder (resumable)")
    ap.add_argument("--ks", default=",".join(str(k) for k in KS), help="keyframe spacings, comma separated")
    ap.add_argument("--method", choices=METHODS, default="kalman", help="propagation method")
    ap.add_argument("--max-gap", type=int, default=None,
                    help="longest keyframe gap filled, frames (default 3 K)")
    ap.add_argument("--noise-sigma", type=float, default=0.0, help="px of noise on the clicks")
    add_schedule_arguments(ap, "K")
    return ap


def main(argv=None) -> int:
    import torch

    from pstrack.errors import PstrackError

    args = build_parser().parse_args(argv)
    try:
        ks = sorted({int(v) for v in args.ks.split(",") if v.strip()})
    except ValueError:
        print(f"--ks must be comma-separated integers, not {args.ks!r}", file=sys.stderr)
        return 2
    if not ks or ks[0] < 1:
        print("--ks needs spacings >= 1", file=sys.stderr)
        return 2
    if not args.smoke and not Path(args.data).is_dir():
        print(f"no PETS09-S2L1 at {args.data}", file=sys.stderr)
        return 2
    parse_size(args.input_size)
    if args.threads:
        torch.set_num_threads(args.threads)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    proto = protocol(args)
    try:
        for k in ks:
            check_row(k_config(k, args, proto, work))
    except PstrackError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = []
    for k in ks:
        print(f"\n=== K = {k} ({k_folder(k, args)})")
        t = time.perf_counter()
        try:
            rows.append(record(k, run_k(k, args, proto, work)))
        except Exception as exc:  # noqa: BLE001 - keep going: the other K are still worth having
            traceback.print_exc()
            rows.append(record(k, {"error": f"{type(exc).__name__}: {exc}"}))
        print(f"=== K = {k}: {time.perf_counter() - t:.0f} s")
    total = time.perf_counter() - t0
    tr = proto["train"]
    head = (f"{data_label(args)}; clicks on keyframes 1, 1+K, ... of frames {proto['train_frames']} "
            f"(gt centres + {args.noise_sigma:g} px noise), propagated with '{args.method}' "
            f"(max gap {args.max_gap or '3 K'} frames), TFP, points-mode training (PEWA + UGL) for "
            f"{tr['epochs']} epoch(s) at {tr['input_size'][0]}x{tr['input_size'][1]}, batch {tr['batch_size']}, "
            f"seed {args.seed}; scored on frames {proto['eval_frames']}. Metrics in %; point errors in px "
            f"against the true box centres; annotation time at 0.7-0.9 s per click.")
    parts = [head, format_table(rows)]
    boxes = next((r["keyframes"] for r in rows if "keyframes" in r), None)
    if boxes:
        c = boxes["cost"]
        parts.append(f"For comparison: {c['boxes']} boxes on the same frames at 7-10 s per box = "
                     f"{60 * c['box_hours_low']:.1f}-{60 * c['box_hours_high']:.1f} min.")
    notes = checks(rows)
    if notes:
        parts.append("\n".join(f"- {n}" for n in notes))
    parts.append(f"This invocation: {total:.0f} s (finished steps of earlier invocations are not counted again).")
    write_report(work, "sparse", "\n\n".join(parts),
                 {"config": vars(args), "protocol": proto, "seconds": total, "rows": rows, "checks": notes})
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
