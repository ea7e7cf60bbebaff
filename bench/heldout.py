"""Held-out protocol in the user's regime: clicks on the first half of a sequence, scored on the rest.

The bench every TFP and training default is chosen and checked by (issue 32). Each left-out
sequence is run as a user runs pstrack on a video nobody tuned on:

- **Split.** A sequence of ``n`` frames is split at ``floor(n / 2)``: the **clicked** frames
  ``1..floor(n/2)`` and the **scored** frames after them (PETS09-S2L1: 1-397 / 398-795;
  TUD-Campus: 1-35 / 36-71; a synthetic look of 160 frames: 1-80 / 81-160).
- **Clicks.** The gt box centres of the clicked frames only, plus ``--noise`` pixels of
  Gaussian noise per axis (the click model of ``pstrack points``; default 0: exact centres,
  as ``pstrack demo`` makes them), noise drawn with the run's seed.
- **Everything learnt from the clicked frames.** TFP's pseudo boxes come from those clicks
  (its background model from those frames only, :func:`pstrack.pseudo.labelling.process_sequence`);
  the detector trains on the first 80 % of the clicked frames (fit) and its checkpoint and
  BYTE's thresholds are chosen on their last 20 % (validation) against the run's own labels:
  its pseudo boxes in points mode, gt boxes in box mode (:func:`pstrack.pipeline.run_pipeline`).
- **Scored.** The tracker (HOTA, DetA, AssA, MOTA, IDF1; :mod:`pstrack.eval.metrics`) on the
  scored frames, which nothing reads before: no choice uses them or, in points mode, any gt box.
- **Sequences.** The real sequences of ``../shared/data`` long enough to train on
  (PETS09-S2L1, TUD-Campus); MOT17-mini's seven sequences (4-8 frames each, so 2-4 clicked
  frames) are one group with the pseudo-box figures only (no training); and synthetic
  sequences of five looks made by :mod:`pstrack.data.synthetic` with seeds 1001-1007, which no
  tuning has used (:data:`LOOKS`): plain, low contrast, dim light, small people, a swaying
  camera. Synthetic sequences get TFP's ``width_scale: 1.0``, as ``pstrack demo`` does (their
  gt boxes are the drawn extents, which the masks follow); the real ones every default.
- **Training budget** (:data:`RECIPE`, :func:`train_settings`): the recipe of
  ``bench/pets.py`` scaled down to a few minutes per run at one thread: input 192x256 instead
  of 288x384, and a budget of :data:`BUDGET_IMAGES` training images per run (epochs =
  that / fit frames, 4 to 60; validation every quarter of the epochs), the rest of the recipe
  as it is (batch 8, cosine, EMA 0.99, mosaic 0.5, scale 0.5-2.0, copy-paste 0.5).
- **Seeds.** Each sequence runs with every seed of ``--seeds`` (default 0,1); the table gives
  the mean and, in brackets, the min-max over seeds, and a mean row over the left-out
  sequences (each sequence, and the MOT17-mini group, counts once).

Printed per left-out sequence: clicked / scored frames, pseudo-box mean IoU on the clicked
frames and the share of gt boxes there with IoU >= 0.5, HOTA points, HOTA box and their ratio.
``--pseudo-only``: the pseudo-box columns alone (fast; no training).
``--set KEY=VALUE`` (YAML values) changes a setting of every sequence: ``pseudo.KEY`` a
:class:`~pstrack.pseudo.labelling.PseudoConfig` field, ``train.KEY`` (``train.model.KEY``) a
training setting, ``pipeline.KEY`` a :class:`~pstrack.pipeline.PipelineConfig` field. Each
setting gets its own folder under ``--work`` (named by a digest of the settings), so runs of
other settings sit beside each other and a rerun resumes: finished steps are kept.

Usage::

    python bench/heldout.py --pseudo-only --work runs/heldout
    python bench/heldout.py --pseudo-only --work runs/heldout --set pseudo.segmenter=blazepose
    nice -n 5 python bench/heldout.py --work runs/heldout --seeds 0,1 --threads 1
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"

# synthetic looks: SynthConfig settings per look, each one sequence of SYNTH_FRAMES frames made
# with a seed no tuning has used (seed 1007: one whose camera sways; 1005 and 1006 keep still)
SYNTH_FRAMES = 160
LOOKS = {
    "synth-plain": {"seed": 1001},
    "synth-lowcontrast": {"seed": 1002, "contrast": 0.45},
    "synth-dim": {"seed": 1003, "brightness": 0.4},
    "synth-small": {"seed": 1004, "min_size": 0.07, "max_size": 0.14},
    "synth-pan": {"seed": 1007, "camera_pan": 6.0},
}
REAL = ("PETS09-S2L1", "TUD-Campus")
MOT17 = "MOT17-mini"           # a group of seven short sequences: pseudo-box figures only
GROUPS = {"real": REAL, "synth": tuple(LOOKS), "mot17": (MOT17,)}
ALL = (*REAL, MOT17, *LOOKS)

# bench/pets.py's recipe, scaled down to a few minutes a run at one thread (module doc)
RECIPE = {"batch_size": 8, "input_size": [192, 256], "backbone_lr_mult": 1.0, "schedule": "cosine",
          "ema": 0.99, "mosaic_p": 0.5, "scale_range": [0.5, 2.0], "copy_paste_p": 0.5}
BUDGET_IMAGES = 1200           # training images per run (epochs x fit frames)
EPOCHS_RANGE = (4, 60)
SYNTH_PSEUDO = {"width_scale": 1.0}     # as `pstrack demo` on its synthetic data


@dataclass
class Sequence:
    """One left-out sequence (or the MOT17-mini group): its name, dataset roots (one
    sequence each), whether it is trained on, and its base TFP settings."""

    name: str
    roots: list[Path]
    train: bool
    pseudo: dict = field(default_factory=dict)


def digest_of(obj) -> str:
    """Eight hex digits naming a JSON-able setting (folder names)."""
    return hashlib.sha1(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:8]


def one_sequence(root: Path):
    """The one :class:`~pstrack.data.sequence.Sequence` of a dataset root or sequence folder."""
    from pstrack.data.sequence import find_sequences

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # MOT17-mini's seqinfo lengths: known
        seqs = find_sequences(root)
    if len(seqs) != 1:
        raise SystemExit(f"{root}: {len(seqs)} sequences, expected one")
    return seqs[0]


def halves(seq) -> tuple[tuple[int, int], tuple[int, int]]:
    """``((1, c), (c + 1, n))``: the clicked and the scored frames of a
    :class:`~pstrack.data.sequence.Sequence` of ``n`` frames, ``c = floor(n / 2)``."""
    n = len(seq.frame_numbers)
    c = n // 2
    if c < 1 or n - c < 1:
        raise SystemExit(f"{seq.name}: {n} frames cannot be split into clicked and scored halves")
    return (1, c), (c + 1, n)


def make_synthetic(look: str, root: Path, frames: int = SYNTH_FRAMES) -> Path:
    """The dataset root of synthetic look ``look`` (one sequence, made once under ``root``)."""
    from pstrack.data.synthetic import generate_dataset

    out = root / f"{look}-{frames}"
    if not (out / "config.yaml").is_file():
        generate_dataset(out, overwrite=True, num_seqs=1, num_frames=frames, prefix=look, **LOOKS[look])
    return out


def resolve_sequences(spec: str, work: Path, synth_frames: int) -> list[Sequence]:
    """The left-out sequences of ``--seqs`` (names or groups ``real``, ``synth``, ``mot17``,
    ``all``, comma separated), in the order given."""
    from pstrack.data.sequence import find_sequences

    wanted: list[str] = []
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        names = ALL if item == "all" else GROUPS.get(item, (item,))
        for n in names:
            if n not in ALL:
                raise SystemExit(f"--seqs: unknown sequence or group {n!r} (known: {', '.join(ALL)}, "
                                 f"{', '.join(GROUPS)}, all)")
            if n not in wanted:
                wanted.append(n)
    out = []
    for name in wanted:
        if name in LOOKS:
            out.append(Sequence(name, [make_synthetic(name, work / "data", synth_frames)], True, dict(SYNTH_PSEUDO)))
            continue
        if not (SHARED / name).is_dir():
            print(f"skipped {name}: no {SHARED / name}", file=sys.stderr)
            continue
        if name == MOT17:
            with warnings.catch_warnings():      # their seqinfo gives the full length: known
                warnings.simplefilter("ignore")
                roots = [s.path for s in find_sequences(SHARED / name)]
            out.append(Sequence(name, roots, False))
        else:
            out.append(Sequence(name, [SHARED / name], True))
    return out


def parse_sets(items: list[str]) -> dict[str, dict]:
    """``--set`` items -> ``{'pseudo': {...}, 'train': {...}, 'pipeline': {...}}`` (values
    YAML; ``train.model.KEY`` goes to ``train['model']``)."""
    from dataclasses import fields

    from pstrack.pipeline import PipelineConfig
    from pstrack.pseudo.labelling import PseudoConfig
    from pstrack.train.config import TrainConfig

    out: dict[str, dict] = {"pseudo": {}, "train": {}, "pipeline": {}}
    known = {"pseudo": {f.name for f in fields(PseudoConfig)}, "train": {f.name for f in fields(TrainConfig)},
             "pipeline": {f.name for f in fields(PipelineConfig)} - {"pseudo", "train", "data", "work"}}
    for item in items:
        key, sep, value = item.partition("=")
        part, _, name = key.partition(".")
        if not sep or part not in out or not name:
            raise SystemExit(f"--set wants pseudo.KEY=VALUE, train.KEY=VALUE or pipeline.KEY=VALUE, got {item!r}")
        v = yaml.safe_load(value)
        if part == "train" and name.startswith("model."):
            out["train"].setdefault("model", {})[name[6:]] = v
        elif name not in known[part]:
            raise SystemExit(f"--set: {name!r} is not a {part} setting")
        else:
            out[part][name] = v
    return out


# ----------------------------------------------------------------------------------------
# pseudo boxes (the --pseudo-only part)
# ----------------------------------------------------------------------------------------
def pseudo_folder(work: Path, seq: Sequence, pseudo: dict, noise: float, seed: int) -> Path:
    """Where one sequence's clicks and pseudo boxes of one setting (and, with noisy clicks,
    one seed) live: ``<work>/<sequence>/pseudo-<digest>/<clicks>/``."""
    clicks = f"noise{noise:g}-seed{seed}" if noise > 0 else "exact"
    return work / seq.name / f"pseudo-{digest_of(pseudo)}" / clicks


def run_pseudo(seq: Sequence, pseudo: dict, folder: Path, noise: float, seed: int) -> dict:
    """Clicks on the clicked half of each sequence of ``seq`` and TFP's pseudo boxes from them
    (in ``folder/points``, ``folder/pseudo``), scored against gt on the clicked frames
    (``folder/quality.json``; resumed when there). A pseudo box on a scored frame stops the run."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.eval.pseudo_quality import pseudo_quality, summarise
    from pstrack.labels.points import points_path, synthesize_points, write_points
    from pstrack.labels.pseudo_boxes import read_pseudo
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label

    done = folder / "quality.json"
    if done.is_file():
        return json.loads(done.read_text())
    t0 = time.perf_counter()
    per, split = {}, {}
    rng = np.random.default_rng(seed)
    for root in seq.roots:
        s = one_sequence(root)
        clicked, scored = halves(s)
        gt = read_gt(s)
        pts = synthesize_points(gt, s.width, s.height, noise, rng)
        pts = pts.select((pts.frame >= clicked[0]) & (pts.frame <= clicked[1]))
        write_points(points_path(folder / "points", s.name), pts)
        cfg = PseudoConfig(**{**pseudo, "data": str(root), "points": str(folder / "points"),
                              "out": str(folder / "pseudo")})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = read_pseudo(pseudo_label(cfg, progress=False)[s.name])
        if len(table) and int(table.frame.max()) > clicked[1]:
            raise SystemExit(f"{s.name}: a pseudo box on scored frame {int(table.frame.max())} "
                             f"(clicked frames {clicked[0]}-{clicked[1]})")
        ref = gt.select((gt.frame >= clicked[0]) & (gt.frame <= clicked[1]))
        per[s.name] = pseudo_quality(table, ref)
        split[s.name] = {"clicked": list(clicked), "scored": list(scored)}
    q = summarise(per)
    out = {**{k: q[k] for k in ("n_gt", "mean_iou", "frac_iou50", "frac_iou70", "spearman")},
           "split": split, "seconds": time.perf_counter() - t0}
    done.write_text(json.dumps(out, indent=1))
    return out


def ugl_weights(seq: Sequence, folder: Path, eps: float | None = None) -> dict:
    """Where UGL's box loss goes on one sequence's pseudo boxes (a diagnostic: gt read to
    score only). UGL weighs a box's squared error by ``(S_joint + eps)^2 / 2``
    (:func:`pstrack.model.losses.ugl_loss`); over the pseudo boxes matched to a gt box of the
    clicked frames: the share of them with IoU < 0.5 (``poor_share``), the share of the total
    weight they get (``poor_weight_share``), the mean ``S_joint`` of poor and good boxes, and
    the share of poor boxes among those copy-paste may paste (score > 0, drawn uniformly;
    ``poor_paste_share``)."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.eval.pseudo_quality import pseudo_quality
    from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo
    from pstrack.model.detector import DetectorConfig

    eps = DetectorConfig().ugl_eps if eps is None else eps
    ious, scores = [], []
    for root in seq.roots:
        s = one_sequence(root)
        q = pseudo_quality(read_pseudo(pseudo_path(folder / "pseudo", s.name)), read_gt(s))
        ious.append(q["iou"])
        scores.append(q["score"])
    iou, score = np.concatenate(ious), np.clip(np.concatenate(scores), 0, None)
    if not len(iou):
        return dict.fromkeys(("poor_share", "poor_weight_share", "s_joint_poor", "s_joint_good",
                              "poor_paste_share"), float("nan"))
    w, poor = (score + eps) ** 2, iou < 0.5
    return {"poor_share": float(poor.mean()), "poor_weight_share": float(w[poor].sum() / w.sum()),
            "poor_paste_share": float(poor[score > 0].mean()) if (score > 0).any() else float("nan"),
            "s_joint_poor": float(score[poor].mean()) if poor.any() else float("nan"),
            "s_joint_good": float(score[~poor].mean()) if (~poor).any() else float("nan")}


# ----------------------------------------------------------------------------------------
# training and tracking (the full protocol)
# ----------------------------------------------------------------------------------------
def train_settings(n_fit: int, train: dict, threads: int) -> tuple[dict, int]:
    """``(train settings, val_every)`` of a run with ``n_fit`` fit frames: :data:`RECIPE`,
    epochs = :data:`BUDGET_IMAGES` / ``n_fit`` clipped to :data:`EPOCHS_RANGE`, validation
    every quarter of them; ``train`` (``--set train.KEY``) wins."""
    epochs = int(np.clip(round(BUDGET_IMAGES / max(n_fit, 1)), *EPOCHS_RANGE))
    out = {**RECIPE, "epochs": epochs, "threads": threads, **train}
    return out, max(1, int(out["epochs"]) // 4)


def run_config(seq: Sequence, pseudo_dir: Path, settings: dict, work: Path, seed: int, threads: int):
    """The :class:`~pstrack.pipeline.PipelineConfig` of one sequence's points- and
    box-supervised runs for ``seed``: clicks and pseudo boxes those of ``pseudo_dir``, trained
    on the clicked half (its last 20 % validating), scored on the rest; its work folder
    ``<work>/<sequence>/run-<digest of the settings>/seed<N>``."""
    from pstrack.data.splits import carve_validation
    from pstrack.pipeline import PipelineConfig

    s = one_sequence(seq.roots[0])
    clicked, scored = halves(s)
    fit, _ = carve_validation(clicked)
    train, val_every = train_settings(fit[1] - fit[0] + 1, settings["train"], threads)
    pipe = {"val_every": val_every, "render": False, "device": "cpu", "progress": False, **settings["pipeline"]}
    run = work / seq.name / f"run-{digest_of([settings, seq.pseudo, train, pipe])}" / f"seed{seed}"
    return PipelineConfig(work=str(run), data=str(seq.roots[0]), train_frames=f"{clicked[0]}-{clicked[1]}",
                          eval_frames=f"{scored[0]}-{scored[1]}", points_dir=str(pseudo_dir / "points"),
                          seed=seed, pseudo={**seq.pseudo, **settings["pseudo"]}, train=train, **pipe)


def run_training(cfg, pseudo_dir: Path) -> dict:
    """Run (or resume) :func:`pstrack.pipeline.run_pipeline` for ``cfg`` (:func:`run_config`),
    its pseudo-box step resumed from the boxes already made in ``pseudo_dir``; returns its
    results."""
    from pstrack.pipeline import run_pipeline

    run = Path(cfg.work)
    if not (run / "pseudo").is_dir():
        run.mkdir(parents=True, exist_ok=True)
        shutil.copytree(pseudo_dir / "pseudo", run / "pseudo")
    return run_pipeline(cfg)


def check_validation(cfg) -> dict:
    """Whether the points run's choices, made against its own pseudo boxes on the validation
    frames, are the ones gt would have made there (a diagnostic, after the run: gt of the
    validation frames is read to judge, never to choose; the scored frames are not read).
    For the chosen checkpoint (``val_best.pt``) and the last one (``model.pt``): HOTA on the
    validation frames against the pseudo boxes (the run's ``validation.jsonl``) and against gt,
    at the thresholds the run uses and at the best of the sweep; and the box run's HOTA there.
    Cached in ``<run>/validation_check.json``."""
    from pstrack.data.splits import parse_range
    from pstrack.eval.validation import validate, validation_labels
    from pstrack.runs import load_model

    run = Path(cfg.work)
    done = run / "validation_check.json"
    if done.is_file():
        return json.loads(done.read_text())
    res = json.loads((run / "results.json").read_text())
    val = parse_range(res["split"]["val"])
    seqs = [one_sequence(Path(cfg.data))]
    gt_ref = validation_labels(seqs, val, None)
    used = res["scores"]["points"]["association"]
    rows = [json.loads(ln) for ln in (run / "run_points" / "validation.jsonl").read_text().splitlines() if ln.strip()]
    chosen_epoch = res["validation"]["points"]["epoch"]
    out = {"chosen_epoch": chosen_epoch, "last_epoch": rows[-1]["epoch"],
           "box_val_hota_gt": res["validation"]["box"]["HOTA"]}
    for name, weights, epoch in (("chosen", "val_best.pt", chosen_epoch), ("last", "model.pt", rows[-1]["epoch"])):
        model, run_cfg = load_model(run / "run_points", "cpu", weights=run / "run_points" / weights)
        v = validate(model, gt_ref, run_cfg["input_size"], val, "cpu")
        at_used = next((r["HOTA"] for r in v.sweep
                        if all(r.get(k) == used.get(k) for k in ("high_score_threshold", "new_track_threshold"))),
                       float("nan"))
        out[name] = {"epoch": epoch, "hota_pseudo": next(r["HOTA"] for r in rows if r["epoch"] == epoch),
                     "hota_gt_used_thresholds": at_used, "hota_gt_best": v.hota, "gt_best_thresholds": v.association}
    done.write_text(json.dumps(out, indent=1))
    return out


# ----------------------------------------------------------------------------------------
# the table
# ----------------------------------------------------------------------------------------
def _stat(vals: list[float], scale: float = 1.0, digits: int = 3) -> str:
    v = [x for x in vals if x is not None and math.isfinite(x)]
    if not v:
        return "-"
    m = scale * float(np.mean(v))
    if len(v) == 1:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{scale * min(v):.{digits}f}-{scale * max(v):.{digits}f}]"


COLUMNS = ("left-out sequence", "clicked / scored frames", "seeds", "pseudo mean IoU (clicked)",
           "IoU >= 0.5", "HOTA points", "HOTA box", "ratio points / box")


def table(rows: list[dict]) -> str:
    """Markdown table of the per-sequence rows (``name``, ``frames``, ``seeds``, lists per seed
    of ``mean_iou``, ``frac_iou50``, ``hota_points``, ``hota_box``, ``ratio``) and their mean row
    (over the sequences: each one's mean over its seeds)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    keys = (("mean_iou", 1, 3), ("frac_iou50", 1, 3), ("hota_points", 100, 1), ("hota_box", 100, 1),
            ("ratio", 1, 2))
    for r in rows:
        lines.append(f"| {r['name']} | {r['frames']} | {','.join(map(str, r['seeds']))} | "
                     + " | ".join(_stat(r[k], s, d) for k, s, d in keys) + " |")
    means = []
    for k, s, d in keys:
        per = [float(np.mean([x for x in r[k] if x is not None])) for r in rows
               if any(x is not None for x in r[k])]
        means.append((_stat(per, s, d) + (f" (n={len(per)})" if len(per) != len(rows) else "")) if per else "-")
    lines.append(f"| mean over {len(rows)} | | | " + " | ".join(means) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seqs", default="all", help="left-out sequences or groups (real, synth, mot17, all), "
                                                  f"comma separated; known: {', '.join(ALL)}")
    ap.add_argument("--seeds", default="0,1", help="comma-separated seeds (training; click noise)")
    ap.add_argument("--pseudo-only", action="store_true", help="only the pseudo-box columns (no training)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="pseudo.KEY=V, train.KEY=V, train.model.KEY=V or pipeline.KEY=V for every sequence")
    ap.add_argument("--noise", type=float, default=0.0, help="click noise std, pixels per axis (default 0)")
    ap.add_argument("--work", default="runs/heldout", help="output folder (resumable)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    ap.add_argument("--table-only", action="store_true",
                    help="train nothing: the table of what is finished in --work (pseudo boxes are made)")
    ap.add_argument("--check-validation", action="store_true",
                    help="after each finished run: the points run's validation choices judged against gt "
                         "of the validation frames (check_validation; a diagnostic)")
    ap.add_argument("--synth-frames", type=int, default=SYNTH_FRAMES,
                    help=f"frames of each synthetic look (default {SYNTH_FRAMES})")
    args = ap.parse_args(argv)
    import torch

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    work = Path(args.work)
    settings = parse_sets(args.set)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    seqs = resolve_sequences(args.seqs, work, args.synth_frames)
    rows, checks = [], []
    for seq in seqs:
        pseudo = {**seq.pseudo, **settings["pseudo"]}
        r = {"name": seq.name + ("" if seq.train or args.pseudo_only else " (pseudo only)"), "seeds": seeds,
             **{k: [] for k in ("mean_iou", "frac_iou50", "hota_points", "hota_box", "ratio")}}
        for seed in seeds:
            folder = pseudo_folder(work, seq, pseudo, args.noise, seed)
            q = run_pseudo(seq, pseudo, folder, args.noise, seed)
            sp = list(q["split"].values())
            r["frames"] = (f"{sp[0]['clicked'][0]}-{sp[0]['clicked'][1]} / {sp[0]['scored'][0]}-{sp[0]['scored'][1]}"
                           if len(sp) == 1 else f"first half of each of {len(sp)}")
            r["mean_iou"].append(q["mean_iou"])
            r["frac_iou50"].append(q["frac_iou50"])
            if seed == seeds[0]:
                r["ugl"] = ugl_weights(seq, folder)
            print(f"{seq.name} seed {seed}: pseudo mean IoU {q['mean_iou']:.3f}, >=0.5 {q['frac_iou50']:.3f} "
                  f"on {q['n_gt']} gt boxes of the clicked frames ({q['seconds']:.0f} s)", flush=True)
            if args.pseudo_only or not seq.train:
                continue
            cfg = run_config(seq, folder, settings, work, seed, args.threads)
            done = Path(cfg.work) / "results.json"
            if args.table_only:
                if not done.is_file():
                    continue
                res = json.loads(done.read_text())
            else:
                res = run_training(cfg, folder)
            if args.check_validation:
                checks.append((seq.name, seed, check_validation(cfg)))
            hp, hb = (res["scores"][m]["combined"]["HOTA"] for m in ("points", "box"))
            r["hota_points"].append(hp)
            r["hota_box"].append(hb)
            r["ratio"].append(hp / max(hb, 1e-9))
            print(f"{seq.name} seed {seed}: HOTA points {100 * hp:.1f}, box {100 * hb:.1f}, ratio "
                  f"{hp / max(hb, 1e-9):.2f}", flush=True)
        rows.append(r)
    print()
    print(f"Held-out protocol: clicks (gt centres + {args.noise:g} px) on the first half, scored on the rest; "
          f"settings {json.dumps(settings)}")
    print(table(rows))
    print()
    print("Where UGL's box loss goes (pseudo boxes of the clicked frames, first seed; weight (S_joint + eps)^2):")
    print("| left-out sequence | boxes with IoU < 0.5 | their share of the UGL weight | mean S_joint: IoU < 0.5 / >= 0.5 "
          "| IoU < 0.5 among the boxes copy-paste draws from |")
    print("|---|---|---|---|---|")
    for r in rows:
        u = r["ugl"]
        print(f"| {r['name']} | {u['poor_share']:.3f} | {u['poor_weight_share']:.3f} | "
              f"{u['s_joint_poor']:.3f} / {u['s_joint_good']:.3f} | {u['poor_paste_share']:.3f} |")
    if checks:
        print()
        print("Points-mode validation against its own pseudo boxes, judged by gt of the same validation frames:")
        print("| sequence | seed | checkpoint (epoch) | val HOTA vs pseudo | vs gt, thresholds used | vs gt, best "
              "thresholds | box run's val HOTA vs gt |")
        print("|---|---|---|---|---|---|---|")
        for name, seed, c in checks:
            for which in ("chosen", "last"):
                x = c[which]
                print(f"| {name} | {seed} | {which} ({x['epoch']}) | {100 * x['hota_pseudo']:.1f} | "
                      f"{100 * x['hota_gt_used_thresholds']:.1f} | {100 * x['hota_gt_best']:.1f} | "
                      f"{100 * c['box_val_hota_gt']:.1f} |")
    (work / "tables").mkdir(parents=True, exist_ok=True)
    (work / "tables" / f"{'pseudo' if args.pseudo_only else 'full'}-{digest_of([settings, args.noise])}.json"
     ).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
