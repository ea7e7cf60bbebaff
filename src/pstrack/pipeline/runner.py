"""The pipeline run: :class:`Pipeline` (a :class:`~pstrack.pipeline.rundata.RunData` with
a step cache) records each step's settings and inputs, runs the steps of
:func:`~pstrack.pipeline.plan.build_plan` and gathers their results.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from pstrack.config import config_to_dict, save_config
from pstrack.data.splits import range_text
from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text
from pstrack.locks import folder_lock, refuse_input_as_output
from pstrack.pipeline import steps
from pstrack.pipeline.cache import StepCache
from pstrack.pipeline.config import PipelineConfig, pseudo_defaults
from pstrack.pipeline.plan import LINK_ONLY, build_plan, gather_results
from pstrack.pipeline.rundata import RunData

logger = logging.getLogger("pstrack.pipeline")

# config keys that never change a step's output
RUN_ONLY = ("work", "progress")
# left out of the record of a step recorded with all settings (a self-training round)
_NOT_IN_ALL = LINK_ONLY + ("export",)
_RUN_ONLY_NESTED = {"pseudo": ("workers",), "train": ("threads", "num_workers", "progress")}
DATA_STEP_KEYS = ("split", "train_sequences", "train_frames", "val_frames", "noise_sigma", "seed")


class Pipeline(RunData):
    """Runs the steps of a :class:`PipelineConfig` in ``cfg.work`` (see the package doc).

    Each step's marker ``work/steps/<step>.json`` holds its record: the config values the
    step depends on and digests of its inputs (the data's frames and gt files, your points,
    the records of the steps whose outputs it reads; :mod:`pstrack.pipeline.cache`). Before
    any step runs, every finished step's record is compared with the one this config would
    make: a difference stops the run with one line naming it, unless ``overwrite`` (the
    steps that differ, and those after them, are redone; matching work is kept)."""

    def __init__(self, cfg: PipelineConfig, log=None, overwrite: bool = False, on_step=None):
        super().__init__(cfg)
        self.log = log or logger.info          # progress lines: the "pstrack" logger by default
        self.overwrite = overwrite
        # on_step(name, seconds, skipped): called after each step of the run (a clock's hook)
        self.cache = StepCache(self.work / "steps", self.log, overwrite, outputs_root=self.work,
                               ignore=("config.yaml", "results.json"), on_step=on_step)

    @property
    def timings(self) -> dict[str, float]:
        """Seconds per step (as recorded for the skipped ones)."""
        return self.cache.timings

    # -- step bookkeeping ---------------------------------------------------------------
    def settings(self, keys=None) -> dict:
        """The settings a step's record holds: config values ``keys`` (``None``: all but
        :data:`RUN_ONLY` and the linking and export settings), the linking settings as they
        take effect here (:meth:`link_values`), the pseudo-labelling defaults where
        ``pseudo`` is among them; how a step runs (threads, workers) left out."""
        values = config_to_dict(self.cfg)
        if keys is None:
            settings = {k: v for k, v in values.items() if k not in RUN_ONLY + _NOT_IN_ALL}
        else:
            link = self.link_values()
            settings = {k: link[k] if k in link else values[k] for k in keys}
        if isinstance(settings.get("pseudo"), dict):
            settings["pseudo_defaults"] = pseudo_defaults(settings["pseudo"])
        for key, drop in _RUN_ONLY_NESTED.items():
            if isinstance(settings.get(key), dict):
                settings[key] = {k: v for k, v in settings[key].items() if k not in drop}
        return settings

    def step(self, name: str, fn, keys=None, after=None, data: bool = True):
        """Run ``fn()`` unless step ``name`` finished before from the same record: settings
        ``keys`` (:meth:`settings`), the records of the steps ``after`` (``None``: all
        before it) and, with ``data``, :meth:`data_digest`. Its JSON-able result is kept."""
        return self.cache.run(name, fn, lambda: self.cache.record(
            self.settings(keys), after, {"data": self.data_digest()} if data else None))

    def data_keys(self) -> tuple[str, ...]:
        """Config keys the training side depends on: :data:`DATA_STEP_KEYS`, plus
        ``eval_frames`` when the training frames are derived from it (no ``train_frames``
        and sequences that may be both trained and scored on)."""
        c = self.cfg
        disjoint = (c.train_sequences is not None and c.eval_sequences is not None
                    and not set(c.train_sequences) & set(c.eval_sequences))
        return DATA_STEP_KEYS + (() if disjoint or c.train_frames is not None else ("eval_frames",))

    def link_values(self) -> dict:
        """The :data:`LINK_ONLY` settings as they take effect (``precision`` as it resolved
        on this machine: ``bf16`` or ``fp32``)."""
        c = self.cfg
        return {"fill_gaps": c.fill_gaps, "smooth_seconds": c.smooth_seconds, "flip_test": c.flip_test,
                "nms_iou": c.nms_iou, "precision": self.precision_used,
                "association_choice": c.association_choice}

    def train_mode(self, mode: str, points_dir=None, pseudo: str = "pseudo", run_name: str | None = None):
        """:func:`pstrack.pipeline.steps.train_mode` of this run (``points_dir``: must be
        this run's, kept for callers that pass it)."""
        if points_dir is not None and Path(points_dir) != self.points_dir:
            raise PstrackError(f"train_mode: points {points_dir} are not this run's {self.points_dir}")
        return steps.train_mode(self, mode, pseudo, run_name)

    # -- the whole run ------------------------------------------------------------------
    def run(self) -> dict:
        """Run every step (skipping finished ones); return the results dict (also written
        to ``work/results.json``). The work folder may not be the data or points folder;
        one process at a time runs in it."""
        refuse_input_as_output(self.work, {"data": self.cfg.data, "points": self.cfg.points_dir}, "work folder")
        with folder_lock(self.work, "work folder"):
            self.cache.start_pass(checking=True)
            self._steps()                          # check every finished step first
            self.cache.start_pass(checking=False)
            save_config(self.cfg, self.work / "config.yaml")
            return self._steps()

    def _steps(self) -> dict:
        checking = self.cache.checking
        plan, notes = build_plan(self)
        done: dict = {}
        for i, s in enumerate(plan):
            if not checking and s.name != "synth" and (i == 0 or plan[i - 1].name == "synth"):
                self.log(f"[split] {self.split.describe()}")
                for note in notes:
                    self.log(note)
            done[s.name] = self.step(s.name, lambda s=s: s.run(self, done), s.keys, s.after, s.data)
        if checking:
            return {}
        results = gather_results(self, done, notes)
        split = self.split
        results["timings"] = dict(self.timings)
        results["split"] = {"fit": range_text(split.fit), "val": range_text(split.val),
                            "score": range_text(split.score), "default": split.default}
        atomic_write_text(self.work / "results.json", json.dumps(results, indent=1))
        return results
