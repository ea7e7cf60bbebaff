"""A training run's checkpoint: what is saved after every epoch and how a run resumes exactly."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch

from pstrack.errors import PstrackError, warn
from pstrack.fsutil import atomic_save


def rng_state() -> dict:
    """This process's torch, numpy, python (and CUDA) random states, as plain tensors / ints."""
    np_state = np.random.get_state()
    state = {"torch": torch.get_rng_state(),
             "numpy_keys": torch.from_numpy(np_state[1].astype(np.int64)),
             "numpy_pos": int(np_state[2]),
             "python": random.getstate()[1]}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state()
    return state



def set_rng_state(state: dict) -> None:
    """Restore the random states :func:`rng_state` gave."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(("MT19937", state["numpy_keys"].numpy().astype(np.uint32), state["numpy_pos"], 0, 0.0))
    random.setstate((3, tuple(state["python"]), None))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])



def check_compatible(saved: dict, now: dict) -> None:
    """Refuse to resume a run whose saved config differs from ``now`` in what shapes the run."""
    keys = ("arch", "labels", "input_size", "model", "train_frames", "batch_size")
    saved = {"arch": "dense", **saved}               # runs from before the arch setting
    diff = [k for k in keys if saved.get(k) != now.get(k)]
    if diff:
        raise PstrackError(f"cannot resume: the run was made with other settings for "
                           f"{', '.join(diff)} (use another --out for a new run)")



def save_torch(path: Path, obj) -> None:
    """``torch.save(obj)`` to ``path`` atomically, through a file object so that the
    archive's inner name is fixed: the same tensors give the same bytes in every run
    (given a path, torch names the archive after the random temporary file)."""
    def write(tmp):
        with open(tmp, "wb") as fh:
            torch.save(obj, fh)
    atomic_save(path, write)


def save_checkpoint(path: Path, state: dict) -> None:
    """Write ``state`` to ``path`` atomically (:func:`save_torch`)."""
    save_torch(path, state)



def load_checkpoint(path: Path) -> dict:
    """The state dict saved at ``path``; a file that is not a whole checkpoint (cut off,
    overwritten, another kind of file) raises :class:`PstrackError` naming it."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 -- torch raises many kinds for a bad file
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PstrackError(f"corrupt checkpoint ({type(exc).__name__}: {reason[:120]}); rerun with "
                           "--overwrite to train again, or choose another --out", path) from None
    keys = ("epoch", "config", "model", "optimizer", "scheduler", "scaler", "rng", "history")
    if not isinstance(state, dict) or any(k not in state for k in keys):
        raise PstrackError("corrupt checkpoint (not a pstrack training checkpoint); rerun with "
                           "--overwrite to train again, or choose another --out", path)
    return state


def restore_checkpoint(path: Path, cfg_dict: dict, model, optimizer, scheduler, scaler, rank: int,
                       world: int, seed: int, ema=None, record: str | None = None
                       ) -> tuple[int, list[list], list[dict]]:
    """Load ``path`` into the model, optimizer, scheduler, grad scaler and, if given, the
    weight average ``ema`` (refusing a run made with other settings) and restore this
    process's random states. ``record``: the digest of the run's fingerprint record; a
    checkpoint sealed with another one (written by another run, then copied here) is
    refused. Returns the epochs done, the per-step loss history and the per-epoch records."""
    state = load_checkpoint(path)
    check_compatible(state["config"], cfg_dict)
    sealed = state.get("record")
    if record is not None and sealed is not None and sealed != record:
        raise PstrackError("this checkpoint was written by another run than the one this folder's "
                           "fingerprint.json describes (other inputs or settings); rerun with "
                           "--overwrite to train again, or choose another --out", path)
    model.load_state_dict(state["model"])
    if ema is not None:
        if "ema" not in state:
            raise PstrackError("cannot resume with ema: the run was made without it", path)
        ema.load_state_dict(state["ema"])
    optimizer.load_state_dict(state["optimizer"])
    scheduler.load_state_dict(state["scheduler"])
    scaler.load_state_dict(state["scaler"])
    rng = state["rng"]
    if len(rng) == world:
        set_rng_state(rng[rank])
    else:
        warn(f"resuming with {world} processes, the run had {len(rng)}: random streams restart")
        torch.manual_seed(seed + state["epoch"] * 1000 + rank)
    history = [[int(r[0]), int(r[1])] + r[2:] for r in state["history"].tolist()]
    return int(state["epoch"]), history, list(state.get("epochs", []))
