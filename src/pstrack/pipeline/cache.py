"""A cache of finished steps in a folder: run a step unless the same step finished before
from the same settings and inputs.

Each finished step leaves a marker ``<folder>/<name>.json`` holding its JSON-able result,
its run time and its *record*: ``{"schema", "settings", "inputs"}`` (:mod:`pstrack.fingerprint`;
``inputs`` maps names to digests, e.g. the records of the steps whose outputs it reads).
A run makes two passes over its steps: a **check** pass (:attr:`StepCache.checking`) compares
every finished step's record with the one the current settings make and stops at the first
difference with one line naming it (unless ``overwrite``: then that step and the steps
reading it are redone); the **run** pass then skips the matching steps and runs the rest.

With ``outputs_root``, each marker also seals the files its step wrote there
(:mod:`pstrack.pipeline.outputs`): a finished step whose files were changed or removed since
is not skipped but refused with one line naming the file (``overwrite``: it is redone).

``SCHEMA`` numbers the layout of the records. A marker written under another schema (or
none: a marker from before records) matches nothing and stops the run with one line
saying so; ``--overwrite`` redoes it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable

from pstrack.errors import PstrackError
from pstrack.fingerprint import check_record, digest
from pstrack.fsutil import atomic_write_text
from pstrack.pipeline.outputs import first_changed, seal, snapshot, written

SCHEMA = 2          # 1: records without a schema field (older settings were left out when off)
RESTART = "rerun with --overwrite to redo what changed, or use a new work folder"


class StepCache:
    """The finished steps of ``folder`` (module doc). ``log``: one line per step event."""

    def __init__(self, folder: str | Path, log: Callable[[str], Any], overwrite: bool = False,
                 outputs_root: str | Path | None = None, ignore: tuple[str, ...] = (),
                 on_step: Callable[[str, float, bool], Any] | None = None):
        self.folder = Path(folder)
        self.log = log
        self.overwrite = overwrite
        # where the steps write (their files are sealed into their markers); top-level
        # entries named in ``ignore`` (and this cache's own folder) are no step's output
        self.root = Path(outputs_root) if outputs_root is not None else None
        self.ignore = frozenset(ignore) | ({self.folder.name} if self.root is not None else frozenset())
        self.on_step = on_step                      # (name, seconds, skipped) after each step of the run pass
        self.checking = False
        self.records: dict[str, dict] = {}          # this pass: step -> its record
        self.timings: dict[str, float] = {}         # step -> seconds (as recorded when skipped)

    def start_pass(self, checking: bool) -> None:
        """Begin the check pass (``True``) or the run pass."""
        self.checking, self.records = checking, {}

    def marker(self, name: str) -> Path:
        return self.folder / f"{name}.json"

    def record(self, settings: dict, after, extra_inputs: dict | None = None) -> dict:
        """A record: ``settings``, the digests of the records of the steps ``after`` seen in
        this pass (``None``: every step seen so far) and ``extra_inputs`` (name -> digest)."""
        deps = list(self.records) if after is None else [d for d in after if d in self.records]
        inputs = {f"step {d}": digest(self.records[d]) for d in deps}
        inputs.update(extra_inputs or {})
        return {"schema": SCHEMA, "settings": settings, "inputs": inputs}

    def run(self, name: str, fn: Callable[[], Any], make_record: Callable[[], dict]):
        """``fn()``'s result, or the stored one when step ``name`` finished before with the
        record ``make_record()`` makes. In the check pass nothing runs (``None``)."""
        marker = self.marker(name)
        info = json.loads(marker.read_text()) if marker.is_file() else None
        if info is None and self.checking:
            self.records[name] = {"pending": name}
            return None
        record = make_record()
        if info is not None:
            found = info.get("record")
            changed = self._changed_output(info) if found == record else None
            if found == record and changed is None:
                self.records[name] = record
                self.timings[name] = info.get("seconds", 0.0)
                if not self.checking:
                    self.log(f"[{name}] done before, skipped ({marker})")
                    if self.on_step:
                        self.on_step(name, self.timings[name], True)
                return info.get("result")
            if not self.overwrite:
                if changed is not None:
                    raise PstrackError(f"step {name}'s output {changed} is not the file the step wrote "
                                       f"(changed or removed since); {RESTART}", self.root / changed)
                self._refuse(name, found, record, marker)
        self.records[name] = record
        if self.checking:
            return None
        marker.unlink(missing_ok=True)
        self.log(f"[{name}] ...")
        before = snapshot(self.root, self.ignore) if self.root is not None else {}
        t0 = time.perf_counter()
        result = fn()
        seconds = time.perf_counter() - t0
        self.timings[name] = seconds
        info = {"seconds": seconds, "result": result, "record": record}
        if self.root is not None:
            changed_files, removed = written(before, snapshot(self.root, self.ignore))
            info["outputs"] = seal(self.root, changed_files)
            self._reseal_others(name, info["outputs"], removed)
        atomic_write_text(marker, json.dumps(info, indent=1))
        self.log(f"[{name}] finished in {seconds:.1f} s")
        if self.on_step:
            self.on_step(name, seconds, False)
        return result

    def _changed_output(self, info: dict) -> str | None:
        """The first file a finished step sealed that is no longer as it wrote it."""
        sealed = info.get("outputs")
        if self.root is None or not isinstance(sealed, dict):
            return None                         # a marker from before seals: nothing to check
        return first_changed(self.root, sealed)

    def _reseal_others(self, name: str, now: dict[str, str], removed: list[str]) -> None:
        """A step that rewrote or removed files sealed by an earlier step: their seals follow,
        so that they say how the run as a whole left each file."""
        for other in sorted(self.folder.glob("*.json")):
            if other.stem == name:
                continue
            try:
                info = json.loads(other.read_text())
            except (OSError, ValueError):
                continue
            sealed = info.get("outputs") if isinstance(info, dict) else None
            if not isinstance(sealed, dict) or not (set(sealed) & (set(now) | set(removed))):
                continue
            for k in list(sealed):
                if k in removed:
                    del sealed[k]
                elif k in now:
                    sealed[k] = now[k]
            atomic_write_text(other, json.dumps(info, indent=1))

    @staticmethod
    def _refuse(name: str, found, record: dict, marker: Path) -> None:
        if not isinstance(found, dict):
            raise PstrackError(f"step {name} was finished by an older pstrack (its marker holds no "
                               "record of its settings and inputs); rerun with --overwrite to "
                               "redo it, or use a new work folder", marker)
        schema = found.get("schema", 1)
        if schema != SCHEMA:
            raise PstrackError(f"step {name} was recorded by another pstrack (record schema {schema}, "
                               f"this one writes {SCHEMA}); rerun with --overwrite to redo it, or use "
                               "a new work folder", marker)
        check_record(found, record, marker, f"step {name}", RESTART)
