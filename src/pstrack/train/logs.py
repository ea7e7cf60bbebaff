"""A training run's logs: ``losses.csv`` per step, ``epochs.csv`` per epoch, ``losses.png``."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from pstrack.fsutil import atomic_save, atomic_write_text

LOSS_KEYS = ("loss", "loss_cls", "loss_reg", "loss_id")



STEP_COLUMNS = ("epoch", "step", "lr") + LOSS_KEYS



def csv_text(header, rows) -> str:
    """CSV text of ``rows`` under ``header``; floats written exactly (``repr``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(v) if isinstance(v, float) else v for v in r])
    return buf.getvalue()



def write_step_log(run: Path, history: list[list]) -> None:
    """``losses.csv``: one row per optimizer step (floats written exactly)."""
    atomic_write_text(run / "losses.csv", csv_text(STEP_COLUMNS, history))



def write_epoch_log(run: Path, epochs: list[dict]) -> None:
    """``epochs.csv``: one row per epoch (means, throughput, hook metrics)."""
    keys: list[str] = []
    for e in epochs:
        keys += [k for k in e if k not in keys]
    atomic_write_text(run / "epochs.csv", csv_text(keys, [[e.get(k, "") for k in keys] for e in epochs]))



def plot_losses(run: Path, history: list[list], steps_per_epoch: int) -> None:
    """``losses.png``: per-step losses (thin) and their running means over fractional epochs."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not history:
        return
    arr = np.asarray([r[3:] for r in history], np.float64)
    x = np.arange(1, len(arr) + 1) / max(1, steps_per_epoch)
    fig = Figure(figsize=(7, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    win = max(1, min(50, len(arr) // 10))
    kernel = np.ones(win) / win
    for j, name in enumerate(LOSS_KEYS):
        line, = ax.plot(x, arr[:, j], lw=0.5, alpha=0.35)
        if len(arr) >= win:
            smooth = np.convolve(arr[:, j], kernel, mode="valid")
            ax.plot(x[win - 1:], smooth, lw=1.5, color=line.get_color(), label=name)
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(f"training losses ({run.name})")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    fig.tight_layout()
    atomic_save(run / "losses.png", lambda tmp: fig.savefig(tmp, format="png"))
