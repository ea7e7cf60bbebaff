"""The pipeline's steps as functions of a :class:`~pstrack.pipeline.runner.Pipeline`
(``pipe``: its settings, work folder, sequences and frame split). Each returns the JSON-able
result its marker keeps. Ground truth is read only through :mod:`.scoring`, and only where
a sequence has it.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import torch

from pstrack.config import resolve_config
from pstrack.data.motio import read_mot
from pstrack.data.splits import range_text
from pstrack.data.synthetic import generate_dataset
from pstrack.devices import resolve_device
from pstrack.errors import PstrackError, PstrackWarning
from pstrack.eval.validation import (choose_associator, choose_in_sweep, dense_detector, detect_frames_of, validate,
                                     validation_labels)
from pstrack.formats.exporting import export_boxes
from pstrack.fsutil import atomic_save
from pstrack.labels.points import annotation_cost, points_path, synthesize_points, write_points
from pstrack.pipeline import scoring
from pstrack.pseudo.labelling import PseudoConfig, pseudo_label
from pstrack.pseudo.show import show_pseudo
from pstrack.runs import load_model
from pstrack.track.dataset import DETECTOR_BYTE_DEFAULTS, check_association, track_dataset
from pstrack.train.config import TrainConfig, load_train_config
from pstrack.train.loop import train
from pstrack.train.refine import RefineConfig, refine


# -- data and labels ---------------------------------------------------------------------
def make_data(pipe) -> list[str]:
    """The synthetic dataset of ``synth`` in ``work/data``; returns the sequence names."""
    return [p.name for p in generate_dataset(pipe.data_root, overwrite=True, **pipe.cfg.synth)]


def make_points(pipe) -> dict:
    """Points of the training sequences and frames only (what a user would click): gt box
    centres plus ``noise_sigma`` pixels of noise, in ``work/points``."""
    rng = np.random.default_rng(pipe.cfg.seed)
    frames = pipe.split.train                   # fit + validation frames
    seqs = pipe.train_seqs
    if not scoring.with_gt(seqs):
        raise PstrackError("no points_dir given and no gt to synthesise points from: click the "
                           "sequences (pstrack annotate / pstrack import) and set points_dir", pipe.data_root)
    for old in (pipe.work / "points").glob("*.txt"):     # a redone step leaves no stale sequence
        old.unlink()
    n_points = 0
    for seq in seqs:
        pts = synthesize_points(scoring.gt_boxes(seq), seq.width, seq.height, pipe.cfg.noise_sigma, rng)
        if frames is not None:
            pts = pts.select((pts.frame >= frames[0]) & (pts.frame <= frames[1]))
        write_points(points_path(pipe.work / "points", seq.name), pts)
        n_points += len(pts)
    return annotation_cost(n_points, n_points)


def make_pseudo(pipe, out_name: str = "pseudo", step: str = "pseudo", **overrides) -> dict | None:
    """TFP over the training sequences (those with a points file) into ``work/<out_name>``;
    returns the pseudo-box quality against gt on the training frames where the sequences
    have gt (a diagnostic: gt is read only to score, after the boxes are written), else
    ``None``."""
    settings = {**pipe.cfg.pseudo, **overrides, "data": str(pipe.data_root), "points": str(pipe.points_dir),
                "out": str(pipe.work / out_name)}
    cfg = resolve_config(PseudoConfig, None, settings)
    with warnings.catch_warnings():
        # sequences tracked only have no points by design: no warning for them
        warnings.filterwarnings("ignore", message=r".*no points file", category=PstrackWarning)
        files = pseudo_label(cfg, progress=pipe.cfg.progress, overwrite=pipe.overwrite)
    return scoring.pseudo_scores(pipe.train_seqs, files, pipe.split.train, pipe.log, step)


def make_pseudo_picture(pipe) -> dict:
    """Naive pseudo boxes (no negatives, no prior) for comparison, and a few frames with
    points, naive boxes (red) and TFP boxes (green)."""
    naive = make_pseudo(pipe, "pseudo_naive", "pseudo_picture", negatives=False, prior=False)
    files = show_pseudo(pipe.data_root, pipe.work / "pseudo", pipe.work / "pseudo_picture",
                        compare=pipe.work / "pseudo_naive", points=pipe.points_dir, step=10, max_frames=2)
    return {"naive": naive, "pictures": [str(f) for f in files]}


def refine_round(pipe, r: int) -> dict | None:
    """Self-training round ``r``: the points run of round ``r - 1`` refines that round's
    pseudo boxes into ``pseudo_round<r>/``; returns their quality against gt on the training
    frames where there is gt (as for TFP's), else ``None``."""
    prev_pseudo = "pseudo" if r == 1 else f"pseudo_round{r - 1}"
    prev_run = "run_points" if r == 1 else f"run_points_round{r - 1}"
    settings = {**pipe.cfg.refine, "run": str(pipe.work / prev_run), "data": str(pipe.data_root),
                "split": pipe.cfg.split, "points": str(pipe.points_dir), "pseudo": str(pipe.work / prev_pseudo),
                "out": str(pipe.work / f"pseudo_round{r}"), "device": pipe.cfg.device}
    files = refine(resolve_config(RefineConfig, None, settings))
    return scoring.pseudo_scores(pipe.train_seqs, files, pipe.split.train, pipe.log, f"refine_round{r}")


# -- training ---------------------------------------------------------------------------
def validation_reference(pipe, mode: str, pseudo: str = "pseudo") -> list[tuple]:
    """``(sequence, reference table)`` of the validation frames for label ``mode``: gt
    boxes (box mode) or the pseudo boxes of folder ``pseudo`` with score > 0 (points mode:
    the points user's own labels; no gt is read)."""
    return validation_labels(pipe.train_seqs, pipe.split.val, None if mode == "box" else pipe.work / pseudo)


def train_config(pipe, mode: str, pseudo: str, run_name: str, frames: tuple[int, int] | None) -> TrainConfig:
    """The :class:`TrainConfig` of label ``mode`` trained into ``work/<run_name>`` on
    ``frames`` (1-based, inclusive) of the training sequences: the config's shared ``train``
    settings plus the run's data, labels, seed and device."""
    c = pipe.cfg
    overrides = {k: v for k, v in c.train.items() if k != "model"}
    overrides.update(data=str(pipe.data_root), split=c.split, labels=mode, out=str(pipe.work / run_name),
                     train_frames=range_text(frames), seqmap=pipe.seqmap(pipe.train_names), seed=c.seed,
                     device=c.device, progress=c.progress)
    if mode == "points":
        overrides.update(points=str(pipe.points_dir), pseudo=str(pipe.work / pseudo))
    return load_train_config(None, overrides, c.train.get("model"))


def best_validation(path: Path) -> dict | None:
    """The row of highest validation HOTA in a ``validation.jsonl`` (first on ties), or ``None``."""
    if not path.is_file():
        return None
    best = None
    for line in path.read_text().splitlines():
        if line.strip():
            row = json.loads(line)
            if best is None or row["HOTA"] > best["HOTA"]:
                best = row
    return best


def train_mode(pipe, mode: str, pseudo: str = "pseudo", run_name: str | None = None) -> dict:
    """Fit the detector of ``mode`` on the fit frames; validate every ``val_every`` epochs
    (and at the last) on the validation frames; keep the best checkpoint as
    ``<run>/val_best.pt`` and its BYTE thresholds. Returns the run folder, the chosen
    weights and the validation (chosen epoch, thresholds, HOTA and recall there)."""
    split = pipe.split
    cfg = train_config(pipe, mode, pseudo, run_name or f"run_{mode}", split.fit)
    run = Path(cfg.out)
    ref = validation_reference(pipe, mode, pseudo)
    log_path = run / "validation.jsonl"
    every = pipe.cfg.val_every

    def on_epoch_end(model, epoch):
        if cfg.arch != "dense" or not ref or (epoch != cfg.epochs and (not every or epoch % every)):
            return None
        v = validate(model, ref, cfg.input_size, split.val, "cpu" if pipe.cfg.device == "cpu"
                     else next(model.parameters()).device.type)
        row = {"epoch": epoch, **v.to_dict()}
        best = best_validation(log_path)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "a") as f:
            f.write(json.dumps(row) + "\n")
        if best is None or v.hota > best["HOTA"]:
            atomic_save(run / "val_best.pt", lambda tmp: torch.save(model.state_dict(), tmp))
        return {"val_HOTA": v.hota}

    train(cfg, resume=(run / "checkpoint.pt").is_file(), overwrite=pipe.overwrite, on_epoch_end=on_epoch_end)
    best = best_validation(log_path)
    if best is None:
        return {"run": str(run), "validation": None}
    return {"run": str(run), "weights": str(run / "val_best.pt"),
            "validation": {k: best[k] for k in ("epoch", "frames", "association", "HOTA", "recall")}}


def refit_mode(pipe, mode: str, trained: dict, pseudo: str = "pseudo", run_name: str | None = None) -> dict:
    """Train ``mode``'s detector again, on fit + validation frames, with the same settings
    and seed, and keep its weights at the epoch chosen on validation
    (``<run>_refit/chosen.pt``); the thresholds chosen on validation are kept too. Returns
    :func:`train_mode`'s dict for the refitted run."""
    chosen = (trained or {}).get("validation")
    if not chosen:
        raise PstrackError(f"refit: the {mode} run has no validation to take the epoch and "
                           "thresholds from (val_every / validation frames)")
    epoch = int(chosen["epoch"])
    cfg = train_config(pipe, mode, pseudo, f"{run_name or 'run_' + mode}_refit", pipe.split.train)
    run = Path(cfg.out)

    def on_epoch_end(model, e):
        if e == epoch:
            atomic_save(run / "chosen.pt", lambda tmp: torch.save(model.state_dict(), tmp))

    train(cfg, resume=(run / "checkpoint.pt").is_file(), overwrite=pipe.overwrite,
          on_epoch_end=on_epoch_end, stop_after=epoch)
    return {"run": str(run), "weights": str(run / "chosen.pt"),
            "validation": {**chosen, "refit_frames": range_text(pipe.split.train)}}


# -- association and tracking -------------------------------------------------------------
def choose_association(pipe, mode: str, trained: dict, pseudo: str = "pseudo") -> dict:
    """The association method of ``associators`` and its thresholds that link the
    detections of ``trained``'s chosen checkpoint (the model fitted on the fit frames) best
    on the validation frames, against ``mode``'s own labels there
    (:func:`validation_reference`: no gt in points mode). The detector runs once; each method
    sweeps its :func:`~pstrack.eval.validation.association_grid`. Returns ``{'associator',
    'association' (its parameters), 'HOTA', 'frames', 'candidates' (method -> its best
    parameters and HOTA)}``."""
    c = pipe.cfg
    for name in c.associators:
        check_association(name)                  # a missing optional package: before any work
    frames = pipe.split.val
    if frames is None or not (trained or {}).get("weights"):
        raise PstrackError(f"choosing the association method needs validation frames and the "
                           f"{mode} run's validated checkpoint (val_every, val_frames)", pipe.work)
    device = resolve_device(c.device)
    model, run_cfg = load_model(Path(trained["run"]), device, weights=trained["weights"])
    detector = dense_detector(model, run_cfg["input_size"], device, flip_test=c.flip_test, bf16=pipe.bf16,
                              nms_iou=c.nms_iou)
    cached = [(seq, ref, detect_frames_of(detector, seq, run_cfg["input_size"], frames, device))
              for seq, ref in validation_reference(pipe, mode, pseudo)]
    best, candidates = choose_associator(cached, frames, c.associators, c.fill_gaps,
                                         c.association_choice, c.smooth_seconds)
    for name, cand in candidates.items():
        ranked = (f" (ranked by {100 * cand['ranked_by']:.1f}, {c.association_choice})"
                  if c.association_choice != "argmax" else "")
        pipe.log(f"[associate_{mode}] {name}: validation HOTA {100 * cand['HOTA']:.1f}{ranked} "
                 f"with {cand['association']}")
    return {"associator": best, **candidates[best], "frames": range_text(frames), "candidates": candidates}


def byte_choice(pipe, trained: dict) -> dict:
    """BYTE's thresholds by ``association_choice`` from the validation sweep of the chosen
    checkpoint's epoch (``<run>/validation.jsonl`` of :func:`train_mode`'s ``trained``)."""
    epoch, path = trained["validation"]["epoch"], Path(trained["run"]) / "validation.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    row = next(r for r in rows if r["epoch"] == epoch)
    return choose_in_sweep(row["sweep"], "byte", pipe.cfg.association_choice)[0]


def link_choice(pipe, fitted: dict, chosen: dict | None) -> tuple[str, dict]:
    """``(associator, parameters)`` that link the tracked frames: the method chosen on
    validation (``chosen``, :func:`choose_association`), else BYTE with the thresholds of the
    fitted run's validation (:func:`byte_choice` under ``association_choice``); explicit
    ``association`` settings win over chosen ones."""
    c = pipe.cfg
    if chosen:
        return chosen["associator"], dict(chosen["association"])
    validated = (fitted.get("validation") or {}).get("association")
    if c.is_dense and c.association_choice != "argmax" and validated:
        return "byte", {**byte_choice(pipe, fitted), **(c.association or {})}
    return "byte", {**dict(validated or {}), **(c.association or {})}


def track_and_score(pipe, mode: str, trained: dict, fitted: dict, chosen: dict | None = None) -> dict:
    """Track the frames to track (``eval_frames``; all frames when a run scores nothing) of
    every sequence asked for with ``trained``'s model and the association of
    :func:`link_choice`, into ``work/tracks_<mode>/``; count tracks and boxes per sequence;
    where the sequences have gt, score them and the detector's recall at the chosen
    first-pass threshold on the tracked frames and on every 4th fit frame."""
    c = pipe.cfg
    frames = pipe.split.score
    run_dir = Path(trained["run"])
    out = pipe.work / f"tracks_{mode}"
    seqs = pipe.eval_seqs
    associator, params = link_choice(pipe, fitted, chosen)
    dense = c.is_dense                    # the other arms link with their decoders
    results = track_dataset(run_dir, pipe.data_root, out, c.device, frames=frames, render=c.render,
                            association_params=(params or None) if dense else None,
                            progress=False, sequences=seqs, weights=trained.get("weights"),
                            keep_detections=dense, associator=associator if dense else "byte",
                            fill_gaps=c.fill_gaps, smooth_seconds=c.smooth_seconds,
                            flip_test=c.flip_test, nms_iou=c.nms_iou, precision=pipe.precision_used)
    tracks = {s.name: read_mot(out / f"{s.name}.txt") for s in seqs}
    counts = {n: {"tracks": int(len(np.unique(t.id))), "boxes": int(len(t))} for n, t in tracks.items()}
    combined, per_seq = scoring.track_scores(seqs, tracks, frames, pipe.log, f"track_{mode}")
    thr = float(params.get("high_score_threshold", params.get(          # SORT / OC-SORT: their cut
        "score_threshold", DETECTOR_BYTE_DEFAULTS["high_score_threshold"])))
    recall = {"threshold": thr, "scored": None, "fit": None}
    if dense and combined is not None:
        recall["scored"] = scoring.recall_on(seqs, {n: r.detections for n, r in results.items()}, thr)
    if dense and scoring.with_gt(pipe.train_seqs):
        device = resolve_device(c.device)
        model, run_cfg = load_model(run_dir, device, weights=trained.get("weights"))
        recall["fit"] = scoring.fit_recall(model, run_cfg["input_size"], pipe.train_seqs, pipe.split.fit, thr,
                                           device, flip_test=c.flip_test, bf16=pipe.bf16, nms_iou=c.nms_iou)
    fps = [(r.frames, r.detector_seconds, r.association_seconds,
            r.wall_seconds or r.detector_seconds + r.association_seconds) for r in results.values()]
    n = sum(f for f, _, _, _ in fps)
    timing = {"frames": n, "detector_fps": n / max(sum(d for _, d, _, _ in fps), 1e-9),
              "association_fps": n / max(sum(a for _, _, a, _ in fps), 1e-9),
              "fps": n / max(sum(w for _, _, _, w in fps), 1e-9)}      # end to end, decoding included
    return {"combined": combined, "sequences": per_seq, "counts": counts, "timing": timing,
            "association": params, "associator": associator, "recall": recall, "fill_gaps": c.fill_gaps,
            "smooth_seconds": c.smooth_seconds, "flip_test": c.flip_test, "nms_iou": c.nms_iou,
            "precision": pipe.precision_used, "association_choice": c.association_choice}


def export_tracks(pipe, mode: str) -> dict:
    """The tracks of ``work/tracks_<mode>`` in each format of ``export``, labels only
    (:func:`~pstrack.formats.exporting.export_boxes`), into ``work/export_<mode>/<format>/``;
    returns format -> the files written."""
    written = {}
    for fmt in pipe.cfg.export:
        out = pipe.work / f"export_{mode}" / fmt
        result = export_boxes(fmt, pipe.data_root, out, tracks=pipe.work / f"tracks_{mode}",
                              split=pipe.cfg.split, images=False)
        written[fmt] = [str(f) for f in result["files"]]
        pipe.log(f"[export_{mode}] {fmt}: {len(result['files'])} file(s) in {out}")
    return written
