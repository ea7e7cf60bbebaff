"""The paper's Table 7 on PETS09-S2L1: the three tracking paradigms, each trained with box and
with point supervision under the same validation protocol (fit frames 1-317, choose on
318-397, score 398-795), side by side with the paper's figures (DanceTrack val).

Per seed N it runs, each resumable in ``--work`` (a finished part is kept):

1. tracking-by-detection: ``bench/pets.py --seeds N`` (the dense detector + BYTE; it also makes
   the seed's clicks and TFP pseudo boxes, ``<work>/dense/seedN/{points,pseudo}``);
2. query-based: ``bench/motip_tiny.py --pets-labels <work>/dense/seedN`` (the tiny MOTIP arm,
   ``--motip-steps`` steps a mode);
3. autoregressive: ``bench/armot_tiny.py --pets-labels <work>/dense/seedN`` (the tiny AR-MOT
   arm, ``--armot-minutes`` minutes of training a mode);

then prints HOTA / DetA / AssA / MOTA / IDF1 per arm and mode (mean and min-max over the
finished seeds), the point / box HOTA ratio per arm and the paper's Table 7 beside them.
``--dry-run`` prints the commands and runs nothing; ``--summary-only`` prints the table of
what has finished.

Usage::

    .venv/bin/python bench/paradigms.py --work WORK [--seeds 0,1] [--motip-steps 2500] \\
        [--armot-minutes 60] [--threads 1] [--dry-run | --summary-only]
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")
MODES = ("box", "points")
ARMS = ("BYTE (dense)", "MOTIP", "AR-MOT")
# ps-mot.tex, Table 7 (DanceTrack val), HOTA / DetA / AssA / MOTA / IDF1 in %, box then points
PAPER = {"BYTE (dense)": ((47.1, 70.5, 31.5, 88.2, 51.9), (42.9, 62.6, 29.5, 77.3, 47.9)),
         "MOTIP": ((62.2, 75.3, 51.5, 85.2, 64.8), (50.3, 65.3, 39.1, 66.2, 52.9)),
         "AR-MOT": ((42.4, 70.4, 25.9, 77.6, 38.5), (36.9, 76.4, 18.0, 84.5, 31.0))}
PROTOCOL = ("--fit", "1-317", "--val", "318-397", "--score", "398-795")


def commands(args) -> list[list[str]]:
    """The command lines of every seed (module doc), in the order they must run."""
    py, work, out = sys.executable, Path(args.work), []
    for seed in args.seeds:
        labels = work / "dense" / f"seed{seed}"
        common = ["--pets-labels", str(labels), "--pets-data", args.data, "--seed", str(seed),
                  "--threads", str(args.threads), "--modes", ",".join(MODES), *PROTOCOL]
        out.append([py, str(ROOT / "bench" / "pets.py"), "--data", args.data, "--work", str(work / "dense"),
                    "--seeds", str(seed), "--train-frames", "1-397", "--eval-frames", "398-795",
                    "--threads", str(args.threads)])
        out.append([py, str(ROOT / "bench" / "motip_tiny.py"), *common, "--steps", str(args.motip_steps),
                    "--work", str(work / "motip" / f"seed{seed}")])
        out.append([py, str(ROOT / "bench" / "armot_tiny.py"), *common, "--minutes", str(args.armot_minutes),
                    "--work", str(work / "armot" / f"seed{seed}")])
    return out


def read_rows(work: Path) -> dict[str, dict[str, list[dict]]]:
    """arm -> mode -> one dict of :data:`KEYS` per finished seed (fractions in [0, 1])."""
    rows: dict[str, dict[str, list[dict]]] = {arm: {m: [] for m in MODES} for arm in ARMS}
    for f in sorted((work / "dense").glob("seed*/pets.json")):
        for mode, s in json.loads(f.read_text())["scores"].items():
            if mode in MODES:
                rows["BYTE (dense)"][mode].append({k: float(s["combined"][k]) for k in KEYS})
    for arm, folder in (("MOTIP", "motip"), ("AR-MOT", "armot")):
        for mode in MODES:
            for f in sorted((work / folder).glob(f"seed*/result_{mode}.json")):
                row = json.loads(f.read_text())["row"]
                if all(k in row for k in KEYS):
                    rows[arm][mode].append({k: float(row[k]) for k in KEYS})
    return rows


def table(rows: dict[str, dict[str, list[dict]]]) -> str:
    """The Markdown table (module doc): ours as mean (min-max) over seeds in %, the paper's beside."""
    lines = ["| paradigm | labels | seeds | " + " | ".join(KEYS) + " | paper " + " / ".join(KEYS) + " |",
             "|---|---|---|" + "---|" * (len(KEYS) + 1)]
    ratios = []
    for arm in ARMS:
        hota = {}
        for i, mode in enumerate(MODES):
            got = rows[arm][mode]
            cells = []
            for k in KEYS:
                v = 100 * np.array([r[k] for r in got])
                cells.append(f"{v.mean():.1f} ({v.min():.1f}-{v.max():.1f})" if len(v) else "-")
            hota[mode] = 100 * np.mean([r["HOTA"] for r in got]) if got else None
            paper = " / ".join(f"{x:g}" for x in PAPER[arm][i])
            lines.append(f"| {arm} | {mode} | {len(got)} | " + " | ".join(cells) + f" | {paper} |")
        paper_ratio = PAPER[arm][1][0] / PAPER[arm][0][0]
        ours = f"{hota['points'] / hota['box']:.2f}" if hota["box"] and hota["points"] is not None else "-"
        ratios.append(f"{arm}: point / box HOTA {ours} (paper {paper_ratio:.2f})")
    return "\n".join(lines + [""] + ratios)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", required=True, help="output folder (dense/, motip/, armot/; resumable)")
    p.add_argument("--seeds", type=lambda t: [int(v) for v in t.split(",")], default=[0, 1])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "PETS09-S2L1"))
    p.add_argument("--motip-steps", type=int, default=2500, help="the MOTIP arm's training steps a mode")
    p.add_argument("--armot-minutes", type=float, default=60.0, help="the AR-MOT arm's training minutes a mode")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument("--summary-only", action="store_true", help="print the table of what has finished")
    args = p.parse_args(argv)
    if not args.summary_only:
        for cmd in commands(args):
            print(shlex.join(cmd), flush=True)
            if not args.dry_run and subprocess.run(cmd).returncode:
                print(f"paradigms.py: error: {Path(cmd[1]).name} failed", file=sys.stderr)
                return 1
        if args.dry_run:
            return 0
    print(table(read_rows(Path(args.work))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
