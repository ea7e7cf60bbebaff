"""``pstrack synth``: write synthetic MOTChallenge sequences with ground truth.

The work is done by :func:`pstrack.data.synthetic.write_dataset` (config object) or
:func:`pstrack.data.synthetic.generate_dataset` (keyword arguments); see
:mod:`pstrack.data.synthetic` for the layout and the gt conventions.
"""

from __future__ import annotations

import argparse
import time

from pstrack.config import resolve_config
from pstrack.data.synthetic import SynthConfig, write_dataset
from pstrack.commands import add_renamed

# flag destination -> SynthConfig field
_FLAGS = {"seqs": "num_seqs", "frames": "num_frames", "objects": "num_objects", "seed": "seed",
          "width": "width", "height": "height", "fps": "fps", "min_size": "min_size",
          "max_size": "max_size", "noise": "noise_sigma", "quality": "jpeg_quality",
          "prefix": "prefix", "camera_pan": "camera_pan"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = SynthConfig()
    parser.add_argument("--out", required=True, help="dataset root to write (empty or absent)")
    parser.add_argument("--config", help="YAML file of SynthConfig keys (flags override it)")
    parser.add_argument("--seqs", type=int, help=f"number of sequences (default {d.num_seqs})")
    add_renamed(parser, "--length", "--frames", dest="frames", type=int,
                help=f"frames per sequence (default {d.num_frames})")
    parser.add_argument("--objects", type=int, help=f"figures per sequence (default {d.num_objects})")
    parser.add_argument("--seed", type=int, help=f"master seed (default {d.seed})")
    parser.add_argument("--width", type=int, help=f"frame width in pixels (default {d.width})")
    parser.add_argument("--height", type=int, help=f"frame height in pixels (default {d.height})")
    parser.add_argument("--fps", type=float, help=f"frame rate (default {d.fps:g})")
    parser.add_argument("--min-size", dest="min_size", type=float,
                        help=f"smallest figure height as a fraction of the frame height (default {d.min_size})")
    parser.add_argument("--max-size", dest="max_size", type=float,
                        help=f"largest figure height as a fraction of the frame height (default {d.max_size})")
    parser.add_argument("--noise", type=float,
                        help=f"sensor noise std in grey levels (default {d.noise_sigma})")
    parser.add_argument("--quality", type=int, help=f"JPEG quality 1-100 (default {d.jpeg_quality})")
    parser.add_argument("--prefix", help=f"sequence name prefix (default {d.prefix!r})")
    parser.add_argument("--camera-pan", dest="camera_pan", type=float,
                        help="camera sway amplitude in pixels, 0-6 (default 0: still cameras)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an earlier synthetic dataset in --out")


def run(args: argparse.Namespace) -> int:
    overrides = {field: getattr(args, flag) for flag, field in _FLAGS.items()}
    cfg = resolve_config(SynthConfig, args.config, overrides)
    start = time.perf_counter()
    dirs = write_dataset(cfg, args.out, overwrite=args.overwrite)
    print(f"wrote {len(dirs)} sequences x {cfg.num_frames} frames ({cfg.width}x{cfg.height}, "
          f"{cfg.num_objects} figures each) to {args.out} in {time.perf_counter() - start:.1f} s")
    return 0
