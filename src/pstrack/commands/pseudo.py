"""``pstrack pseudo``: point labels -> pseudo boxes with quality scores (TFP).

Flags only; the work is :func:`pstrack.pseudo.labelling.pseudo_label`. ``--method fixed
--size-from TFP_DIR`` writes the naive baseline's labels instead (the paper's Table 6): a
fixed-size box centred on every point, the size the median of the sequence's TFP pseudo
boxes in ``TFP_DIR`` (:func:`pstrack.pseudo.fixed.fixed_size_boxes`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools

from pstrack.config import resolve_config
from pstrack.data.shards import parse_shard, select_shard
from pstrack.errors import PstrackError
from pstrack.folder_kind import writing_folder
from pstrack.pseudo.labelling import PseudoConfig, pseudo_label
from pstrack.pseudo.segmenters import SEGMENTERS
from pstrack.pseudo.shards import merge_shards, sequence_work, shard_folder
from pstrack.commands import add_renamed


def add_arguments(p: argparse.ArgumentParser) -> None:
    adv = p.add_argument_group("advanced", "ablation switches and tuning knobs; the defaults are the paper's and the benchmarks'")
    p.add_argument("--data", help="dataset root (MOTChallenge layout, video files or image folders)")
    p.add_argument("--points", help="points folder (<sequence>.txt per sequence)")
    p.add_argument("--out", help="output folder for the pseudo-box files")
    p.add_argument("--method", choices=("tfp", "fixed"), default="tfp",
                   help="tfp (default) or fixed: the naive baseline, a box of the median TFP size "
                        "(--size-from) centred on every point, S_joint 1")
    p.add_argument("--size-from", dest="size_from", default=None,
                   help="--method fixed: the TFP pseudo-box folder whose median box (w, h px) is used")
    p.add_argument("--segmenter", choices=SEGMENTERS + ("auto",), default=None,
                   help="promptable segmenter (default auto: grabcut and, where LiteRT and its model "
                        "file are present, the pretrained blazepose, per sequence the one agreeing "
                        "better with the motion prior; grabcut: the offline one only)")
    p.add_argument("--segmenter-weights", dest="segmenter_weights", default=None,
                   help="blazepose: its model file pose_landmark_full.tflite (default: an installed "
                        "mediapipe's, or the one pstrack fetch-model blazepose wrote)")
    adv.add_argument("--segmenter-threads", dest="segmenter_threads", type=int, default=None,
                   help="blazepose: CPU threads (default 2)")
    p.add_argument("--checkpoint", help="weights file for sam / sam2 / sam3 (sam3.pt)")
    p.add_argument("--workers", type=int, default=None, help="processes (sequences are split across them)")
    adv.add_argument("--mode", choices=("offline", "causal"), default=None,
                   help="offline: Kalman smoother, two passes (default); causal: the paper's loop")
    adv.add_argument("--no-negatives", dest="negatives", action="store_const", const=False, default=None,
                   help="do not prompt with neighbours' points")
    adv.add_argument("--no-prior", dest="prior", action="store_const", const=False, default=None,
                   help="no Kalman motion prior")
    adv.add_argument("--tau-dist", type=float, default=None,
                     help="negatives: neighbours nearer than this (pixels; default: one person height, "
                          "the prompt's prior box or the segmenter's size at the click)")
    adv.add_argument("--motion-threshold", dest="motion_threshold", type=float, default=None,
                     help="GrabCut's motion cue: grey levels that count as moving (default: 22 times "
                          "the background's noise level)")
    adv.add_argument("--max-negatives", type=int, default=None, help="negatives: at most this many (0: all)")
    adv.add_argument("--motion", choices=("auto", "on", "off"), default=None, help="GrabCut's motion cue")
    adv.add_argument("--denoise", choices=("auto", "on", "off"), default=None,
                   help="smooth noisy clicks per track first (offline mode; auto: when the noise "
                        "estimated from the clicks is over 3 px)")
    add_renamed(adv, "--click-noise-px", "--click-noise", dest="click_noise_px", type=float, default=None,
                   help="the clicks' noise std in pixels (default: estimated from the clicks)")
    adv.add_argument("--scene-prior", dest="scene_prior", choices=("auto", "on", "off"), default=None,
                   help="box height against image row pooled across tracks (auto: where the fit holds)")
    adv.add_argument("--size-template", dest="size_template", default=None,
                   help="person-size template (.npz) fitted on other footage's pseudo boxes: box "
                        "sizes from it where the masks' heights do not follow the scene line")
    p.add_argument("--device", default=None, help="auto | cpu | cuda (sam / sam2)")
    p.add_argument("--config", help="YAML file with any of the config keys")
    p.add_argument("--overwrite", action="store_true",
                   help="redo the sequences made before from other settings or inputs (matching ones "
                        "are kept: they would come out the same)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--shard", default=None,
                   help="I/N (0 <= I < N) or auto (Slurm array / torchrun env): label only this "
                        "shard's sequences, into <out>/shards/I-of-N/")
    p.add_argument("--merge", action="store_true",
                   help="merge <out>/shards/*-of-N/ into <out> (the bytes of one unsharded run)")


def run_fixed(args: argparse.Namespace) -> int:
    """``--method fixed``: fixed-size boxes on the points (no frame read)."""
    from pstrack.pseudo.fixed import fixed_size_boxes

    if not (args.points and args.out and args.size_from):
        raise PstrackError("pstrack pseudo --method fixed needs --points, --size-from (TFP boxes) and --out")
    with writing_folder(args.out, "pseudo", inputs={"points": args.points, "size-from": args.size_from}):
        made = fixed_size_boxes(args.points, args.size_from, args.out)
    for name, m in made.items():
        print(f"{name}: {m['boxes']} fixed boxes of {m['w']:.1f} x {m['h']:.1f} px -> {args.out}/{name}.txt")
    return 0


def run(args: argparse.Namespace) -> int:
    if getattr(args, "method", "tfp") == "fixed":
        return run_fixed(args)
    overrides = {k: getattr(args, k, None) for k in
                 ("data", "points", "out", "segmenter", "segmenter_weights", "segmenter_threads", "checkpoint", "workers", "mode", "negatives",
                  "prior", "tau_dist", "max_negatives", "motion", "motion_threshold", "denoise", "click_noise_px", "scene_prior",
                  "size_template", "device")}
    cfg = resolve_config(PseudoConfig, args.config, overrides)
    shard = parse_shard(getattr(args, "shard", None))
    if getattr(args, "merge", False):
        if not cfg.out:
            raise PstrackError("pstrack pseudo --merge needs --out (the folder the shards wrote under)")
        if shard is not None:
            raise PstrackError("--merge merges every shard: drop --shard")
        written = merge_shards(cfg.out, overwrite=args.overwrite)
        print(f"pseudo boxes of {len(written)} sequence(s) merged into {cfg.out}")
        return 0
    select = None
    if shard is not None:
        if not cfg.out:
            raise PstrackError("pstrack pseudo needs --out")
        select = functools.partial(select_shard, shard=shard, weight=functools.partial(sequence_work, cfg))
        cfg = dataclasses.replace(cfg, out=str(shard_folder(cfg.out, shard)))
    inputs = {"points": cfg.points, "data": cfg.data}
    with writing_folder(cfg.out, "pseudo", lock=False, inputs=inputs, mark=False) if cfg.out else contextlib.nullcontext():
        written = pseudo_label(cfg, progress=not args.quiet, overwrite=args.overwrite, select=select)
    print(f"pseudo boxes of {len(written)} sequence(s) in {cfg.out}")
    return 0
