"""``pstrack propagate``: fill the frames between keyframe points (issue 8).

Reads ``<points>/<seq>.txt`` (the clicks of every K-th frame, e.g. from
``pstrack points --every K``), writes ``<out>/<seq>.txt`` with every frame of each track's
keyframe span filled (5th column: the propagated point's confidence) and ``<out>/config.yaml``.

Python: :func:`pstrack.labels.propagate.propagate_dataset` (keyword arguments),
:func:`pstrack.labels.propagate.run_propagate` (a config object),
:func:`pstrack.labels.propagate.propagate_points` (one sequence in memory).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses

from pstrack.config import resolve_config
from pstrack.folder_kind import writing_folder
from pstrack.labels.propagate import METHODS, PropagateConfig, run_propagate
from pstrack.locks import refuse_input_as_output
from pstrack.motion.fill import FlowParams

_FLOW_FLAGS = {"flow_radius": "radius", "flow_grid": "grid", "flow_fb_max": "fb_max",
               "flow_end_max": "end_max"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    d, f = PropagateConfig(), FlowParams()
    p.add_argument("--data", help="dataset root or one sequence folder (the frames)")
    p.add_argument("--points", help="folder of keyframe <sequence>.txt point files")
    p.add_argument("--out", help="folder to write the filled <sequence>.txt point files to")
    p.add_argument("--split", help="dataset split to use (e.g. train)")
    p.add_argument("--method", choices=METHODS,
                   help=f"linear interpolation, Kalman (RTS) smoother, or LK optical flow (default {d.method})")
    p.add_argument("--every", type=int,
                   help="expected keyframe spacing K: only checked (keyframes are the frames present)")
    p.add_argument("--max-gap", dest="max_gap", type=int,
                   help="longest gap between two keyframes of a track that is filled, frames (default 3*K)")
    adv = p.add_argument_group("advanced", "ablation switches and tuning knobs; the defaults are the paper's and the benchmarks'")
    adv.add_argument("--tau", type=float,
                   help=f"confidence decay: conf = exp(-d / tau), d frames to the keyframe (default {d.tau:g})")
    adv.add_argument("--flow-radius", dest="flow_radius", type=float,
                   help=f"flow: half side of the tracked grid around a point, pixels (default {f.radius:g})")
    adv.add_argument("--flow-grid", dest="flow_grid", type=int,
                   help=f"flow: grid points per side (default {f.grid})")
    adv.add_argument("--flow-fb-max", dest="flow_fb_max", type=float,
                   help=f"flow: largest forward-backward error of a tracked grid point, pixels (default {f.fb_max:g})")
    adv.add_argument("--flow-end-max", dest="flow_end_max", type=float,
                   help=f"flow: a track missing the other keyframe's click by more is not used, pixels "
                        f"(default {f.end_max:g})")
    p.add_argument("--config", help="YAML file of PropagateConfig keys (flags override it)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace points files already in --out that hold other points (without it, such a "
                        "file is refused, never replaced)")


def run(args: argparse.Namespace) -> int:
    overrides = {k: getattr(args, k) for k in ("data", "points", "out", "split", "method", "every",
                                               "max_gap", "tau")}
    cfg = resolve_config(PropagateConfig, args.config, overrides)
    if cfg.out:
        refuse_input_as_output(cfg.out, {"points": cfg.points, "data": cfg.data})
    flow = {v: getattr(args, k) for k, v in _FLOW_FLAGS.items() if getattr(args, k) is not None}
    if flow:
        cfg.flow = dataclasses.replace(cfg.flow, **flow)
    with writing_folder(cfg.out, "points") if cfg.out else contextlib.nullcontext():
        result = run_propagate(cfg, args.overwrite)
    for name, r in result["sequences"].items():
        print(f"{name}: {r['keyframes']} keyframe points -> {r['points']} points "
              f"({cfg.method}, K={r['every']}, max gap {r['max_gap']}) -> {cfg.out}/{name}.txt")
    return 0
