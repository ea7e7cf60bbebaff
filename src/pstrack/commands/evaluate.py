"""``pstrack eval``: score tracker output against gt (HOTA, CLEAR, Identity, OSPA).

Python: :func:`pstrack.eval.metrics.evaluate` (the work), :func:`run_eval` (evaluate, print
the table, write the JSON).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

from pstrack.config import config_to_dict, resolve_config
from pstrack.errors import PstrackError
from pstrack.eval.benchmarks import BENCHMARKS
from pstrack.eval.metrics import evaluate, format_table
from pstrack.eval.ospa import DEFAULT_CUTOFF, DEFAULT_ORDER
from pstrack.folder_kind import check_report_file, report_lock
from pstrack.fsutil import atomic_write_text
from pstrack.commands import add_renamed


@dataclass
class EvalConfig:
    """Settings of ``pstrack eval`` (defaults < ``--config`` YAML < flags)."""

    gt: str | None = None           # dataset root or one sequence folder (with gt/gt.txt)
    pred: str | None = None         # folder of <sequence name>.txt tracker files
    out: str | None = None          # JSON file to write (optional)
    split: str | None = None        # dataset split (e.g. train)
    seqmap: str | None = None       # seqmap file, or the name of one in <gt>/seqmaps/
    ospa_cutoff: float = DEFAULT_CUTOFF   # OSPA cutoff c (JRDB: 1)
    ospa_order: float = DEFAULT_ORDER     # OSPA order p (JRDB: 1)
    benchmark: str = "generic"      # whose preprocessing: generic|mot17|mot20|dancetrack|sportsmot|jrdb|...


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_renamed(p, "--data", "--gt", dest="gt", help="dataset root or one sequence folder (gt from gt/gt.txt)")
    add_renamed(p, "--tracks", "--pred", dest="pred",
                help="folder of <sequence name>.txt tracker output (MOT format)")
    add_renamed(p, "--json", "--out", dest="out", help="write the figures as JSON to this file")
    p.add_argument("--split", help="dataset split to score (e.g. train)")
    p.add_argument("--seqmap", help="seqmap file (or the name of one in <gt>/seqmaps/)")
    adv = p.add_argument_group("advanced", "ablation switches and tuning knobs; the defaults are the paper's and the benchmarks'")
    adv.add_argument("--ospa-cutoff", type=float, help=f"OSPA cutoff c (default {DEFAULT_CUTOFF})")
    adv.add_argument("--ospa-order", type=float, help=f"OSPA order p (default {DEFAULT_ORDER})")
    p.add_argument("--benchmark", choices=BENCHMARKS,
                   help="score as this benchmark's own toolkit does (default generic: gt rows with "
                        "conf 0 dropped, nothing else)")
    p.add_argument("--config", help="YAML file with any of the settings above")


def run_eval(cfg: EvalConfig) -> dict:
    """Evaluate as ``cfg`` says, print the table to stdout, write ``cfg.out`` (JSON)."""
    if not cfg.gt or not cfg.pred:
        raise PstrackError("both --data (the gt) and --tracks are needed")
    if not (0 < cfg.ospa_cutoff < float("inf")) or not (1 <= cfg.ospa_order < float("inf")):   # NaN too
        raise PstrackError(f"OSPA needs cutoff > 0 and order >= 1 (got c={cfg.ospa_cutoff}, "
                           f"p={cfg.ospa_order})")
    if cfg.out:
        check_report_file(cfg.out, {"gt": cfg.gt, "prediction": cfg.pred})
    result = evaluate(cfg.gt, cfg.pred, split=cfg.split, seqmap=cfg.seqmap,
                      ospa_cutoff=cfg.ospa_cutoff, ospa_order=cfg.ospa_order,
                      benchmark=cfg.benchmark)
    result["config"] = config_to_dict(cfg)
    print(format_table(result), end="")
    if cfg.out:
        with report_lock(cfg.out):
            atomic_write_text(Path(cfg.out), json.dumps(result, indent=2) + "\n")
        print(f"figures written to {cfg.out}")
    return result


def run(args: argparse.Namespace) -> int:
    overrides = {k: getattr(args, k) for k in ("gt", "pred", "out", "split", "seqmap",
                                               "ospa_cutoff", "ospa_order", "benchmark")}
    run_eval(resolve_config(EvalConfig, args.config, overrides))
    return 0
