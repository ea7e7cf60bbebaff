"""``pstrack run --config YAML``: the whole pipeline from one config file, every step
resumable (rerun the same command after an interruption). On your own clicked footage
without gt (``data`` + ``points_dir``) it trains on the clicked frames, tracks every frame
of every sequence and exports the tracks (``export: [cvat-video, mot]``); nothing is scored.

Python: :func:`pstrack.pipeline.run_pipeline`.
"""

from __future__ import annotations

import argparse

from pstrack.config import resolve_config
from pstrack.pipeline import PipelineConfig, results_table, run_pipeline


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="redo the steps made before from other settings or inputs (a rerun that "
                        "differs is otherwise an error); matching steps are kept")
    p.add_argument("--config", required=True,
                   help="YAML file with PipelineConfig keys (work, data, train_frames, eval_frames, "
                        "points_dir, pseudo, train, modes, export, ...; see pstrack.pipeline.PipelineConfig)")
    p.add_argument("--work", default=None, help="output folder (overrides the config's 'work')")


def run(args: argparse.Namespace) -> int:
    cfg = resolve_config(PipelineConfig, args.config, {"work": args.work})
    results = run_pipeline(cfg, overwrite=args.overwrite)
    print(results_table(results))
    print(f"report: {results['report']}")
    return 0
