"""Pseudo-labelling across machines: ``pstrack pseudo --shard I/N`` and ``--merge``.

Shard ``I`` of ``N`` labels its share of the sequences (:mod:`pstrack.data.shards`,
weighted by the size of each sequence's points file) into its own folder,
``<out>/shards/<I>-of-<N>/``, with its own lock, config and fingerprints, so N processes
(a Slurm job array, torchrun ranks) never write the same folder. Each shard resumes on its
own like an unsharded run. :func:`merge_shards` then checks that the N shards ran from one
config and together hold every sequence with points, each file still the one its record
was sealed with (:func:`~pstrack.pseudo.labelling.check_output`), and copies their files into
``<out>/``: the merged folder holds the same bytes as one unsharded run with the same
settings (``<seq>.txt``, ``fingerprints/<seq>.json``, ``config.yaml``).
"""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

from pstrack.config import config_to_dict, resolve_config, save_config
from pstrack.data.sequence import find_sequences
from pstrack.data.shards import assign_shards
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_save
from pstrack.labels.points import points_path
from pstrack.labels.pseudo_boxes import pseudo_path
from pstrack.locks import folder_lock
from pstrack.fingerprint import read_record
from pstrack.pseudo.labelling import RECORDS, PseudoConfig, check_output, record_path

SHARDS = "shards"
_NAME = re.compile(r"^(\d+)-of-(\d+)$")
_MAY_DIFFER = ("out", "workers", "device")     # run-only keys shards may set their own way


def shard_folder(out: str | Path, shard: tuple[int, int]) -> Path:
    """``<out>/shards/<I>-of-<N>``: where shard ``(I, N)`` writes."""
    return Path(out) / SHARDS / f"{shard[0]}-of-{shard[1]}"


def sequence_work(cfg: PseudoConfig, seq) -> float:
    """The weight that balances shards: the size in bytes of the sequence's points file."""
    return float(points_path(cfg.points, seq.name).stat().st_size)


def _shards(out: Path) -> tuple[int, list[Path]]:
    base = out / SHARDS
    found = {}
    if base.is_dir():
        for p in base.iterdir():
            m = _NAME.match(p.name)
            if p.is_dir() and m:
                found[(int(m.group(1)), int(m.group(2)))] = p
    if not found:
        raise PstrackError(f"no shard folders ({SHARDS}/<I>-of-<N>/) to merge; run pstrack pseudo "
                           "--shard I/N first", out)
    counts = sorted({n for _, n in found})
    if len(counts) > 1:
        raise PstrackError(f"shard folders of several shard counts ({', '.join(map(str, counts))}) "
                           "are here; keep one set", out / SHARDS)
    n = counts[0]
    missing = [i for i in range(n) if (i, n) not in found]
    if missing:
        raise PstrackError(f"shard(s) {', '.join(f'{i}/{n}' for i in missing)} never ran "
                           f"(no {SHARDS}/<I>-of-{n}/)", out / SHARDS)
    return n, [found[(i, n)] for i in range(n)]


def merge_shards(out: str | Path, overwrite: bool = False) -> dict[str, Path]:
    """Merge ``<out>/shards/*-of-N/`` into ``<out>`` (see the module docstring); returns
    ``{sequence: pseudo-box file}``. Raises :class:`PstrackError` when a shard is missing
    or unfinished, when shards ran from different settings, or when ``out`` already holds a
    file that differs from the shard's (``overwrite`` replaces it)."""
    out = Path(out)
    n, folders = _shards(out)
    cfgs = []
    for folder in folders:
        if not (folder / "config.yaml").is_file():
            raise PstrackError(f"shard {folder.name} has no config.yaml: it never started", folder)
        cfgs.append(resolve_config(PseudoConfig, folder / "config.yaml"))
    first = {k: v for k, v in config_to_dict(cfgs[0]).items() if k not in _MAY_DIFFER}
    for folder, c in zip(folders[1:], cfgs[1:]):
        other = {k: v for k, v in config_to_dict(c).items() if k not in _MAY_DIFFER}
        diff = sorted(k for k in first if first[k] != other.get(k))
        if diff:
            raise PstrackError(f"shard {folder.name} ran with other settings than {folders[0].name} "
                               f"({', '.join(diff)})", folder / "config.yaml")
    cfg = dataclasses.replace(cfgs[0], out=str(out))
    seqs = [s for s in find_sequences(cfg.data) if points_path(cfg.points, s.name).is_file()]
    owner = assign_shards({s.name: sequence_work(cfg, s) for s in seqs}, n)
    pairs = []
    for s in seqs:
        src = shard_folder(out, (owner[s.name], n))
        files = (pseudo_path(src, s.name), record_path(src, s.name))
        if not all(f.is_file() for f in files) or not check_output(src, s.name, read_record(files[1])):
            raise PstrackError(f"shard {owner[s.name]}/{n} has no pseudo boxes for '{s.name}' yet: "
                               f"run (or finish) pstrack pseudo --shard {owner[s.name]}/{n}", src)
        pairs += [(files[0], pseudo_path(out, s.name)), (files[1], record_path(out, s.name))]
    with folder_lock(out):
        for src, dst in pairs:
            if dst.is_file() and not overwrite and dst.read_bytes() != src.read_bytes():
                raise PstrackError(f"{dst.name} is already here and differs from shard "
                                   f"{src.parent.name if src.parent.name != RECORDS else src.parent.parent.name}'s; "
                                   "remove it or merge with --overwrite", dst)
        for src, dst in pairs:
            atomic_save(dst, lambda tmp, src=src: shutil.copyfile(src, tmp))
        save_config(cfg, out / "config.yaml")
    return {s.name: pseudo_path(out, s.name) for s in sorted(seqs, key=lambda s: s.name)}
