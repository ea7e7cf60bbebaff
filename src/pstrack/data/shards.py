"""Splitting a dataset's sequences across machines: ``--shard I/N``.

Shard ``I`` of ``N`` (``0 <= I < N``) gets a fixed subset of the sequences; the N subsets
are disjoint and cover every sequence. The split is by whole sequences, balanced by a
weight per sequence (greedy, heaviest first onto the lightest shard; ties by name), and
depends only on the sequence names and weights, so N processes on N machines that see the
same dataset agree on it without talking to each other.

Sequences are never cut into frame ranges: TFP's offline smoother and click denoising read
a whole track, and a tracker carries its state from frame to frame, so a cut sequence would
not give the boxes or tracks an unsharded run gives.

``--shard auto`` reads the shard from the environment: a Slurm job array
(``SLURM_ARRAY_TASK_ID`` minus ``SLURM_ARRAY_TASK_MIN``, of ``SLURM_ARRAY_TASK_COUNT``) or
``torchrun`` / ``mpirun`` ranks (``RANK`` of ``WORLD_SIZE``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable

from pstrack.errors import PstrackError


def parse_shard(text: str | None, env: dict | None = None) -> tuple[int, int] | None:
    """``"I/N"`` -> ``(I, N)`` with ``0 <= I < N``; ``"auto"`` from the environment (see the
    module docstring); ``None`` or ``""`` -> ``None`` (no sharding). Anything else raises
    :class:`PstrackError`."""
    if text is None or str(text).strip() == "":
        return None
    text = str(text).strip()
    if text == "auto":
        env = os.environ if env is None else env
        if "SLURM_ARRAY_TASK_ID" in env and "SLURM_ARRAY_TASK_COUNT" in env:
            index = int(env["SLURM_ARRAY_TASK_ID"]) - int(env.get("SLURM_ARRAY_TASK_MIN", 0))
            count = int(env["SLURM_ARRAY_TASK_COUNT"])
        elif "RANK" in env and "WORLD_SIZE" in env:
            index, count = int(env["RANK"]), int(env["WORLD_SIZE"])
        else:
            raise PstrackError("--shard auto needs SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT "
                               "(a Slurm job array) or RANK/WORLD_SIZE (torchrun) in the environment")
        text = f"{index}/{count}"
    try:
        a, b = text.split("/")
        index, count = int(a), int(b)
    except ValueError:
        raise PstrackError(f"--shard must be I/N (e.g. 0/4) or auto, not {text!r}") from None
    if count < 1 or not 0 <= index < count:
        raise PstrackError(f"--shard {text}: need N >= 1 and 0 <= I < N")
    return index, count


def assign_shards(weights: dict[str, float], count: int) -> dict[str, int]:
    """Shard index of each name: heaviest first, each onto the shard with the least weight
    so far (the lowest index on a tie); names of equal weight go in name order."""
    load = [0.0] * count
    out: dict[str, int] = {}
    for name in sorted(weights, key=lambda n: (-float(weights[n]), n)):
        k = min(range(count), key=lambda i: (load[i], i))
        out[name] = k
        load[k] += float(weights[name])
    return out


def select_shard(seqs: Iterable, shard: tuple[int, int] | None,
                 weight: Callable[[object], float] = lambda s: s.length) -> list:
    """The sequences (objects with ``.name``) of ``shard`` ``(I, N)``, in their given order;
    all of them when ``shard`` is ``None``. ``weight(seq)`` is the work a sequence stands
    for (default its length in frames)."""
    seqs = list(seqs)
    if shard is None:
        return seqs
    index, count = shard
    owner = assign_shards({s.name: weight(s) for s in seqs}, count)
    return [s for s in seqs if owner[s.name] == index]
