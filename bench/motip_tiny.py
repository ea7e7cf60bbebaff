"""The MOTIP arm at its tiny size: point- vs box-supervised tracking on synthetic data with
the same training budget, and training images/s; or (``--gpu-check``) one training step and an
inference pass at the paper's size.

Usage::

    .venv/bin/python bench/motip_tiny.py [--steps 600] [--frames 60] [--seed 0] [--work DIR]
        [--threads 1] [--modes points,box]
    .venv/bin/python bench/motip_tiny.py --pets-labels WORK/seed0 [--steps 1200] [--pets-size 192x256]
    .venv/bin/python bench/motip_tiny.py --gpu-check [--clip 30] [--infer-frames 50]

Default mode: writes a synthetic dataset (``--train-seqs`` sequences to train, 2 to validate, 2 held out),
points from the gt box centres, TFP pseudo boxes (GrabCut segmenter), then trains the tiny
config (``configs/motip_tiny.yaml``: model, input size, lr with its warm-up and drops,
clipping, clips per step) from the same initial weights once per label mode, on points +
pseudo boxes (UGL, PEWA) and on gt boxes, for ``--steps`` steps of the same clips (fixed
seed; the trainer's clips, :func:`pstrack.train.datasets.build_clip_dataset`: a random
interval and one augmentation draw per clip, as the tiny config says; the box baseline uses
MOTIP's L1 (5, on image-normalised cxcywh) + GIoU (2), no PEWA). The tracker's
``det_thresh`` / ``newborn_thresh`` are chosen per mode on the validation sequence
(:data:`THRESHOLD_GRID`, best HOTA); the held-out sequence is tracked once with them by
:class:`~pstrack.track.motip_tracker.MotipTracker` and scored. Per mode it prints HOTA, DetA,
AssA, MOTA, IDF1, detections per frame above ``det_thresh``, training images/s, tracking fps,
the chosen thresholds, and the mean of each loss over the last 20 steps; then the point /
box HOTA ratio. Each finished mode is kept in ``--work`` (``result_<mode>.json``,
``model_<mode>.pt``): a rerun with the same settings skips it.

``--pets-labels SEED_DIR``: the same tiny config and budget on PETS09-S2L1 under the
detector benchmark's protocol: trains on frames 1-317 (``--fit``) of the points and TFP
pseudo boxes that ``bench/pets.py`` made in ``SEED_DIR`` (or the gt boxes, box mode), chooses
the thresholds on 318-397 (``--val``; against the pseudo boxes there in points mode, never
gt) and scores 398-795 (``--score``); input 192 x 256 (PETS' people then stand as tall in
pixels as the synthetic figures do at 128 x 160), 16 identity words (up to 9 people in a
clip). The dense arm's figures of ``SEED_DIR`` are printed beside.

``--gpu-check``: the paper's config (ResNet-50 without ImageNet weights, 300 queries,
6 + 6 layers, 30-frame clips with 4 frames under gradients) at 800 x 1440 with AMP on a
random clip: one warm-up and three timed training steps (s/step, peak memory), then the
tracker over ``--infer-frames`` frames (frames/s, peak memory).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def clip_batches(dataset, batch: int, seed: int):
    """Endless batches from a :class:`~pstrack.train.datasets.ClipDataset`, reshuffled (and
    re-augmented) each epoch: ``(images float (B, T, 3, H, W) in [0, 1], targets [B][T])``."""
    from pstrack.train.datasets import collate_clips

    epoch = 0
    while True:
        dataset.set_epoch(epoch)
        order = np.random.default_rng([seed, epoch]).permutation(len(dataset))
        for s in range(0, len(order) - batch + 1, batch):
            images, targets, _ = collate_clips([dataset[int(i)] for i in order[s:s + batch]])
            yield images.float().div_(255.0), targets
        epoch += 1


def train_tiny(model: torch.nn.Module, groups: list[dict], dataset, steps: int, seed: int, lr: float,
               grad_clip: float, batch: int, warmup: float = 0.0, drops: tuple[float, ...] = (),
               gamma: float = 0.1, history: list | None = None) -> tuple[torch.nn.Module, float]:
    """Train a tiny query-based model (MOTIP or AR-MOT, already built) for ``steps`` steps
    with AdamW over its parameter ``groups``: a linear warm-up over ``warmup`` of the steps,
    then the learning rate times ``gamma`` at each fraction of ``drops`` (the trainer's
    :func:`pstrack.train.loop.lr_factor`; the defaults keep it constant). Each step's losses
    go to ``history`` (a list of dicts of floats) when given. Returns the model and training
    images/s."""
    from pstrack.train.loop import lr_factor

    model.train()
    opt = torch.optim.AdamW(groups, lr=lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, steps, warmup, tuple(drops), gamma, "step"))
    torch.manual_seed(seed)
    batches = clip_batches(dataset, batch, seed)
    n_images, seconds = 0, 0.0
    for step in range(steps):
        images, targets = next(batches)
        t0 = time.perf_counter()
        losses = model(images, targets)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        if grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        opt.step()
        sched.step()
        seconds += time.perf_counter() - t0
        n_images += images.shape[0] * images.shape[1]
        if history is not None:
            history.append({k: float(v.detach()) for k, v in losses.items()})
        if step % 50 == 0 or step == steps - 1:
            print(f"  step {step + 1}/{steps}: " + ", ".join(
                f"{k} {float(v.detach()):.3f}" for k, v in losses.items())
                + f" ({n_images / max(seconds, 1e-9):.1f} img/s)", flush=True)
    return model.eval(), n_images / max(seconds, 1e-9)


def _tiny_sequences(args, prefix: str, num_seqs: int):
    from pstrack.commands.points import make_points
    from pstrack.data.sequence import open_sequence
    from pstrack.data.synthetic import generate_dataset
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label

    work = Path(args.work or tempfile.mkdtemp(prefix=prefix))
    data, points, pseudo = work / "data", work / "points", work / "pseudo"
    print(f"work folder: {work}")
    dirs = generate_dataset(data, overwrite=True, num_seqs=num_seqs, num_frames=args.frames,
                            num_objects=4, seed=args.seed)
    make_points(data, points, seed=args.seed, overwrite=True)   # the data above was made again too
    t0 = time.perf_counter()
    pseudo_label(PseudoConfig(data=str(data), points=str(points), out=str(pseudo)), progress=False)
    print(f"TFP pseudo boxes (GrabCut): {time.perf_counter() - t0:.0f} s")
    seqs = [open_sequence(d) for d in dirs]
    if getattr(args, "oracle_boxes", False):
        pseudo = oracle_pseudo_boxes(seqs, work / "pseudo_oracle")
        print(f"--oracle-boxes: points mode trains on the gt boxes as pseudo boxes ({pseudo})")
    return work, points, pseudo, seqs


def oracle_pseudo_boxes(seqs, out: Path) -> Path:
    """A diagnostic, never PS-Track: the gt boxes (xywh pixels) of ``seqs`` written as pseudo
    boxes with S_joint = S_seg = IoU_prior = 1, so that points mode's losses (UGL, PEWA) are
    measured with perfect boxes; the gap to TFP's boxes is the labels' share."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.labels.pseudo_boxes import PseudoTable, write_pseudo

    for seq in seqs:
        gt = read_gt(seq)
        gt = gt.select(gt.score != 0)                 # the rows the clicks come from
        ones = np.ones(len(gt.frame), dtype=np.float32)
        write_pseudo(out / f"{seq.name}.txt", PseudoTable(gt.frame, gt.id, gt.xywh, ones, ones, ones,
                                                          np.zeros(len(ones), dtype=int)))
    return out


def tiny_data(args, prefix: str):
    """The tiny benches' data: 4 synthetic sequences of ``args.frames`` frames (3 to train,
    1 held out), clicks at the box centres and their TFP pseudo boxes. Returns ``(work,
    points_dir, pseudo_dir, train_sequences, held_out_sequence)``."""
    work, points, pseudo, seqs = _tiny_sequences(args, prefix, 4)
    return work, points, pseudo, seqs[:3], seqs[3]


def tiny_data_with_validation(args, prefix: str):
    """The MOTIP bench's data: ``args.train_seqs`` synthetic training sequences, then 2 to
    choose the tracker's thresholds on and 2 held out and only scored (each ``args.frames``
    frames, clicks at the box centres, TFP pseudo boxes). Returns ``(work, points_dir,
    pseudo_dir, train_sequences, validation_root, held_out_root)``, the two roots folders of
    links to their sequences (what :func:`pstrack.eval.metrics.evaluate` scores together)."""
    n = args.train_seqs
    work, points, pseudo, seqs = _tiny_sequences(args, prefix, n + 4)
    roots = []
    for name, part in (("validation", seqs[n:n + 2]), ("held_out", seqs[n + 2:])):
        root = work / name
        root.mkdir(exist_ok=True)
        for seq in part:
            link = root / seq.name
            if not link.exists():
                link.symlink_to(seq.path.resolve(), target_is_directory=True)
        roots.append(root)
    return work, points, pseudo, seqs[:n], roots[0], roots[1]


class CountingDetector:
    """A detector wrapper counting the detections scored above ``threshold`` per frame."""

    def __init__(self, detector, threshold: float):
        self.detector, self.threshold = detector, threshold
        self.frames = self.above = 0

    def _count(self, dets):
        self.frames += len(dets)
        self.above += sum(int((d["scores"] > self.threshold).sum()) for d in dets)
        return dets

    def prepare_frames(self, frames):
        return self.detector.prepare_frames(frames)

    def detect_prepared(self, prepared):
        return self._count(self.detector.detect_prepared(prepared))

    def detect_frames(self, frames):
        return self._count(self.detector.detect_frames(frames))


# the tracker thresholds the validation sequence chooses from (det_thresh, newborn_thresh)
THRESHOLD_GRID = [(d, n) for d in (0.2, 0.3, 0.4) for n in (0.3, 0.4, 0.5, 0.6) if n >= d]
FIGURES = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")


def track_and_score(model, input_size, root: Path, out: Path, det_thresh: float, newborn_thresh: float):
    """Track every sequence under ``root`` with the MOTIP tracker at the given thresholds and
    score them together: ``(figures, detections per frame above det_thresh, tracking fps)``."""
    from pstrack.data.sequence import find_sequences
    from pstrack.eval.metrics import evaluate
    from pstrack.model.inference import MotipInference
    from pstrack.track.motip_tracker import MotipTracker
    from pstrack.track.sequence import track_sequence

    det = CountingDetector(MotipInference(model, input_size), det_thresh)
    frames = seconds = 0.0
    for seq in find_sequences(root):
        res = track_sequence(det, MotipTracker(model, det_thresh=det_thresh, newborn_thresh=newborn_thresh),
                             seq, batch_size=1)
        res.write(out / f"{seq.name}.txt")
        frames += seq.num_frames
        seconds += seq.num_frames / max(res.fps, 1e-9)
    figures = evaluate(root, out)["combined"]
    return {k: float(figures[k]) for k in FIGURES}, det.above / max(det.frames, 1), frames / max(seconds, 1e-9)


BOX_GIOU = 0.4      # the box-supervised baseline's GIoU weight beside L1 (MOTIP's 5 : 2)


def mode_config(cfg, mode: str, points_giou: float | None = None, points_loss: str = "ugl"):
    """``cfg`` (a MOTIP or AR-MOT config) for label ``mode``: PS-Track (``points_loss`` plus
    ``points_giou`` times the S_joint-weighted GIoU, None: the config's own ``lambda_giou``;
    PEWA on) for ``'points'``, the baseline (L1 + :data:`BOX_GIOU` x GIoU, no PEWA) for
    ``'box'``."""
    points = mode == "points"
    giou = (cfg.lambda_giou if points_giou is None else points_giou) if points else BOX_GIOU
    return dataclasses.replace(cfg, box_loss=points_loss if points else "l1", lambda_giou=giou,
                               use_pewa=points)


def train_mode(mode: str, cfg, init: dict, sequences, points, pseudo, frame_range, input_size,
               schedule: dict, augment, lr: float, args):
    """Train the tiny MOTIP model in label ``mode`` from the weights ``init`` for ``args.steps``
    steps on the clips of ``sequences`` (``frame_range`` 1-based inclusive, or None: all
    frames): PS-Track (UGL, or ``args.points_loss``, plus the YAML's ``lambda_giou``, or
    ``args.points_giou``, times the S_joint-weighted GIoU, + PEWA) on points + pseudo boxes,
    or the baseline, MOTIP's L1 (5) + GIoU (2), no PEWA, on gt boxes. Returns ``(model,
    training images/s, per-step losses)``."""
    from pstrack.model.motip import build_motip, motip_param_groups
    from pstrack.train.datasets import build_clip_dataset

    mode_cfg = mode_config(cfg, mode, args.points_giou, args.points_loss)
    ds = build_clip_dataset(sequences, mode, input_size, points, pseudo, frame_range=frame_range,
                            augment=augment, seed=args.seed, clip_length=cfg.clip_length,
                            max_interval=cfg.clip_max_interval, include_empty=True, progress=False)
    warmup, drops = float(schedule["warmup"]), tuple(schedule["lr_drops"])
    print(f"{mode}: training {args.steps} steps on {len(ds)} clips (lr {lr}, warm-up {warmup}, "
          f"drops {drops}) ...", flush=True)
    model = build_motip(mode_cfg)
    model.load_state_dict(init, strict=False)
    history: list[dict] = []
    model, ips = train_tiny(model, motip_param_groups(model, lr, float(schedule["backbone_lr_mult"]),
                                                      float(schedule["weight_decay"])),
                            ds, args.steps, args.seed, lr, float(schedule["grad_clip"]),
                            int(schedule["batch_size"]), warmup, drops, float(schedule["lr_gamma"]),
                            history)
    return model, ips, history


def tiny_setup(args, extra_overrides: dict | None = None):
    """The tiny config with ``--set`` (and ``extra_overrides``) applied: ``(MotipConfig,
    augmentation, the YAML's schedule dict, lr, the initial weights)``; the initial weights
    are drawn from ``args.seed``, the same for every label mode."""
    import yaml

    from pstrack.model.motip import build_motip, load_motip_config
    from pstrack.train.config import load_train_config

    tiny = ROOT / "configs" / "motip_tiny.yaml"
    overrides = {**(extra_overrides or {}),
                 **{k: yaml.safe_load(v) for k, v in (x.split("=", 1) for x in args.set)}}
    cfg = load_motip_config(tiny, overrides)
    augment = load_train_config(tiny).augmentation()
    schedule = yaml.safe_load(tiny.read_text())
    lr = args.lr if args.lr is not None else float(schedule["lr"])
    torch.manual_seed(args.seed)
    return cfg, augment, schedule, lr, build_motip(cfg).state_dict()


def run_settings(args, schedule: dict, lr: float, **extra) -> dict:
    """What a finished mode's result is kept for: a rerun with other settings trains again."""
    if args.points_loss != "ugl":
        extra["points_loss"] = args.points_loss
    if args.points_giou is not None:
        extra["points_giou"] = args.points_giou
    return {"steps": args.steps, "seed": args.seed, "lr": lr, "set": sorted(args.set),
            "warmup": float(schedule["warmup"]), "drops": list(schedule["lr_drops"]),
            "config": (ROOT / "configs" / "motip_tiny.yaml").read_text(), **extra}


def kept_row(done: Path, settings: dict) -> dict | None:
    """The row of a mode finished with ``settings`` (``done``: its result JSON), else None."""
    import json

    if done.exists() and json.loads(done.read_text())["settings"] == settings:
        print(f"kept from {done}")
        return json.loads(done.read_text())["row"]
    return None


def last_losses(history: list[dict]) -> dict:
    """Each loss's mean over the last 20 steps."""
    last = history[-20:]
    return {k: float(np.mean([h[k] for h in last])) for k in last[0]}


def print_rows(rows: dict, keys) -> None:
    """The per-mode table, each mode's last losses and the point / box HOTA ratio."""
    print(f"{'labels':8s}" + "".join(f"{k:>15s}" for k in keys))
    for mode, r in rows.items():
        print(f"{mode:8s}" + "".join(f"{r[k]:15.3f}" for k in keys))
    for mode, r in rows.items():
        print(f"{mode} last losses (mean of the last 20 steps): "
              + ", ".join(f"{k} {v:.3f}" for k, v in r["last losses"].items()))
    if "box" in rows and "points" in rows and rows["box"]["HOTA"] > 0:
        print(f"point / box HOTA: {rows['points']['HOTA'] / rows['box']['HOTA']:.3f}")


ROW_KEYS = (*FIGURES, "det/frame", "train img/s", "track fps", "det_thresh", "newborn_thresh", "val HOTA")


def choose_and_score(validate, score, ips: float, history: list[dict]) -> dict:
    """A mode's row: ``(det_thresh, newborn_thresh)`` chosen from :data:`THRESHOLD_GRID` by
    the HOTA of ``validate(d, n)`` (figures on the validation frames, never the scored ones),
    then ``score(d, n)`` -> ``(figures, detections per frame above d, fps)`` once with them."""
    best = None
    for d, n in THRESHOLD_GRID:
        hota = validate(d, n)["HOTA"]
        print(f"  validation det {d} newborn {n}: HOTA {hota:.3f}")
        if best is None or hota > best[0]:
            best = (hota, d, n)
    val_hota, d, n = best
    figures, per_frame, fps = score(d, n)
    return {**figures, "det/frame": per_frame, "train img/s": ips, "track fps": fps,
            "det_thresh": d, "newborn_thresh": n, "val HOTA": val_hota,
            "last losses": last_losses(history)}


def run_modes(args, work: Path, settings: dict, train, validate, score) -> dict:
    """Each label mode of ``args.modes``: kept from ``work`` when it finished there with
    ``settings``; else ``train(mode)`` -> ``(model, images/s, losses)``, the weights saved as
    ``model_<mode>.pt``, and its row by :func:`choose_and_score` with ``validate(model, mode,
    d, n)`` and ``score(model, mode, d, n)``, kept as ``result_<mode>.json``. Returns mode -> row."""
    import json

    rows = {}
    for mode in args.modes.split(","):
        done = work / f"result_{mode}.json"
        rows[mode] = kept_row(done, settings)
        if rows[mode] is not None:
            continue
        model, ips, history = train(mode)
        torch.save(model.state_dict(), work / f"model_{mode}.pt")
        rows[mode] = choose_and_score(functools.partial(validate, model, mode),
                                      functools.partial(score, model, mode), ips, history)
        done.write_text(json.dumps({"settings": settings, "row": rows[mode]}, indent=1))
    return rows


def run_tiny(args) -> int:
    work, points, pseudo, train_seqs, val_seq, eval_seq = tiny_data_with_validation(args, "motip_tiny_")
    cfg, augment, schedule, lr, init = tiny_setup(args)
    input_size = tuple(schedule["input_size"])
    settings = run_settings(args, schedule, lr, frames=args.frames, train_seqs=args.train_seqs,
                            **({"oracle_boxes": True} if args.oracle_boxes else {}))

    def train(mode):
        return train_mode(mode, cfg, init, train_seqs, points, pseudo, None, input_size, schedule,
                          augment, lr, args)

    def validate(model, mode, d, n):
        return track_and_score(model, input_size, val_seq, work / f"val_{mode}_{d}_{n}", d, n)[0]

    def score(model, mode, d, n):
        return track_and_score(model, input_size, eval_seq, work / f"tracks_{mode}", d, n)

    rows = run_modes(args, work, settings, train, validate, score)
    print()
    print(f"MOTIP tiny, {args.steps} steps, seed {args.seed}, {args.frames} frames per sequence; "
          f"{args.train_seqs} training sequences; thresholds chosen on {', '.join(sorted(x.name for x in val_seq.iterdir()))}, "
          f"scored on {', '.join(sorted(x.name for x in eval_seq.iterdir()))}"
          + ("; --oracle-boxes: the points row trained on gt boxes (a diagnostic, not PS-Track)"
             if args.oracle_boxes else ""))
    print_rows(rows, ROW_KEYS)
    return 0


def track_frames(model, input_size, seq, frames: tuple[int, int], reference, out: Path,
                 det_thresh: float, newborn_thresh: float):
    """Track ``frames`` (1-based, inclusive) of ``seq`` with the MOTIP tracker and score them
    against ``reference`` (a MotTable, xywh pixels: gt, or pseudo boxes on validation frames
    of points mode): ``(figures, detections per frame above det_thresh, tracking fps)``."""
    from pstrack.data.motio import read_mot
    from pstrack.eval.metrics import score_sequence, summarise
    from pstrack.model.inference import MotipInference
    from pstrack.track.motip_tracker import MotipTracker
    from pstrack.track.sequence import track_sequence

    det = CountingDetector(MotipInference(model, input_size), det_thresh)
    res = track_sequence(det, MotipTracker(model, det_thresh=det_thresh, newborn_thresh=newborn_thresh),
                         seq, frames=frames, batch_size=1)
    pred = read_mot(res.write(out / f"{seq.name}.txt"))
    figures = summarise(score_sequence(reference, pred, frames=frames))
    return {k: float(figures[k]) for k in FIGURES}, det.above / max(det.frames, 1), res.fps


def pets_inputs(args, arm: str):
    """The PETS mode's inputs, checked (``--pets-labels``, ``--pets-data``, ``--fit`` /
    ``--val`` / ``--score``, ``--work``, ``--pets-size``): the sequence, the points and pseudo
    folders, the three frame ranges (1-based, inclusive), the work folder and the network input
    (H, W pixels). ``arm`` names the bench in errors and the temporary folder."""
    from pstrack.data.sequence import open_sequence
    from pstrack.data.splits import parse_range

    labels = Path(args.pets_labels)
    points, pseudo = labels / "points", labels / "pseudo"
    seq = open_sequence(Path(args.pets_data))
    fit, val, score_frames = (parse_range(x) for x in (args.fit, args.val, args.score))
    if not (fit[1] < val[0] <= val[1] < score_frames[0]):
        raise SystemExit(f"{arm}_tiny.py: error: fit {args.fit}, validation {args.val} and scored "
                         f"{args.score} frames must be disjoint and in that order")
    for name in (points, pseudo):
        if not (name / f"{seq.name}.txt").is_file():
            raise SystemExit(f"{arm}_tiny.py: error: {name / (seq.name + '.txt')} not found "
                             "(--pets-labels: a bench/pets.py seed folder)")
    work = Path(args.work or tempfile.mkdtemp(prefix=f"{arm}_pets_"))
    work.mkdir(parents=True, exist_ok=True)
    input_size = tuple(int(v) for v in args.pets_size.split("x"))
    return seq, points, pseudo, (fit, val, score_frames), work, input_size


def run_pets(args) -> int:
    """The tiny MOTIP arm on PETS09-S2L1 under the detector benchmark's protocol (fit 1-317,
    choose the tracker's thresholds on 318-397, score 398-795), both label modes, with the
    points and TFP pseudo boxes of a ``bench/pets.py`` seed folder (``--pets-labels``), so
    that its dense-arm figures stand beside these."""
    import json

    from pstrack.data.groundtruth import read_gt
    from pstrack.data.motio import read_mot

    seq, points, pseudo, (fit, val, score_frames), work, input_size = pets_inputs(args, "motip")
    labels = Path(args.pets_labels)
    cfg, augment, schedule, lr, init = tiny_setup(args, {"num_id_vocabulary": 16})
    settings = run_settings(args, schedule, lr, data=str(seq.path), labels=str(labels),
                            fit=args.fit, val=args.val, score=args.score, input_size=list(input_size))
    pseudo_val = read_mot(pseudo / f"{seq.name}.txt", what="pseudo-box")
    pseudo_val = pseudo_val.select(pseudo_val.score > 0)
    gt = functools.cache(lambda: read_gt(seq))

    def train(mode):
        return train_mode(mode, cfg, init, [seq], points, pseudo, fit, input_size, schedule,
                          augment, lr, args)

    def validate(model, mode, d, n):
        # against what the mode may read there: gt boxes for the box baseline, its own pseudo
        # boxes for points
        ref = gt() if mode == "box" else pseudo_val
        return track_frames(model, input_size, seq, val, ref, work / f"val_{mode}_{d}_{n}", d, n)[0]

    def score(model, mode, d, n):
        return track_frames(model, input_size, seq, score_frames, gt(), work / f"tracks_{mode}", d, n)

    rows = run_modes(args, work, settings, train, validate, score)
    print()
    print(f"MOTIP tiny on {seq.name}, {args.steps} steps, seed {args.seed}, input {args.pets_size}; "
          f"fit {args.fit}, thresholds chosen on {args.val}, scored on {args.score}")
    print_rows(rows, ROW_KEYS)
    dense = labels / "results.json"
    split = json.loads(dense.read_text()).get("split", {}) if dense.is_file() else {}
    if [split.get(k) for k in ("fit", "val", "score")] == [args.fit, args.val, args.score]:
        print(f"the dense arm on the same labels and frames ({dense}):")
        for mode, s in json.loads(dense.read_text())["scores"].items():
            print(f"{mode:8s}" + "".join(f"{s['combined'][k]:15.3f}" for k in FIGURES))
    return 0


def run_gpu_check(args) -> int:
    from pstrack.model.inference import MotipInference
    from pstrack.model.motip import build_motip, load_motip_config
    from pstrack.track.base import Detections
    from pstrack.track.motip_tracker import MotipTracker

    if not torch.cuda.is_available():
        print(f"motip_tiny.py --gpu-check: error: no CUDA device (torch {torch.__version__}, built "
              f"for CUDA {torch.version.cuda or 'none'}); it runs the paper-size step on a GPU only",
              file=sys.stderr)
        return 2
    dev = "cuda"
    cfg = dataclasses.replace(load_motip_config(ROOT / "configs" / "motip_dancetrack.yaml"),
                              pretrained=None, clip_length=args.clip)
    dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    model = build_motip(cfg).to(dev).train()
    print(f"device {torch.cuda.get_device_name()}, AMP {dtype}, params "
          f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M, deformable attention: "
          f"{'compiled kernel' if __import__('pstrack.model.motip', fromlist=['x']).compiled_kernel() else 'pure PyTorch'}")
    h, w = 800, 1440
    g = torch.Generator().manual_seed(0)
    images = torch.rand(1, args.clip, 3, h, w, generator=g).to(dev)
    n = 20
    centres = torch.rand(n, 2, generator=g) * torch.tensor([w - 200, h - 300]) + torch.tensor([100, 150])
    targets = [[{"points": (centres + t * 2).to(dev), "ids": torch.arange(n, device=dev),
                 "boxes": torch.cat([centres + t * 2 - torch.tensor([40, 100]),
                                     centres + t * 2 + torch.tensor([40, 100])], 1).to(dev),
                 "box_scores": torch.full((n,), 0.8, device=dev)} for t in range(args.clip)]]
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    scaler = torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)
    times = []
    torch.cuda.reset_peak_memory_stats()
    for i in range(4):
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        with torch.autocast("cuda", dtype=dtype):
            losses = model(images, targets)
        opt.zero_grad(set_to_none=True)
        scaler.scale(losses["loss"]).backward()
        scaler.unscale_(opt)
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1)
        scaler.step(opt)
        scaler.update()
        torch.cuda.synchronize()
        if i:
            times.append(time.perf_counter() - t0)
        print(f"  step {i}: " + ", ".join(f"{k} {float(v.detach()):.3f}" for k, v in losses.items()))
    print(f"training: {np.mean(times):.2f} s/step ({1 / np.mean(times):.3f} it/s, "
          f"{args.clip / np.mean(times):.1f} clip frames/s), peak memory "
          f"{torch.cuda.max_memory_allocated() / 2 ** 30:.1f} GiB")
    del opt, losses
    torch.cuda.empty_cache()
    torch.cuda.reset_peak_memory_stats()
    with torch.no_grad():
        model.class_embed[-1].bias.fill_(0.0)        # untrained: make some queries confident
    detector = MotipInference(model, tuple(images.shape[-2:]), "cuda", dtype)
    tracker = MotipTracker(model)
    frames = [(f * 255).to(torch.uint8).permute(1, 2, 0).contiguous().cpu().numpy()
              for f in images[0, :min(args.clip, args.infer_frames)]]

    def step(rgb):
        (det,) = detector.detect_frames([rgb])
        return tracker.update(Detections(det["boxes"], det["scores"], det["embeddings"]))

    step(frames[0])
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    count = 0
    while count < args.infer_frames:
        step(frames[count % len(frames)])
        count += 1
    torch.cuda.synchronize()
    sec = time.perf_counter() - t0
    print(f"inference (detector + ID decoder + assignment): {count / sec:.2f} frames/s, peak memory "
          f"{torch.cuda.max_memory_allocated() / 2 ** 30:.1f} GiB")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gpu-check", action="store_true", help="paper-size step + inference on CUDA")
    p.add_argument("--steps", type=int, default=300, help="training steps per label mode")
    p.add_argument("--modes", default="points,box", help="label modes to run (comma separated); "
                   "a mode already finished in --work with the same settings is kept")
    p.add_argument("--frames", type=int, default=60, help="frames per synthetic sequence")
    p.add_argument("--train-seqs", type=int, default=10, help="synthetic training sequences "
                   "(2 more validate, 2 more are held out)")
    p.add_argument("--lr", type=float, default=None, help="default: configs/motip_tiny.yaml's")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a MotipConfig field of the tiny config (repeatable), e.g. num_queries=30")
    p.add_argument("--work", default=None, help="output folder (default: a new temporary one)")
    p.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (0: torch's default; 1 is faster on a busy machine)")
    p.add_argument("--clip", type=int, default=30, help="--gpu-check: clip length")
    p.add_argument("--infer-frames", type=int, default=50, help="--gpu-check: frames to track")
    p.add_argument("--points-loss", default="ugl", choices=("ugl", "ugl-laplace"),
                   help="points mode's box loss: the paper's Gaussian UGL or its Laplace form")
    p.add_argument("--points-giou", type=float, default=None, metavar="W",
                   help="points mode: W times the GIoU loss, each box weighted by its S_joint, beside "
                        "UGL (default: the YAML's lambda_giou, 0.4; 0: the paper's single term)")
    p.add_argument("--oracle-boxes", action="store_true",
                   help="diagnostic: points mode trains on the gt boxes as its pseudo boxes "
                        "(S_joint 1), the ceiling the labels leave to PS-Track's losses")
    p.add_argument("--pets-labels", default=None, metavar="SEED_DIR",
                   help="train on PETS09-S2L1 instead of synthetic data, with the points and pseudo "
                        "boxes of this bench/pets.py seed folder (e.g. WORK/seed0)")
    p.add_argument("--pets-data", default=str(ROOT.parent / "shared" / "data" / "PETS09-S2L1"))
    p.add_argument("--pets-size", default="192x256", help="--pets-labels: input HxW pixels "
                   "(192 rows make PETS' people as tall as the synthetic figures at 128)")
    p.add_argument("--fit", default="1-317", help="--pets-labels: training frames")
    p.add_argument("--val", default="318-397", help="--pets-labels: frames choosing the thresholds")
    p.add_argument("--score", default="398-795", help="--pets-labels: scored frames")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch threads: {torch.get_num_threads()}")
    if args.gpu_check:
        return run_gpu_check(args)
    return run_pets(args) if args.pets_labels else run_tiny(args)


if __name__ == "__main__":
    sys.exit(main())
