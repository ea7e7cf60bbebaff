"""PETS09-S2L1 benchmark: point- vs box-supervised training of the same detector, per seed.

Protocol (:mod:`pstrack.data.splits`): the training frames 1-397 are split into fit
frames 1-317 (the detector trains on them) and validation frames 318-397 (the checkpoint
and BYTE's thresholds are chosen there, by the pipeline); frames 398-795 are scored and
read only for that. The scored model is the one fitted on 1-317, or with ``--refit`` one
trained again on 1-397 with the epoch and thresholds chosen on validation fixed.
Gaps of up to ``--fill-gaps`` frames (default 20) inside each track are filled by linear
interpolation, in the validation that chooses the associator and in the scored tracks
(``--fill-gaps 0``: the associator's own output, as the figures before 2026-12-15's sixth
session were made). ``--flip-test``: the detector fuses each frame's outputs with its mirror
image's, in the same places (off by default: it halves the detector's frames per second).
``--precision`` (default ``auto``: bf16 on a CPU with bf16 units, as ``pstrack track``) is the
detector's arithmetic in the same places; the checkpoint is chosen in float32.
``--association-choice`` (default: the pipeline's) is how the validation sweep's settings
become the association's: ``argmax`` or ``smoothed`` (:data:`pstrack.eval.validation.CHOICE_RULES`).

- point-supervised: gt box centres of frames 1-397 -> TFP pseudo boxes (default offline
  GrabCut backend) -> PEWA + UGL training; validated against its own pseudo boxes;
- box-supervised: the gt boxes of frames 1-317; validated against the gt of 318-397;
same detector, schedule, resolution and seed for both.

Per seed and as mean and min-max over the finished seeds it prints HOTA, DetA, AssA, MOTA,
IDF1 of both modes on frames 398-795, the ratio HOTA_point / HOTA_box, the thresholds
chosen on validation, the detector's recall (IoU 0.5, score >= the chosen first-pass
threshold) on fit vs scored frames, tracking fps; and, with ``--cross-video``, the
PETS-trained models tracking TUD-Campus (all its frames; thresholds as chosen on PETS).
Each seed runs in ``<work>/seed<N>`` and resumes there; seeds can run one at a time
(``--seeds 0``, then ``--seeds 1``), the summary covers every finished seed in ``--work``.

Usage::

    .venv/bin/python bench/pets.py --work /work/runs12/pets --seeds 0,1,2 [--cross-video]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pstrack.track.interpolate import DEFAULT_MAX_GAP

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
DATA = SHARED / "PETS09-S2L1"
TUD = SHARED / "TUD-Campus"
KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")

# the detector recipe measured on the validation frames (docs/results.md, issue 12 log). The
# budget of 16 epochs, validated every 4, replaced 8 epochs validated every 3 because its best
# validation HOTA, averaged over seeds 0-2 and both modes, was higher (0.667 vs 0.664), a rule
# written down before seeds 1 and 2 ran; the scored frames had no say (they were worse for box).
# Copy-paste (p 0.5) joined in the eleventh session under a validation rule written before
# its runs (non-inferior validation HOTA over the 6 runs, 66.08 vs 66.10, and a higher
# validation recall, 90.5 vs 89.0; docs/results.md, "Copy-paste").
RECIPE = {"epochs": 16, "batch_size": 8, "input_size": [288, 384], "backbone_lr_mult": 1.0,
          "schedule": "cosine", "ema": 0.99, "mosaic_p": 0.5, "scale_range": [0.5, 2.0],
          "copy_paste_p": 0.5}
VAL_EVERY = 4            # epochs between validations (checkpoint choice)


def _scored_model(work: Path, mode: str, refit: bool) -> tuple[Path, Path]:
    """(run folder, weights) of the model a seed scores for ``mode``."""
    run = work / (f"run_{mode}_refit" if refit else f"run_{mode}")
    return run, run / ("chosen.pt" if refit else "val_best.pt")


def score_models(work: Path, data: Path, results: dict, tag: str, refit: bool,
                 frames: tuple[int, int] | None = None, device: str = "cpu") -> dict:
    """HOTA etc. per mode of the seed's fitted model (``refit``: the one trained again on fit
    + validation frames) tracking ``frames`` of the sequence ``data`` (None: all its frames),
    with the association method and thresholds chosen on PETS' validation frames (and the
    run's gap filling and flip test). Resumable
    (``<work>/<tag>.json``; tracks in ``<work>/<tag>_<mode>/``)."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.motio import read_mot
    from pstrack.data.sequence import open_sequence
    from pstrack.eval.metrics import score_sequence, summarise
    from pstrack.track.dataset import track_dataset

    seq = open_sequence(data)
    done = work / f"{tag}.json"
    # what made each mode's tracks: the weights scored and the linking (a file without this
    # record is from before it and is made again)
    made = {mode: {"weights": str(_scored_model(work, mode, refit)[1].relative_to(work)),
                   "associator": s.get("associator", "byte"),
                   "association": s.get("association") or {}, "fill_gaps": s.get("fill_gaps", 0),
                   **({"smooth_seconds": s["smooth_seconds"]} if s.get("smooth_seconds") else {}),
                   **({"flip_test": True} if s.get("flip_test") else {}),
                   **({"nms_iou": s["nms_iou"]} if s.get("nms_iou") else {}),
                   **({"precision": "bf16"} if s.get("precision") == "bf16" else {})}
            for mode, s in results["scores"].items()}
    if done.is_file():
        found = json.loads(done.read_text())
        if all(found.get(m, {}).get("made") == v for m, v in made.items()):
            return found
    out = {}
    for mode, s in results["scores"].items():
        run, weights = _scored_model(work, mode, refit)
        res = track_dataset(run, data, work / f"{tag}_{mode}", device, frames=frames,
                            association_params=s.get("association") or None, progress=False,
                            associator=s.get("associator", "byte"), fill_gaps=s.get("fill_gaps", 0),
                            flip_test=bool(s.get("flip_test")), precision=s.get("precision", "fp32"),
                            nms_iou=s.get("nms_iou", 0.0), smooth_seconds=s.get("smooth_seconds", 0.0),
                            sequences=[seq], weights=weights if weights.is_file() else None)
        pred = read_mot(work / f"{tag}_{mode}" / f"{seq.name}.txt")
        raw = (score_sequence(read_gt(seq), pred, frames=frames) if frames
               else score_sequence(read_gt(seq), pred, num_frames=seq.length))
        out[mode] = {**summarise(raw), "fps": res[seq.name].fps, "made": made[mode]}
    done.write_text(json.dumps(out, indent=1))
    return out


def _pct(v):
    return f"{100 * v:.1f}"


def summary(work: Path) -> str:
    """Per-seed rows and mean / min-max of every finished seed under ``work``."""
    import numpy as np

    rows = []
    for d in sorted(work.glob("seed*")):
        f = d / "pets.json"
        if f.is_file():
            rows.append((int(d.name[4:]), json.loads(f.read_text())))
    if not rows:
        return "no finished seed"
    lines = ["| seed | mode | " + " | ".join(KEYS) + " | thresholds (BYTE: high / new) | val HOTA | epoch "
             "| recall fit / scored | fps | TUD HOTA | fitted on 1-317 only: HOTA |",
             "|---|---|" + "---|" * (len(KEYS) + 7)]
    agg: dict[str, list] = {}
    for seed, r in rows:
        for mode, s in r["scores"].items():
            c, v, rec = s["combined"], r["validation"].get(mode) or {}, s["recall"]
            a, how = s["association"], s.get("associator", "byte")
            tud = (r.get("cross") or {}).get(mode, {}).get("HOTA")
            fit_only = (r.get("fit_only") or {}).get(mode, {}).get("HOTA")
            lines.append(f"| {seed} | {mode} | " + " | ".join(_pct(c[k]) for k in KEYS)
                         + (f" | {a.get('high_score_threshold')} / {a.get('new_track_threshold')}" if how == "byte"
                            else f" | {how}: " + ", ".join(f"{k} {v}" for k, v in a.items()))
                         + f" | {_pct(v.get('HOTA', float('nan')))} | {v.get('epoch')}"
                         + f" | {_pct(rec['fit'])} / {_pct(rec['scored'])} | {s['timing']['fps']:.1f}"
                         + f" | {'-' if tud is None else _pct(tud)}"
                         + f" | {'- (this is it)' if fit_only is None else _pct(fit_only)} |")
            for k in KEYS:
                agg.setdefault(f"{mode}:{k}", []).append(c[k])
            agg.setdefault(f"{mode}:recall_gap", []).append(rec["fit"] - rec["scored"])
            if tud is not None:
                agg.setdefault(f"{mode}:TUD", []).append(tud)
            if fit_only is not None:
                agg.setdefault(f"{mode}:HOTA_fit_only", []).append(fit_only)
        if "ratio" in r:
            agg.setdefault("ratio", []).append(r["ratio"]["HOTA"])
    seeds = ",".join(str(s) for s, _ in rows)
    lines.append("")
    lines.append(f"mean [min-max] over seeds {seeds}:")
    for key, vals in agg.items():
        v = np.asarray(vals)
        scale = 1 if key == "ratio" else 100
        lines.append(f"  {key}: {scale * v.mean():.2f} [{scale * v.min():.2f}-{scale * v.max():.2f}] (n={len(v)})")
    return "\n".join(lines)


def main(argv=None) -> int:
    from pstrack.eval.validation import CHOICE_RULES
    from pstrack.pipeline import PipelineConfig, results_table, run_pipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="the PETS09-S2L1 sequence folder")
    ap.add_argument("--work", default="runs/pets", help="output folder (one seed<N> folder per seed; resumable)")
    ap.add_argument("--train-frames", default="1-397")
    ap.add_argument("--eval-frames", default="398-795")
    ap.add_argument("--seeds", default="0", help="comma-separated seeds to run (e.g. 0,1,2)")
    ap.add_argument("--epochs", type=int, default=RECIPE["epochs"])
    ap.add_argument("--input-size", default="288x384", help="H x W")
    ap.add_argument("--batch-size", type=int, default=RECIPE["batch_size"])
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--set", nargs="*", default=[], help="more train settings key=value (YAML values)")
    ap.add_argument("--noise-sigma", type=float, default=0.0, help="px of noise on the training points")
    ap.add_argument("--modes", default="points,box",
                    help="label modes; one process at a time per --work (the seed folder is locked): "
                         "run one mode, then the other, then both to gather them (finished steps are skipped)")
    ap.add_argument("--val-every", type=int, default=VAL_EVERY, help="epochs between validations (checkpoint choice)")
    ap.add_argument("--cross-video", nargs="?", const=str(TUD), default=None,
                    help="also track this other video (default TUD-Campus) with the PETS models")
    ap.add_argument("--render", action="store_true", help="also write mp4s of the tracks")
    ap.add_argument("--refit", action="store_true",
                    help="score detectors retrained on fit + validation frames (1-397) with the epoch and "
                         "thresholds chosen on validation, instead of the ones fitted on 1-317")
    ap.add_argument("--associators", default="byte",
                    help="association methods validation chooses among (comma separated, of byte, sort, "
                         "ocsort; sort and ocsort need the trackers extra)")
    ap.add_argument("--fill-gaps", type=int, default=DEFAULT_MAX_GAP,
                    help="fill gaps of at most this many frames inside a track by linear interpolation, in "
                         "the validation that chooses the associator and in the scored tracks (default: "
                         "pstrack's, chosen on these validation frames; 0: none)")
    ap.add_argument("--flip-test", action="store_true",
                    help="detect with the flip test (each frame and its mirror image, outputs fused) in the "
                         "validation that chooses the associator, the scored tracks and across videos")
    ap.add_argument("--smooth-seconds", type=float, default=PipelineConfig.smooth_seconds,
                    help="smooth each track's boxes over time with a Gaussian of this many seconds after the gap "
                         "filling, in the validation that chooses the associator and in the scored tracks (0: none)")
    ap.add_argument("--nms-iou", type=float, default=PipelineConfig.nms_iou,
                    help="greedy box NMS after the detector's peaks at this IoU (0: none) in the validation "
                         "that chooses the associator, the scored tracks and across videos")
    ap.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"),
                    help="the detector's arithmetic in the association choice, the scored tracks and across "
                         "videos (default auto: bf16 on a CPU with bf16 units, float32 elsewhere)")
    ap.add_argument("--association-choice", default=PipelineConfig.association_choice, choices=CHOICE_RULES,
                    help="how validation's sweep becomes the association setting: the best HOTA (argmax) or "
                         "the best mean HOTA of a setting and its neighbours along the score cut (smoothed); "
                         f"default {PipelineConfig.association_choice}")
    ap.add_argument("--overwrite", action="store_true",
                    help="redo the steps of a seed folder whose settings changed (e.g. a new --fill-gaps: "
                         "the association choice and the tracks), keeping the finished training")
    ap.add_argument("--summary-only", action="store_true", help="print the summary of finished seeds")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (default 1: on a shared 2-core machine two threads "
                         "stall badly whenever another process runs; 0 = torch's default)")
    args = ap.parse_args(argv)
    work = Path(args.work)
    if args.summary_only:
        print(summary(work))
        return 0
    if not Path(args.data).is_dir():
        print(f"no PETS09-S2L1 at {args.data}", file=sys.stderr)
        return 2
    import yaml

    h, w = (int(v) for v in args.input_size.lower().split("x"))
    train = {**{k: v for k, v in RECIPE.items()}, "epochs": args.epochs, "input_size": [h, w],
             "batch_size": args.batch_size, "threads": args.threads}
    for item in args.set:
        k, v = item.split("=", 1)
        if k.startswith("model."):
            train.setdefault("model", {})[k[6:]] = yaml.safe_load(v)
        else:
            train[k] = yaml.safe_load(v)
    if args.lr is not None:
        train["lr"] = args.lr
    for seed in (int(s) for s in args.seeds.split(",") if s.strip()):
        sw = work / f"seed{seed}"
        cfg = PipelineConfig(work=str(sw), data=args.data, train_frames=args.train_frames,
                             eval_frames=args.eval_frames, noise_sigma=args.noise_sigma, seed=seed, train=train, render=args.render,
                             modes=args.modes.split(","), device="cpu", val_every=args.val_every,
                             refit=args.refit, associators=args.associators.split(","),
                             fill_gaps=args.fill_gaps, smooth_seconds=args.smooth_seconds,
                             flip_test=args.flip_test, nms_iou=args.nms_iou,
                             precision=args.precision,
                             association_choice=args.association_choice)
        t0 = time.perf_counter()
        results = run_pipeline(cfg, overwrite=args.overwrite)
        if args.cross_video and Path(args.cross_video).is_dir():
            results["cross"] = score_models(sw, Path(args.cross_video), results,
                                            f"cross_{Path(args.cross_video).name}", args.refit)
        if args.refit:     # the model fitted on 1-317 alone, scored on the same frames, beside it
            a, b = (int(v) for v in args.eval_frames.split("-"))
            results["fit_only"] = score_models(sw, Path(args.data), results, "fit_only", False, (a, b))
        total = time.perf_counter() - t0
        print()
        sp = results["split"]
        print(f"seed {seed}: {Path(args.data).name}, fit {sp['fit']}, validate {sp['val']}, score "
              f"{sp['score']}; {args.epochs} epochs at {h}x{w}, batch {args.batch_size}, train settings {train}")
        print(results_table(results))
        for name, q in results.get("pseudo_quality", {}).items():
            print(f"pseudo boxes ({name}) vs gt on frames {args.train_frames}: mean IoU {q['mean_iou']:.3f}, "
                  f">=0.5 {q['frac_iou50']:.3f}, Spearman(score, IoU) {q['spearman']:.3f}")
        for mode, s in results["scores"].items():
            t, rec, v = s["timing"], s["recall"], results["validation"].get(mode) or {}
            print(f"{mode}: {s.get('associator', 'byte')} thresholds {s['association']} chosen on {sp['val']} (val HOTA "
                  f"{_pct(v.get('HOTA', float('nan')))}, epoch {v.get('epoch')}); recall at "
                  f"{rec['threshold']}: fit {_pct(rec['fit'])} / scored {_pct(rec['scored'])}; "
                  f"{t['fps']:.1f} fps end to end (detector {t['detector_fps']:.1f}); gaps filled up to "
                  f"{s.get('fill_gaps', 0)} frames" + ("; flip test" if s.get("flip_test") else "")
                  + (f"; boxes smoothed over {s['smooth_seconds']:g} s" if s.get("smooth_seconds") else "")
                  + (f"; box NMS at IoU {s['nms_iou']:g}" if s.get("nms_iou") else "")
                  + f"; {s.get('precision', 'fp32')}; chosen by {s.get('association_choice', 'argmax')}")
            if "cross" in results:
                c = results["cross"][mode]
                print(f"{mode} on TUD-Campus: " + ", ".join(f"{k} {_pct(c[k])}" for k in KEYS))
        print("wall time per step (s): " + ", ".join(f"{k} {v:.0f}" for k, v in results["timings"].items()))
        print(f"this run: {total:.0f} s (finished steps of an earlier run are not counted again)")
        out = sw / "pets.json"
        out.write_text(json.dumps({"config": vars(args), "seed": seed, **results}, indent=1))
        print(f"wrote {out}")
    print()
    print(summary(work))
    return 0


if __name__ == "__main__":
    sys.exit(main())
