"""What the test suite costs: its duration and its peak memory.

    .venv/bin/python bench/suite_cost.py                 # the whole suite, as CI runs it
    .venv/bin/python bench/suite_cost.py -- -m "not slow" tests/test_track.py

Runs ``python -m pytest -q --durations=N --memory-report [ARGS]`` in a child process and
prints, after pytest's own output: the wall time, the peak resident memory of the test
process (or of the largest process it started; ``getrusage`` of the children), the
machine's load average before and after (a timing taken while other jobs run is not this
machine's speed), and the tests that raised the peak most (``--memory-report``,
tests/conftest.py). Exit status: pytest's.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--durations", type=int, default=15, help="slowest tests pytest lists (default 15)")
    ap.add_argument("--top", type=int, default=10, help="tests listed by how much they raised the peak memory")
    ap.add_argument("pytest_args", nargs="*", help="after --: passed to pytest (e.g. -m 'not slow', a test file)")
    args = ap.parse_args(argv)
    cmd = [sys.executable, "-m", "pytest", "-q", f"--durations={args.durations}", "--memory-report",
           *args.pytest_args]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seconds = time.perf_counter() - t0
    load_after = os.getloadavg()
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    sys.stdout.write(proc.stdout)
    raised = _memory_raises(proc.stdout)
    print("\n== suite cost")
    print(f"command: {' '.join(cmd[1:])}")
    print(f"wall time: {seconds:.0f} s ({seconds / 60:.1f} min), exit status {proc.returncode}")
    print(f"peak resident memory: {peak_mb:.0f} MB (the largest process of the run)")
    print(f"load average (1 min) before / after: {load_before[0]:.1f} / {load_after[0]:.1f} "
          f"on {os.cpu_count()} CPUs")
    if raised:
        print("tests that raised the peak most (MB raised, new peak, test):")
        for gain, peak, who, test in sorted(raised, reverse=True)[:args.top]:
            print(f"  {gain:7.0f} {peak:7.0f}  {who:7s} {test}")
    return proc.returncode


def _memory_raises(output: str) -> list[tuple[float, float, str, str]]:
    """``(MB raised, new peak MB, process|child, test)`` from the ``--memory-report`` section."""
    section = output.split("peak memory raised by (MB)", 1)
    if len(section) < 2:
        return []
    last = {"process": 0.0, "child": 0.0}
    out = []
    for line in section[1].splitlines()[1:]:
        m = re.match(r"\s*(\d+)\s+(process|child)\s+(\S.*)$", line)
        if not m:
            if line.startswith("="):
                break
            continue
        peak, who, test = float(m.group(1)), m.group(2), m.group(3)
        out.append((peak - last[who], peak, who, test))
        last[who] = peak
    return out


if __name__ == "__main__":
    sys.exit(main())
