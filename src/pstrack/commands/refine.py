"""``pstrack refine``: one round of self-training's labels — the trained detector's box at
every labelled object fused with the pseudo box by their reliabilities.

Flags only; the work is :func:`pstrack.train.refine.refine` (see its module for the method).
Never reads a gt file.
"""

from __future__ import annotations

import argparse
import contextlib

from pstrack.config import resolve_config
from pstrack.folder_kind import writing_folder
from pstrack.train.refine import RefineConfig, refine


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", help="trained run folder (pstrack train output, dense arch)")
    p.add_argument("--data", help="dataset root")
    p.add_argument("--split", help="split of the dataset root (e.g. train)")
    p.add_argument("--points", help="points folder the pseudo boxes were made from")
    p.add_argument("--pseudo", help="pseudo-box folder to refine (TFP's or an earlier round's)")
    p.add_argument("--out", help="output folder for the refined pseudo boxes")
    p.add_argument("--device", default=None, help="auto | cpu | cuda")
    p.add_argument("--batch-size", dest="batch_size", type=int, default=None, help="frames per forward pass")
    p.add_argument("--no-flip", dest="flip", action="store_const", const=False, default=None,
                   help="confidence from the heat-map score instead of flip agreement")
    p.add_argument("--config", help="YAML file with any of the config keys")


def run(args: argparse.Namespace) -> int:
    overrides = {k: getattr(args, k, None) for k in
                 ("run", "data", "split", "points", "pseudo", "out", "device", "batch_size", "flip")}
    cfg = resolve_config(RefineConfig, args.config, overrides)
    with writing_folder(cfg.out, "pseudo") if cfg.out else contextlib.nullcontext():
        written = refine(cfg)
    print(f"refined pseudo boxes of {len(written)} sequence(s) in {cfg.out}")
    return 0
