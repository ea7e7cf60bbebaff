"""What a tracks folder was made from, so that ``pstrack track`` into a folder holding tracks
resumes the same job and refuses another one (see :mod:`pstrack.fingerprint`).

``<out>/.pstrack-tracks.json`` holds the settings that shape the tracks and digests of the
inputs: the run's config and the weights tracked with, and every sequence's frames (list and
sizes). Shards of one job (``--shard I/N``) write the same record into one folder.
"""

from __future__ import annotations

from pathlib import Path

from pstrack.errors import PstrackError
from pstrack.fingerprint import check_record, digest, file_digest, frames_digest, read_record, write_record

RECORD_NAME = ".pstrack-tracks.json"
RESTART = "rerun with --overwrite to replace them, or choose another --out"


def weights_file(run: str | Path, weights: str | Path | None) -> Path:
    """The file ``pstrack track`` loads: ``weights``, else the run's ``model.pt``, else its
    ``checkpoint.pt`` (as :func:`pstrack.runs.load_model`)."""
    if weights:
        return Path(weights)
    run = Path(run)
    return run / "model.pt" if (run / "model.pt").is_file() else run / "checkpoint.pt"


def tracks_record(settings: dict, run: str | Path, weights: str | Path | None, data: str | Path,
                  split: str | None = None) -> dict:
    """The record of tracking the sequences of ``data`` (all of them, not one shard's) with
    the run ``run`` (``weights``: the file tracked with) and ``settings`` (JSON-able)."""
    from pstrack.data.sequence import find_sequences

    seqs = find_sequences(data, split=split)
    return {"settings": settings,
            "inputs": {"run config": file_digest(Path(run) / "config.yaml"),
                       "weights": file_digest(weights_file(run, weights)),
                       "frames": digest({s.name: frames_digest(s) for s in seqs})}}


def check_tracks_folder(out: str | Path, record: dict, overwrite: bool) -> bool:
    """Check ``out`` against the tracks ``record`` would make; returns whether the tracks
    there are another job's to be replaced (``overwrite``). A folder holding tracks without
    a record, or of another record, raises :class:`PstrackError` unless ``overwrite``; one
    without tracks takes the new record."""
    out = Path(out)
    found = read_record(out / RECORD_NAME)
    has_tracks = out.is_dir() and any(out.glob("*.txt"))
    if not has_tracks:
        return False                        # nothing here to keep or to lose
    if found is None:
        if not overwrite:
            raise PstrackError(f"this folder already holds tracks without a record of what made them; "
                               f"{RESTART}", out)
        return has_tracks
    if found != record and not overwrite:
        check_record(found, record, out / RECORD_NAME, "the tracks in this folder", RESTART)
    return found != record


def start_tracks_folder(out: str | Path, record: dict, replace: bool) -> None:
    """Before tracking into ``out``: with ``replace``, remove the other job's tracks (and
    their videos); write ``record``."""
    out = Path(out)
    if replace:
        for old in list(out.glob("*.txt")) + list(out.glob("*.mp4")):
            old.unlink()
    write_record(out / RECORD_NAME, record)
