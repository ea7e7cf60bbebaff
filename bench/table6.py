"""The paper's Table 6 on PETS09-S2L1: one point-supervised detector under three associators,
and the naive point-supervised baseline it beats.

Given a finished work folder of ``bench/pets.py`` (one seed: ``run_points/val_best.pt``,
``points/``, ``pseudo/``, ``config.yaml``), with the same split (:mod:`pstrack.data.splits`;
PETS09-S2L1 1-397 / 398-795: fit 1-317, validate 318-397, score 398-795):

- **PS-Track**: the points-mode detector of that folder (TFP pseudo boxes, PEWA, UGL; the
  checkpoint the pipeline chose on validation) linked by BYTE (pstrack's), SORT and OC-SORT
  (roboflow ``trackers``, ``pip install -e '.[trackers]'``);
- **naive**: the same detector recipe (``bench/pets.py``'s ``RECIPE``, as the work folder
  ran it, same seed) trained on fixed-size boxes centred on the points of the fit frames
  (:mod:`pstrack.pseudo.fixed`: the size is the median TFP pseudo box of the sequence,
  never gt), its checkpoint chosen on validation as the pipeline does; linked by the same
  three associators (the paper's Table 6 pairs its naive point-supervised detector with
  SORT, ByteTrack and OC-SORT);
- **box** (``--detectors ...,box``): the box-supervised detector of that folder
  (``run_box/val_best.pt``, trained on gt boxes), under the same associators, so that the
  point / box ratio can be read per associator.

For each detector a last row, ``chosen``, is the associator whose validation HOTA is best
(ties: the first in ``--associators``), so that validation, not the scored frames, picks the
association method and its gate.

Every associator's thresholds are chosen by a small sweep on the validation frames
(:func:`pstrack.eval.validation.association_grid`: BYTE's first-pass and new-track score
thresholds, as the pipeline sweeps them; SORT's score cut, new-track threshold and least IoU;
OC-SORT's score cut and least IoU; and a second BYTE row, ``byte-gate``, whose sweep also frees
its IoU gate, the first-pass ``match_max_cost``, as SORT's and OC-SORT's least IoU are), scored against the point user's own labels there (TFP boxes for PS-Track, the
fixed boxes for naive: no gt is read before the final score, as in the pipeline; the box
detector is swept against the gt boxes of the validation frames, as the pipeline's box mode). The
detector runs once over the validation frames and, after every choice is made, once over
the scored frames; each associator re-links those cached detections.

``--fill-gaps N`` fills gaps of up to N frames inside each track (linear interpolation,
:mod:`pstrack.track.interpolate`) in the sweeps and the scored tracks; the default 0 links as
the documented Table 6 and ablation rows were made.

Resumable: each part (fixed boxes, naive training, detections, sweeps, scores) is kept under
``--out`` (default ``<work>/table6``) and skipped when found (a sweep or score made with
another ``--fill-gaps`` is made again).

Usage::

    .venv/bin/python bench/table6.py --work /work/runs12/pets/seed0 [--out DIR]
    .venv/bin/python bench/table6.py --spread OUT_SEED0 OUT_SEED1 ...   # mean [min-max]
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pets import KEYS, RECIPE  # the detector recipe of bench/pets.py

# rows: byte = the pipeline's BYTE sweep (score thresholds); byte-gate = BYTE with its IoU gate
# (first-pass match_max_cost) swept too, as SORT's and OC-SORT's least IoU are
ASSOCIATORS = ("byte", "byte-gate", "sort", "ocsort")


def tracker_of(row: str) -> str:
    """The association method of a table row (``byte-gate`` is BYTE)."""
    return "byte" if row == "byte-gate" else row
DETECTORS = ("ps-track", "naive")
KNOWN_DETECTORS = (*DETECTORS, "box")
RUN_OF = {"ps-track": "points", "box": "box"}       # detectors of the bench/pets.py folder


def chosen_row(rows: dict, name: str, associators) -> tuple[str, dict]:
    """``(associator, row)`` of detector ``name`` with the best validation HOTA among
    ``associators`` (the first on ties); ``rows`` as :meth:`Table6.run` returns them."""
    best = max(associators, key=lambda a: rows[(name, a)]["val_HOTA"])
    return best, rows[(name, best)]


def _load_json(path: Path):
    return json.loads(path.read_text()) if path.is_file() else None


def _save_json(path: Path, obj) -> None:
    from pstrack.fsutil import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=1))


class Table6:
    """The parts of the benchmark, each resumable under ``out``."""

    def __init__(self, work: Path, out: Path, data: Path | None, threads: int, epochs: int | None,
                 associators=ASSOCIATORS, detectors=DETECTORS, log=print, fill_gaps: int = 0):
        import yaml

        from pstrack.data.sequence import find_sequences
        from pstrack.data.splits import resolve_split

        self.work, self.out, self.log = work, out, log
        cfg_path = work / "config.yaml"
        if not cfg_path.is_file() or not (work / "points").is_dir() or not (work / "pseudo").is_dir():
            raise SystemExit(f"{work}: not a bench/pets.py work folder (needs config.yaml, points/, "
                             "pseudo/; and run_points/val_best.pt for the PS-Track rows)")
        self.cfg = yaml.safe_load(cfg_path.read_text())
        self.data = Path(data or self.cfg["data"])
        self.seqs = find_sequences(self.data)
        n = min(s.length for s in self.seqs)
        self.split = resolve_split(self.cfg.get("train_frames"), self.cfg.get("eval_frames"),
                                   self.cfg.get("val_frames"), n)
        self.seed = int(self.cfg.get("seed", 0))
        # a work folder made before RECIPE had copy-paste names none: its detectors had none
        train = {**RECIPE, "copy_paste_p": 0.0, **(self.cfg.get("train") or {})}
        if epochs is not None:
            train["epochs"] = epochs
        train["threads"] = threads
        self.train = train
        self.threads = threads
        self.associators, self.detectors = tuple(associators), tuple(detectors)
        self.fill_gaps = fill_gaps

    # -- the naive detector ---------------------------------------------------------------
    def fixed_boxes(self) -> dict:
        """Fixed-size boxes on every labelled point (the training frames' points), the size
        the median TFP box of the sequence."""
        from pstrack.pseudo.fixed import fixed_size_boxes

        done = self.out / "steps" / "fixed.json"
        if (r := _load_json(done)) is not None:
            return r
        r = fixed_size_boxes(self.work / "points", self.work / "pseudo", self.out / "pseudo_fixed",
                             frames=self.split.train)
        _save_json(done, r)
        return r

    def train_naive(self) -> dict:
        """The recipe on the fixed boxes of the fit frames (pipeline's ``train_mode``: the
        checkpoint of best validation HOTA against the fixed boxes of 318-397)."""
        from pstrack.pipeline import Pipeline, PipelineConfig

        done = self.out / "steps" / "train_naive.json"
        if (r := _load_json(done)) is not None:
            return r
        cfg = PipelineConfig(work=str(self.out), data=str(self.data), train_frames=self.cfg.get("train_frames"),
                             eval_frames=self.cfg.get("eval_frames"), val_frames=self.cfg.get("val_frames"),
                             seed=self.seed, train=self.train, modes=["points"], device="cpu",
                             val_every=int(self.cfg.get("val_every", 3)), points_dir=str(self.work / "points"))
        t0 = time.perf_counter()
        r = Pipeline(cfg, log=self.log).train_mode("points", self.work / "points", pseudo="pseudo_fixed",
                                                   run_name="run_fixed")
        r["seconds"] = time.perf_counter() - t0
        _save_json(done, r)
        return r

    # -- detections, sweeps, scores ------------------------------------------------------
    def detector(self, name: str) -> tuple[Path, Path, Path]:
        """``(run folder, chosen weights, reference labels folder)`` of detector ``name``
        (reference None: the gt boxes, for the box-supervised detector)."""
        if name in RUN_OF:
            mode = RUN_OF[name]
            run, ref = self.work / f"run_{mode}", (self.work / "pseudo" if mode == "points" else None)
            if not (self.work / "steps" / f"train_{mode}.json").is_file():
                raise SystemExit(f"{self.work}: its {mode} training has not finished (no "
                                 f"steps/train_{mode}.json); val_best.pt may still change")
        else:
            run, ref = self.out / "run_fixed", self.out / "pseudo_fixed"
        weights = run / "val_best.pt"
        if not weights.is_file():
            raise SystemExit(f"{weights}: missing (the validation-chosen checkpoint)")
        return run, weights, ref

    def detections(self, name: str, part: str) -> dict:
        """Sequence -> frame -> detections of detector ``name`` on the ``val`` or ``score``
        frames (cached in ``out/dets``)."""
        import torch

        from pstrack.eval.validation import detect_frames_of
        from pstrack.fsutil import atomic_save
        from pstrack.runs import load_model

        path = self.out / "dets" / f"{name}_{part}.pkl"
        if path.is_file():
            return pickle.loads(path.read_bytes())
        torch.set_num_threads(self.threads)
        run, weights, _ = self.detector(name)
        model, rcfg = load_model(run, device="cpu", weights=weights)
        frames = self.split.val if part == "val" else self.split.score
        t0 = time.perf_counter()
        dets = {s.name: detect_frames_of(model, s, rcfg["input_size"], frames, "cpu") for s in self.seqs}
        self.log(f"[{name}] detections on {part} frames {frames[0]}-{frames[1]}: "
                 f"{time.perf_counter() - t0:.0f} s")
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_save(path, lambda tmp: Path(tmp).write_bytes(pickle.dumps(dets)))
        return dets

    def reference(self, name: str):
        """The labels the detector's user holds on the validation frames: the point user's
        pseudo boxes (score > 0), or the gt boxes for the box-supervised detector."""
        from pstrack.eval.validation import validation_labels

        return validation_labels(self.seqs, self.split.val, self.detector(name)[2])

    def choose(self, name: str, associator: str) -> dict:
        """The sweep of ``associator``'s thresholds on the validation frames."""
        from pstrack.eval.validation import association_grid, sweep

        done = self.out / "val" / f"{name}_{associator}.json"
        if (r := _load_json(done)) is not None and r.get("fill_gaps", 0) == self.fill_gaps:
            return r
        dets = self.detections(name, "val")
        cached = [(s, ref, dets[s.name]) for s, ref in self.reference(name)]
        grid = association_grid(tracker_of(associator), iou_gate=associator == "byte-gate")
        chosen, summary, rows = sweep(cached, self.split.val, grid, tracker_of(associator),
                                      fill_gaps=self.fill_gaps)
        r = {"association": chosen, "HOTA": summary["HOTA"], "sweep": rows,
             "frames": list(self.split.val), "fill_gaps": self.fill_gaps}
        _save_json(done, r)
        return r

    def score(self, name: str, associator: str, chosen: dict) -> dict:
        """Track the scored frames with the chosen thresholds; figures against gt."""
        from pstrack.data.groundtruth import read_gt
        from pstrack.data.motio import read_mot, write_mot
        from pstrack.eval.metrics import combine_scores, score_sequence, summarise
        from pstrack.eval.validation import link

        done = self.out / "score" / f"{name}_{associator}.json"
        if ((r := _load_json(done)) is not None and r.get("association") == chosen["association"]
                and r.get("fill_gaps", 0) == self.fill_gaps):
            return r
        dets = self.detections(name, "score")
        tracks = self.out / f"tracks_{name}_{associator}"
        raws = []
        for s in self.seqs:
            t = link(dets[s.name], s.fps, chosen["association"], tracker_of(associator), self.fill_gaps)
            write_mot(tracks / f"{s.name}.txt", t.frame, t.id, t.xywh, t.score)
            raws.append(score_sequence(read_gt(s), read_mot(tracks / f"{s.name}.txt"), frames=self.split.score))
        r = {"association": chosen["association"], "combined": summarise(combine_scores(raws)),
             "frames": list(self.split.score), "fill_gaps": self.fill_gaps}
        _save_json(done, r)
        return r

    def run(self) -> dict:
        rows = {}
        if "naive" in self.detectors:
            sizes = self.fixed_boxes()
            self.log("fixed box size (median TFP box, px): "
                     + ", ".join(f"{k} {v['w']:.1f} x {v['h']:.1f}" for k, v in sizes.items()))
            t = self.train_naive()
            self.log(f"naive detector: checkpoint of epoch {(t.get('validation') or {}).get('epoch')} "
                     f"chosen on validation")
        for name in self.detectors:
            chosen = {a: self.choose(name, a) for a in self.associators}   # every choice before scoring
            for a in self.associators:
                rows[(name, a)] = {**self.score(name, a, chosen[a]), "val_HOTA": chosen[a]["HOTA"]}
            best, row = chosen_row(rows, name, list(self.associators))
            rows[(name, "chosen")] = {**row, "associator": best}
        return rows


def _fmt_params(p: dict) -> str:
    short = {"high_score_threshold": "high", "new_track_threshold": "new", "score_threshold": "score",
             "min_iou": "min IoU", "match_max_cost": "max cost"}
    return ", ".join(f"{short.get(k, k)} {v}" for k, v in p.items())


def table(rows: dict, pets: dict | None) -> str:
    lines = ["| detector (labels) | associator | " + " | ".join(KEYS) + " | thresholds (chosen on validation) "
             "| val HOTA |", "|---|---|" + "---|" * (len(KEYS) + 2)]
    label = {"ps-track": "PS-Track (points: TFP, PEWA, UGL)", "naive": "naive (points: fixed-size boxes)",
             "box": "box-supervised (gt boxes)"}
    assoc = {"byte": "BYTE (pstrack)", "byte-gate": "BYTE (pstrack), IoU gate swept too",
             "sort": "SORT (trackers)", "ocsort": "OC-SORT (trackers)"}
    for (name, a), r in rows.items():
        c = r["combined"]
        how = f"chosen on validation: {assoc[r['associator']]}" if a == "chosen" else assoc[a]
        lines.append(f"| {label[name]} | {how} | " + " | ".join(f"{100 * c[k]:.1f}" for k in KEYS)
                     + f" | {_fmt_params(r['association'])} | {100 * r['val_HOTA']:.1f} |")
    if pets:
        p = pets["scores"]["points"]
        lines.append("")
        lines.append("bench/pets.py's own points row (same detector, BYTE, pipeline): "
                     + ", ".join(f"{k} {100 * p['combined'][k]:.1f}" for k in KEYS)
                     + f"; thresholds {p['association']}")
    return "\n".join(lines)


def spread(outs: list[Path]) -> str:
    """Mean [min-max] of every row over the finished ``table6.json`` of ``outs`` (one per
    seed), and how many seeds each row has."""
    import numpy as np

    runs = [(o, _load_json(o / "table6.json")) for o in outs]
    runs = [(o, r) for o, r in runs if r]
    if not runs:
        return "no finished table6.json"
    keys = list(dict.fromkeys(k for _, r in runs for k in r))
    lines = ["| row | seeds | " + " | ".join(KEYS) + " |", "|---|---|" + "---|" * len(KEYS)]
    for k in keys:
        vals = [r[k]["combined"] for _, r in runs if k in r]
        cells = []
        for m in KEYS:
            v = 100 * np.array([c[m] for c in vals])
            cells.append(f"{v.mean():.1f} [{v.min():.1f}-{v.max():.1f}]")
        lines.append(f"| {k} | {len(vals)} | " + " | ".join(cells) + " |")
    ratios = []
    for k in keys:
        det, _, a = k.partition("/")
        if det == "ps-track" and all(f"box/{a}" in r for _, r in runs if k in r):
            v = np.array([r[k]["combined"]["HOTA"] / max(r[f"box/{a}"]["combined"]["HOTA"], 1e-9)
                          for _, r in runs if k in r])
            ratios.append(f"{a} {v.mean():.2f} [{v.min():.2f}-{v.max():.2f}]")
    if ratios:
        lines += ["", "HOTA ratio PS-Track / box, per associator row, mean [min-max] over seeds: "
                  + "; ".join(ratios)]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", help="a finished bench/pets.py seed folder (e.g. runs/pets/seed0)")
    ap.add_argument("--out", default=None, help="output folder (default <work>/table6; resumable)")
    ap.add_argument("--data", default=None, help="the sequence folder (default: the work folder's data)")
    ap.add_argument("--associators", default=",".join(ASSOCIATORS))
    ap.add_argument("--detectors", default=",".join(DETECTORS),
                    help=f"comma separated, of {', '.join(KNOWN_DETECTORS)} (box: the folder's "
                         "box-supervised detector)")
    ap.add_argument("--epochs", type=int, default=None,
                    help="naive detector's epochs (default: the work folder's, i.e. bench/pets.py's RECIPE)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    ap.add_argument("--fill-gaps", type=int, default=0,
                    help="fill gaps of up to this many frames inside each track, in the sweeps and the "
                         "scored tracks (default 0: as the documented tables were linked)")
    ap.add_argument("--spread", nargs="+", default=None, metavar="OUT",
                    help="only print mean [min-max] per row over these finished --out folders (one per seed)")
    args = ap.parse_args(argv)
    if args.spread:
        print(spread([Path(o) for o in args.spread]))
        return 0
    if not args.work:
        ap.error("--work is required (or --spread OUT ...)")
    import torch

    torch.set_num_threads(args.threads)
    work = Path(args.work)
    out = Path(args.out) if args.out else work / "table6"
    detectors = [d for d in args.detectors.split(",") if d]
    if unknown := sorted(set(detectors) - set(KNOWN_DETECTORS)):
        ap.error(f"--detectors: unknown {', '.join(unknown)} (known: {', '.join(KNOWN_DETECTORS)})")
    bench = Table6(work, out, Path(args.data) if args.data else None, args.threads, args.epochs,
                   [a for a in args.associators.split(",") if a], detectors, fill_gaps=args.fill_gaps)
    print(f"{bench.split.describe()}; naive detector recipe {bench.train}, seed {bench.seed}")
    t0 = time.perf_counter()
    rows = bench.run()
    print()
    print(f"Table 6 on {', '.join(s.name for s in bench.seqs)} frames {bench.split.score[0]}-"
          f"{bench.split.score[1]} (seed {bench.seed}; thresholds chosen on frames "
          f"{bench.split.val[0]}-{bench.split.val[1]}):")
    print(table(rows, _load_json(work / "pets.json")))
    print(f"command: .venv/bin/python bench/table6.py --work {work}"
          + (f" --out {out}" if args.out else "") + (f" --fill-gaps {args.fill_gaps}" if args.fill_gaps else "") + f"  ({time.perf_counter() - t0:.0f} s this run)")
    _save_json(out / "table6.json", {f"{d}/{a}": r for (d, a), r in rows.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
