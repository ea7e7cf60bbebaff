"""``pstrack track``: run a trained model over sequences and write MOT tracks.

A dense-detector run links its detections with BYTE, or with ``--associator sort|ocsort``
(SORT / OC-SORT from roboflow ``trackers``, the optional extra ``pip install -e
'.[trackers]'``); ``--association KEY=VALUE ...`` sets the associator's parameters (e.g.
``high_score_threshold=0.3`` for BYTE, ``score_threshold=0.3 min_iou=0.1`` for SORT). A MOTIP run (``pstrack train --arch
motip``) identifies them with its ID decoder, under the thresholds ``--det-thresh``,
``--newborn-thresh``, ``--id-thresh`` and ``--miss-tolerance`` (defaults: the run's config,
the paper's 0.3 / 0.6 / 0.2 / 30 frames). ``--fill-gaps N`` fills gaps of up to N frames
inside each track by linear interpolation (offline: it needs the box after the gap; default
20, ``--fill-gaps 0`` for the associator's frame-by-frame output). ``--flip-test`` runs
each frame through a dense detector twice, as it is and mirrored, and fuses the two outputs:
half the detector's frames per second, for a little more accuracy (docs/results.md).
``--precision auto`` (the default) runs a dense detector in bf16 on a CPU with bf16 units and
in float32 elsewhere; ``bf16`` / ``fp32`` force one.

A folder holding tracks of another run, other data or other settings is refused by name
(``--overwrite`` replaces them; :mod:`pstrack.track.record`); the same command again, or
another shard of the same job, writes beside them.

Python: :func:`pstrack.track.dataset.track_dataset`.
"""

from __future__ import annotations

import argparse

from pstrack.data.ranges import parse_frame_range
from pstrack.data.sequence import find_sequences
from pstrack.data.shards import parse_shard, select_shard
from pstrack.devices import INFERENCE_PRECISIONS, inference_bf16, resolve_device
from pstrack.errors import PstrackError
from pstrack.folder_kind import writing_folder
from pstrack.locks import refuse_input_as_output
from pstrack.model.decode import DEFAULT_NMS_IOU, check_nms_iou
from pstrack.runs import read_run_config, run_arch
from pstrack.track.dataset import ASSOCIATORS, MOTIP_THRESHOLDS, track_dataset
from pstrack.track.interpolate import DEFAULT_MAX_GAP
from pstrack.track.record import check_tracks_folder, start_tracks_folder, tracks_record
from pstrack.track.smoothing import DEFAULT_SMOOTH_SECONDS, check_smooth_seconds
from pstrack.commands import add_renamed


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_renamed(p, "--run", "--model", dest="model", required=True, metavar="RUN",
                help="training run folder (holds model.pt, config.yaml)")
    p.add_argument("--weights", default=None,
                   help="a state dict of the run's model to track with instead of RUN/model.pt (the last "
                        "epoch), e.g. RUN/val_best.pt, the checkpoint a pipeline chose on validation frames")
    p.add_argument("--data", required=True, help="dataset root, sequence folder, video file or image folder")
    p.add_argument("--out", required=True, help="folder for <sequence>.txt tracks (and .mp4 with --render)")
    p.add_argument("--render", action="store_true", help="also write an mp4 of boxes, ids and trails")
    p.add_argument("--precision", default="auto", choices=list(INFERENCE_PRECISIONS),
                   help="dense runs: the detector's arithmetic. auto (default): bf16 on a CPU with bf16 "
                        "units (AVX512-BF16 / AMX; about 1.6x the frames per second of float32 end to end; "
                        "most scores within 0.005 of float32's), float32 elsewhere; bf16 or fp32 force one (bf16: CPU only)")
    p.add_argument("--frames", default=None, help="only frames A-B (1-based, inclusive)")
    p.add_argument("--split", default=None, help="dataset split (e.g. val)")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--overwrite", action="store_true",
                   help="replace the tracks --out holds from another run, data or settings")
    p.add_argument("--shard", default=None,
                   help="I/N (0 <= I < N) or auto (Slurm array / torchrun env): track only this "
                        "shard's sequences (whole sequences, balanced by length) into --out")
    adv = p.add_argument_group("advanced", "ablation switches and tuning knobs; the defaults are the paper's and the benchmarks'")
    adv.add_argument("--embeddings", action="store_true",
                   help="dense runs: fuse the detector's identity embeddings into association "
                        "(re-find lost tracks; BYTE only)")
    p.add_argument("--associator", default="byte", choices=list(ASSOCIATORS),
                   help="dense runs: byte (pstrack's BYTE, default), sort or ocsort (roboflow "
                        "`trackers`, optional extra: pip install -e '.[trackers]')")
    adv.add_argument("--association", nargs="+", default=[], metavar="KEY=VALUE",
                   help="dense runs: the associator's parameters, e.g. high_score_threshold=0.3 "
                        "new_track_threshold=0.4 (byte) or score_threshold=0.3 min_iou=0.1 (sort, "
                        "ocsort); scores in [0, 1], IoU 0-1, buffers in frames at 30 fps")
    adv.add_argument("--fill-gaps", dest="fill_gaps", type=_frames_at_least_0, default=DEFAULT_MAX_GAP,
                   metavar="FRAMES",
                   help="fill gaps of at most FRAMES frames inside a track by linear interpolation between "
                        f"its boxes either side (an offline step over the finished tracks; default "
                        f"{DEFAULT_MAX_GAP}; 0 writes only what the associator output, frame by frame)")
    adv.add_argument("--smooth-seconds", dest="smooth_seconds", type=_smooth_seconds,
                   default=DEFAULT_SMOOTH_SECONDS, metavar="SECONDS",
                   help="then smooth each track's boxes over time: each box coordinate becomes the value of a "
                        "Gaussian-weighted local line fit through the track's boxes, standard deviation SECONDS "
                        "(an offline step after the gap filling; "
                        f"default {DEFAULT_SMOOTH_SECONDS:g}; 0: none)")
    p.add_argument("--flip-test", dest="flip_test", action="store_true",
                   help="dense runs: fuse each frame's detector outputs with those of its mirror image "
                        "(twice the detector's time)")
    adv.add_argument("--nms-iou", dest="nms_iou", type=_nms_iou, default=DEFAULT_NMS_IOU, metavar="IOU",
                   help="dense runs: drop a detection whose box overlaps a better-scoring one by more than "
                        f"this IoU (greedy box NMS after the heat-map peaks; default {DEFAULT_NMS_IOU:g}; "
                        "0: none)")
    g = p.add_argument_group("MOTIP runs (defaults: the run's config; the paper's 0.3 / 0.6 / 0.2 / 30)")
    g.add_argument("--det-thresh", dest="det_thresh", type=float,
                   help="keep detections scoring above this")
    g.add_argument("--newborn-thresh", dest="newborn_thresh", type=float,
                   help="a new track needs a detection scoring above this")
    g.add_argument("--id-thresh", dest="id_thresh", type=float,
                   help="least ID-decoder probability to continue a track")
    g.add_argument("--miss-tolerance", dest="miss_tolerance", type=int,
                   help="frames a track may go unseen before it ends")


def _frames_at_least_0(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of frames") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} frames: must be >= 0")
    return value


def _smooth_seconds(text: str) -> float:
    try:
        return check_smooth_seconds(float(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def _nms_iou(text: str) -> float:
    try:
        return check_nms_iou(float(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def parse_association(items: list[str]) -> dict:
    """``['min_iou=0.1', 'min_hits=2']`` -> ``{'min_iou': 0.1, 'min_hits': 2}`` (numbers,
    ``true``/``false``); a malformed item is a :class:`PstrackError`."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise PstrackError(f"--association {item!r}: expected KEY=VALUE")
        low = value.strip().lower()
        if low in ("true", "false"):
            out[key] = low == "true"
            continue
        try:
            out[key] = int(value) if low.lstrip("+-").isdigit() else float(value)
        except ValueError:
            raise PstrackError(f"--association {item!r}: {value!r} is not a number") from None
    return out


def run(args: argparse.Namespace) -> int:
    refuse_input_as_output(args.out, {"data": args.data, "model": args.model})
    frames = parse_frame_range(args.frames)
    thresholds = {k: getattr(args, k) for k in MOTIP_THRESHOLDS}
    shard = parse_shard(getattr(args, "shard", None))
    seqs = None if shard is None else select_shard(find_sequences(args.data, split=args.split), shard)
    if seqs == []:
        print(f"shard {shard[0]}/{shard[1]} has no sequence to track")
        return 0
    arch = run_arch(read_run_config(args.model))
    precision = args.precision                        # resolved once (a warning says it once)
    if arch == "dense":
        precision = "bf16" if inference_bf16(precision, resolve_device(args.device)) else "fp32"
    settings = {"frames": args.frames, "split": args.split, "precision": precision,
                "embeddings": args.embeddings, "motip_thresholds": thresholds,
                "association": parse_association(getattr(args, "association", [])),
                "associator": getattr(args, "associator", "byte"),
                "fill_gaps": getattr(args, "fill_gaps", DEFAULT_MAX_GAP),
                "smooth_seconds": getattr(args, "smooth_seconds", DEFAULT_SMOOTH_SECONDS),
                "flip_test": getattr(args, "flip_test", False),
                "nms_iou": getattr(args, "nms_iou", DEFAULT_NMS_IOU)}
    record = tracks_record(settings, args.model, getattr(args, "weights", None), args.data, args.split)
    with writing_folder(args.out, "tracks"):
        replace = check_tracks_folder(args.out, record, getattr(args, "overwrite", False))
        start_tracks_folder(args.out, record, replace)
        results = track_dataset(
            args.model, args.data, args.out, args.device, args.split, frames, args.render,
            use_embeddings=args.embeddings, motip_thresholds=thresholds, sequences=seqs, precision=precision,
            association_params=parse_association(getattr(args, "association", [])) or None,
            associator=getattr(args, "associator", "byte"),
            weights=getattr(args, "weights", None), fill_gaps=getattr(args, "fill_gaps", DEFAULT_MAX_GAP),
            smooth_seconds=getattr(args, "smooth_seconds", DEFAULT_SMOOTH_SECONDS),
            flip_test=getattr(args, "flip_test", False),
            nms_iou=getattr(args, "nms_iou", DEFAULT_NMS_IOU))
    association = "ID decoder" if arch == "motip" else "association"
    arithmetic = {"bf16": " (bf16)", "fp32": " (float32)"}.get(precision, "") if arch == "dense" else ""
    for name, r in results.items():
        speed = (f"detector{arithmetic} {r.detector_fps:.1f} fps, {association} {r.association_fps:.0f} fps, "
                 f"end-to-end {r.fps:.1f} fps")
        print(f"{name}: {r.frames} frames, {len(set(r.ids.tolist()))} tracks -> {args.out}/{name}.txt | {speed}")
    return 0
