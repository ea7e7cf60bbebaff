"""The whole PS-Track pipeline, step by step, each step resumable.

points -> TFP pseudo boxes -> train (points mode) -> track -> eval, and the same with box
supervision (train on gt boxes) for the reference row. ``pstrack demo`` runs it on a
freshly generated synthetic dataset; ``pstrack run --config YAML`` on any data.

Every step writes into ``work/<step>`` and a marker ``work/steps/<step>.json`` when it
has finished; a rerun skips finished steps (the TFP and training steps also resume
within themselves). Ground truth is read only to synthesise the points, to train the
box-supervised reference and to score.

Protocol (:mod:`pstrack.data.splits`): the training frames are split into **fit** frames
(the detector trains on them) and **validation** frames (their last 20 % unless
``val_frames`` says otherwise); the scored frames must not overlap the training frames of
the same sequence (refused with an error), and a run with no range gets the default
half split. Every choice is made on the validation frames: the checkpoint (validation
HOTA every ``val_every`` epochs, the best kept) and BYTE's score thresholds (a sweep over
:func:`pstrack.eval.validation.threshold_grid`, saved in ``work/steps/train_<mode>.json``
every validation is a line of ``run_<mode>/validation.jsonl``). The validation reference of a label mode is its own
labels: gt boxes for the box-supervised run, the TFP pseudo boxes (made from the
points) for the point-supervised run, which so never sees a gt box. **The scored model
is the one fitted on the fit frames** unless ``refit``: then, with every choice fixed
(settings, seed, the chosen epoch and thresholds), the detector is trained again on fit +
validation frames (``run_<mode>_refit/``) and its weights at the chosen epoch are scored.
With ``associators`` other than BYTE alone, the association method is chosen too: after
training, the chosen checkpoint's detections on the validation frames are linked by each
listed method over its own threshold grid
(:func:`pstrack.eval.validation.association_grid`), and the best (validation HOTA; ties:
the first listed) links the scored frames (``work/steps/associate_<mode>.json``).
The scored frames are read only by the ``track_<mode>`` steps, after every choice is fixed.
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from pstrack.config import config_to_dict, resolve_config, save_config
from pstrack.data.groundtruth import read_gt
from pstrack.data.motio import read_mot
from pstrack.data.sequence import find_sequences
from pstrack.data.splits import parse_range, range_text, resolve_split
from pstrack.data.synthetic import SynthConfig, generate_dataset
from pstrack.devices import inference_bf16, resolve_device
from pstrack.errors import PstrackError, PstrackWarning
from pstrack.eval.metrics import combine_scores, score_sequence, summarise
from pstrack.eval.pseudo_quality import pseudo_quality
from pstrack.eval.pseudo_quality import summarise as summarise_pseudo
from pstrack.eval.validation import (
    CHOICE_RULES,
    choose_associator,
    choose_in_sweep,
    detect_frames_of,
    detection_recall,
    validate,
    validation_labels,
)
from pstrack.fingerprint import check_record, digest, file_digest, frames_digest
from pstrack.fsutil import atomic_save, atomic_write_text
from pstrack.labels.points import (
    annotation_cost,
    points_path,
    synthesize_points,
    write_points,
)
from pstrack.labels.pseudo_boxes import read_pseudo
from pstrack.locks import folder_lock, refuse_input_as_output
from pstrack.model.decode import DEFAULT_NMS_IOU, check_nms_iou
from pstrack.pseudo.labelling import PseudoConfig, pseudo_label
from pstrack.pseudo.show import show_pseudo
from pstrack.runs import load_model
from pstrack.track.byte import ByteTracker
from pstrack.track.dataset import DETECTOR_BYTE_DEFAULTS, track_dataset
from pstrack.track.interpolate import DEFAULT_MAX_GAP
from pstrack.track.smoothing import DEFAULT_SMOOTH_SECONDS, check_smooth_seconds
from pstrack.train.config import TrainConfig, load_train_config
from pstrack.train.loop import train
from pstrack.train.refine import RefineConfig, refine
from pstrack.viz.report import write_report

logger = logging.getLogger(__name__)

METRIC_KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")


@dataclass
class PipelineConfig:
    """Settings of one pipeline run.

    Data: ``data`` (dataset root; ``None`` = generate a synthetic one with ``synth``
    settings), ``split``; ``train_sequences`` / ``eval_sequences`` (names; ``None`` = all
    sequences for each), ``train_frames`` / ``eval_frames`` (``'FIRST-LAST'``, 1-based
    inclusive, or ``None``: the default split, see :mod:`pstrack.data.splits`),
    ``val_frames`` (carved from the training frames; ``None``: their last 20 %),
    ``val_every`` (epochs between validations for the checkpoint choice; 0: only the last).
    Labels: ``points_dir`` (your own clicks; ``None`` = synthesise from gt centres with
    ``noise_sigma`` pixels of noise, ``seed``).
    Steps: ``pseudo`` (TFP settings), ``train`` (:class:`~pstrack.train.config.TrainConfig`
    fields shared by both label modes), ``modes`` (which label modes to train: ``points``,
    ``box``), ``association`` (BYTE parameters, fixed by hand instead of chosen),
    ``associators`` (dense runs: the association methods validation chooses among, of
    ``byte``, ``sort``, ``ocsort``; the last two need the ``trackers`` extra; default BYTE
    alone), ``render`` (mp4 of the eval tracks).
    Self-training: ``rounds`` (points mode: after the first training on TFP's boxes, this
    many rounds of ``refine`` -> ``pseudo_round<N>/`` and training again from scratch ->
    ``run_points_round<N>/``; the last run is the one tracked), ``refine``
    (:class:`~pstrack.train.refine.RefineConfig` settings).
    ``refit``: score a detector trained again on fit + validation frames with the choices
    made on validation (module doc) instead of the one fitted on the fit frames.
    ``fill_gaps``: fill gaps of at most this many frames inside each track by linear
    interpolation (:mod:`pstrack.track.interpolate`; offline; default
    :data:`~pstrack.track.interpolate.DEFAULT_MAX_GAP`) in the tracks scored and in the
    validation that chooses the association method (the checkpoint is chosen without it);
    0: none. ``smooth_seconds``: then smooth each track's boxes over time by a Gaussian-weighted
    local linear fit of this standard deviation in seconds (:mod:`pstrack.track.smoothing`; offline; default
    :data:`~pstrack.track.smoothing.DEFAULT_SMOOTH_SECONDS`; 0: none), in the same places as
    the gap filling. ``flip_test``: the dense detector's outputs fused with those of the mirror image
    (:class:`~pstrack.model.inference.DenseInference`; twice the network time) in the same
    places: the association choice, the scored tracks and their recall figures (default off).
    ``nms_iou``: a greedy box NMS after the dense detector's peaks, dropping a detection that
    overlaps a better-scoring one by more than this IoU (0: none;
    :func:`~pstrack.model.decode.suppress_overlaps`), in the same places.
    ``precision``: the dense detector's arithmetic in those places (``auto``: bf16 on a CPU
    with bf16 units, float32 elsewhere; ``bf16``, ``fp32``;
    :func:`~pstrack.devices.inference_bf16`); the checkpoint is chosen in float32.
    ``association_choice``: how the validation sweep's settings become the association's
    (:data:`~pstrack.eval.validation.CHOICE_RULES`): ``smoothed`` (the default) takes the
    best mean HOTA of a setting and its neighbours one step along the score cut
    (:func:`~pstrack.eval.validation.smoothed_hota`), ``argmax`` the setting of best
    validation HOTA; BYTE alone re-chooses from the chosen epoch's saved sweep.
    """

    work: str = "pstrack-demo"
    data: str | None = None
    split: str | None = None
    synth: dict = field(default_factory=dict)
    train_sequences: list[str] | None = None
    eval_sequences: list[str] | None = None
    train_frames: str | None = None
    eval_frames: str | None = None
    val_frames: str | None = None
    val_every: int = 5
    points_dir: str | None = None
    noise_sigma: float = 0.0
    seed: int = 0
    pseudo: dict = field(default_factory=dict)
    train: dict = field(default_factory=dict)
    modes: list[str] = field(default_factory=lambda: ["points", "box"])
    association: dict = field(default_factory=dict)
    associators: list[str] = field(default_factory=lambda: ["byte"])
    rounds: int = 0
    refine: dict = field(default_factory=dict)
    refit: bool = False
    fill_gaps: int = DEFAULT_MAX_GAP
    smooth_seconds: float = DEFAULT_SMOOTH_SECONDS
    flip_test: bool = False
    nms_iou: float = DEFAULT_NMS_IOU
    precision: str = "auto"
    association_choice: str = "smoothed"
    render: bool = True
    device: str = "auto"
    progress: bool = True

    # config loading checks these mappings key by key (pstrack.config.check_fields)
    _nested_fields = staticmethod(lambda values: {
        "pseudo": PseudoConfig, "train": TrainConfig, "synth": SynthConfig, "association": ByteTracker,
        "refine": RefineConfig})

    def __post_init__(self):
        bad = [m for m in self.modes if m not in ("points", "box")]
        if bad or not self.modes:
            raise PstrackError(f"modes must be a non-empty list of 'points' and 'box', got {self.modes}")
        if not isinstance(self.rounds, int) or self.rounds < 0:
            raise PstrackError(f"rounds must be an integer >= 0, got {self.rounds!r}")
        if not isinstance(self.val_every, int) or self.val_every < 0:
            raise PstrackError(f"val_every must be an integer >= 0, got {self.val_every!r}")
        if isinstance(self.fill_gaps, bool) or not isinstance(self.fill_gaps, int) or self.fill_gaps < 0:
            raise PstrackError(f"fill_gaps must be a whole number of frames >= 0, got {self.fill_gaps!r}")
        try:
            check_smooth_seconds(self.smooth_seconds)
        except ValueError as exc:
            raise PstrackError(f"smooth_seconds: {exc}") from None
        if not isinstance(self.flip_test, bool):
            raise PstrackError(f"flip_test must be true or false, got {self.flip_test!r}")
        if self.flip_test and self.train.get("arch", "dense") != "dense":
            raise PstrackError("flip_test is for the dense detector (a MOTIP or AR-MOT run decodes queries)")
        try:
            check_nms_iou(self.nms_iou)
        except ValueError as exc:
            raise PstrackError(f"nms_iou: {exc}") from None
        if self.nms_iou and self.train.get("arch", "dense") != "dense":
            raise PstrackError("nms_iou is for the dense detector (a MOTIP or AR-MOT run decodes queries)")
        inference_bf16(self.precision, "cpu")            # a bad value fails here, before any work
        if self.precision == "bf16" and self.train.get("arch", "dense") != "dense":
            raise PstrackError("precision bf16 is for the dense detector (MOTIP and AR-MOT runs use AMP on CUDA)")
        if self.association_choice not in CHOICE_RULES:
            raise PstrackError(f"association_choice must be one of {', '.join(CHOICE_RULES)}, "
                               f"got {self.association_choice!r}")
        for name in ("train_frames", "eval_frames", "val_frames"):
            parse_range(getattr(self, name))          # bad text fails here, before any work
        names = list(self.associators or [])
        if not names or len(set(names)) != len(names) or set(names) - {"byte", "sort", "ocsort"}:
            raise PstrackError("associators must be a non-empty list of distinct names among byte, "
                               f"sort, ocsort, got {self.associators!r}")
        if self.association and names != ["byte"]:
            raise PstrackError("association fixes BYTE's parameters by hand; with associators to choose "
                               "from, validation chooses the method and its parameters: set one of the two")

    @property
    def chooses_associator(self) -> bool:
        """Whether validation chooses the association method (more than one candidate, or
        one other than BYTE)."""
        return list(self.associators) != ["byte"]


# config keys that never change a step's output
RUN_ONLY = ("work", "progress")
# settings only the steps that link tracks read (they name them in their keys); a step recorded
# with all settings (a self-training round) does not depend on them
_LINK_ONLY = ("fill_gaps", "smooth_seconds", "flip_test", "nms_iou", "precision", "association_choice")
_RUN_ONLY_NESTED = {"pseudo": ("workers",), "train": ("threads", "num_workers", "progress")}
_DATA_STEP_KEYS = ("split", "train_sequences", "train_frames", "val_frames", "noise_sigma", "seed")
# PseudoConfig fields that say where pseudo-labelling reads and writes or how it runs, not
# what boxes it makes
_PSEUDO_RUN_ONLY = ("data", "points", "out", "workers", "device")


def pseudo_defaults(pseudo: dict) -> dict:
    """The pseudo-labelling settings a pipeline's ``pseudo`` mapping leaves to pstrack's
    defaults, with their values (:class:`~pstrack.pseudo.labelling.PseudoConfig`): part of
    the record of every step that depends on the pseudo boxes, so that a work folder whose
    boxes were made under other defaults (an upgrade) stops there and names the setting,
    instead of training on boxes the current defaults would not make."""
    from dataclasses import fields

    defaults = PseudoConfig()
    return {f.name: getattr(defaults, f.name) for f in fields(PseudoConfig)
            if f.name not in pseudo and f.name not in _PSEUDO_RUN_ONLY}


class Pipeline:
    """Runs the steps of a :class:`PipelineConfig` in ``cfg.work`` (see module doc).

    Each step's marker ``work/steps/<step>.json`` holds its record: the config values the
    step depends on and digests of its inputs (the data's frames and gt files, your
    points, the records of the steps before it; :mod:`pstrack.fingerprint`). Before any
    step runs, every finished step's record is compared with the one this config would
    make: a difference stops the run with one line naming it, unless ``overwrite`` (the
    steps that differ, and those after them, are redone; matching work is kept)."""

    def __init__(self, cfg: PipelineConfig, log=None, overwrite: bool = False):
        self.cfg = cfg
        self.work = Path(cfg.work)
        self.log = log or logger.info          # progress lines: the "pstrack" logger by default
        self.timings: dict[str, float] = {}
        self.overwrite = overwrite
        self._dry = False
        self._records: dict[str, dict] = {}
        self._data_digest: str | None = None

    # -- step bookkeeping ---------------------------------------------------------------
    def _marker(self, step: str) -> Path:
        return self.work / "steps" / f"{step}.json"

    def data_digest(self) -> str:
        """Digest of the data a run reads: every sequence's frames (list and sizes) and gt
        file, and your points folder's files (``points_dir``)."""
        if self._data_digest is None:
            parts = {s.name: [frames_digest(s), file_digest(s.gt_path) if s.gt_path else None]
                     for s in find_sequences(self.data_root, split=self.cfg.split)}
            if self.cfg.points_dir:
                parts["points_dir"] = {p.name: file_digest(p) for p in sorted(Path(self.cfg.points_dir).glob("*.txt"))}
            self._data_digest = digest(parts)
        return self._data_digest

    def step_record(self, name: str, keys=None, after=None, data: bool = True) -> dict:
        """The record of step ``name``: config values ``keys`` (``None``: all but
        :data:`RUN_ONLY`), the records of the steps ``after`` (``None``: all before it)
        and, with ``data``, :meth:`data_digest`."""
        values = config_to_dict(self.cfg)
        if keys is None:
            settings = {k: v for k, v in values.items() if k not in RUN_ONLY + _LINK_ONLY}
        else:
            link = self._link_values()               # linking settings as they take effect here
            settings = {k: link[k] if k in link else values[k] for k in keys}
        if isinstance(settings.get("pseudo"), dict):
            settings["pseudo_defaults"] = pseudo_defaults(settings["pseudo"])
        for key, drop in _RUN_ONLY_NESTED.items():      # how a step runs, not what it makes
            if isinstance(settings.get(key), dict):
                settings[key] = {k: v for k, v in settings[key].items() if k not in drop}
        deps = list(self._records) if after is None else [d for d in after if d in self._records]
        inputs = {f"step {d}": digest(self._records[d]) for d in deps}
        if data:
            inputs["data"] = self.data_digest()
        return {"settings": settings, "inputs": inputs}

    def step(self, name: str, fn, keys=None, after=None, data: bool = True):
        """Run ``fn()`` unless step ``name`` finished before from the same record (see the
        class doc; ``keys``, ``after``, ``data`` as in :meth:`step_record`); its JSON-able
        result is kept."""
        marker = self._marker(name)
        info = json.loads(marker.read_text()) if marker.is_file() else None
        if info is None and self._dry:
            self._records[name] = {"pending": name}
            return None
        record = self.step_record(name, keys, after, data)
        if info is not None:
            found = info.get("record")
            if found == record:
                self._records[name] = record
                self.timings[name] = info.get("seconds", 0.0)
                if not self._dry:
                    self.log(f"[{name}] done before, skipped ({marker})")
                return info.get("result")
            if not self.overwrite and found is None:
                raise PstrackError(f"step {name} was finished by an older pstrack (its marker holds no "
                                   "record of its settings and inputs); rerun with --overwrite to "
                                   "redo it, or use a new work folder", marker)
            if not self.overwrite:
                check_record(found, record, marker, f"step {name}",
                             "rerun with --overwrite to redo what changed, or use a new work folder")
        self._records[name] = record
        if self._dry:
            return None
        marker.unlink(missing_ok=True)
        self.log(f"[{name}] ...")
        t0 = time.perf_counter()
        result = fn()
        seconds = time.perf_counter() - t0
        self.timings[name] = seconds
        atomic_write_text(marker, json.dumps({"seconds": seconds, "result": result, "record": record},
                                             indent=1))
        self.log(f"[{name}] finished in {seconds:.1f} s")
        return result

    # -- data ---------------------------------------------------------------------------
    @property
    def data_root(self) -> Path:
        return Path(self.cfg.data) if self.cfg.data else self.work / "data"

    def sequences(self, names: list[str] | None):
        seqs = find_sequences(self.data_root, split=self.cfg.split)
        if names is None:
            return seqs
        by = {s.name: s for s in seqs}
        missing = [n for n in names if n not in by]
        if missing:
            raise PstrackError(f"sequences not found: {', '.join(missing)}", self.data_root)
        return [by[n] for n in names]

    @property
    def split(self):
        """The :class:`~pstrack.data.splits.FrameSplit` of this run (overlapping training and
        scored frames of the same sequences are refused here, before any step runs)."""
        if getattr(self, "_split", None) is None:
            train = self.sequences(self.cfg.train_sequences)
            score = self.sequences(self.cfg.eval_sequences)
            shared = {s.name for s in train} & {s.name for s in score}
            lengths = [s.length for s in train if s.name in shared] or [s.length for s in train]
            self._split = resolve_split(self.cfg.train_frames, self.cfg.eval_frames, self.cfg.val_frames,
                                        min(lengths) if lengths else None, same_sequences=bool(shared))
        return self._split

    def _data_keys(self) -> tuple[str, ...]:
        """Config keys the training side depends on: :data:`_DATA_STEP_KEYS`, plus
        ``eval_frames`` when the training frames are derived from it (no ``train_frames``
        and sequences that may be both trained and scored on)."""
        c = self.cfg
        disjoint = (c.train_sequences is not None and c.eval_sequences is not None
                    and not set(c.train_sequences) & set(c.eval_sequences))
        return _DATA_STEP_KEYS + (() if disjoint or c.train_frames is not None else ("eval_frames",))

    def _link_values(self) -> dict:
        """The :data:`_LINK_ONLY` settings as they take effect (``precision`` as it resolved
        on this machine: ``bf16``, or ``None`` for float32; ``association_choice``: ``None``
        for ``argmax``, the rule before there was a choice, so that older records match)."""
        return {"fill_gaps": self.cfg.fill_gaps, "smooth_seconds": self.cfg.smooth_seconds,
                "flip_test": self.cfg.flip_test,
                "nms_iou": self.cfg.nms_iou,
                "precision": "bf16" if self.bf16 else None,          # float32: as before the setting
                "association_choice": None if self.cfg.association_choice == "argmax"
                else self.cfg.association_choice}

    def _link_keys(self) -> tuple[str, ...]:
        """The :data:`_LINK_ONLY` settings that are on (``fill_gaps``, ``smooth_seconds`` and
        ``nms_iou`` not 0, ``flip_test``, ``precision`` resolving to bf16, ``association_choice`` other than ``argmax``): keys
        of the steps that detect and link for tracking (left out when off, so the records of
        runs from before a setting still match)."""
        return tuple(k for k, v in self._link_values().items() if v)

    @property
    def precision_used(self) -> str:
        """``bf16`` or ``fp32``: :attr:`bf16` as the setting's name."""
        return "bf16" if self.bf16 else "fp32"

    @cached_property
    def bf16(self) -> bool:
        """Whether the dense detector detects in bf16 for tracking and its choices
        (``precision`` as it resolves on this machine)."""
        if self.cfg.train.get("arch", "dense") != "dense":
            return False
        return inference_bf16(self.cfg.precision, resolve_device(self.cfg.device))

    def _seqmap(self, names: list[str] | None) -> str | None:
        if names is None:
            return None
        path = self.work / "train_seqmap.txt"
        atomic_write_text(path, "name\n" + "".join(f"{n}\n" for n in names))
        return str(path)

    # -- steps --------------------------------------------------------------------------
    def make_data(self):
        paths = generate_dataset(self.data_root, overwrite=True, **self.cfg.synth)
        return [p.name for p in paths]

    def make_points(self):
        """Points of the training sequences and frames only (what a user would click):
        gt box centres plus ``noise_sigma`` pixels of noise."""
        rng = np.random.default_rng(self.cfg.seed)
        frames = self.split.train                   # fit + validation frames
        n_points = 0
        for old in (self.work / "points").glob("*.txt"):     # a redone step leaves no stale sequence
            old.unlink()
        for seq in self.sequences(self.cfg.train_sequences):
            pts = synthesize_points(read_gt(seq), seq.width, seq.height, self.cfg.noise_sigma, rng)
            if frames is not None:
                pts = pts.select((pts.frame >= frames[0]) & (pts.frame <= frames[1]))
            write_points(points_path(self.work / "points", seq.name), pts)
            n_points += len(pts)
        return annotation_cost(n_points, n_points)

    def make_pseudo(self, points_dir: Path, out_name: str = "pseudo", **overrides):
        """TFP over the training sequences (those with a points file); returns the
        pseudo-box quality against gt on the training frames (a diagnostic: gt is read
        only to score, after the pseudo boxes are written)."""
        settings = {**self.cfg.pseudo, **overrides, "data": str(self.data_root), "points": str(points_dir),
                    "out": str(self.work / out_name)}
        cfg = resolve_config(PseudoConfig, None, settings)
        with warnings.catch_warnings():
            # held-out sequences have no points by design: no warning for them
            warnings.filterwarnings("ignore", message=r".*no points file", category=PstrackWarning)
            files = pseudo_label(cfg, progress=self.cfg.progress, overwrite=self.overwrite)
        frames = self.split.train
        per_seq = {}
        for seq in self.sequences(self.cfg.train_sequences):
            gt = read_gt(seq)
            if frames is not None:
                gt = gt.select((gt.frame >= frames[0]) & (gt.frame <= frames[1]))
            per_seq[seq.name] = pseudo_quality(read_pseudo(files[seq.name]), gt)
        return summarise_pseudo(per_seq)

    def make_pseudo_picture(self, points_dir: Path):
        """Naive pseudo boxes (no negatives, no prior) for comparison, and a few frames with
        points, naive boxes (red) and TFP boxes (green)."""
        naive = self.make_pseudo(points_dir, "pseudo_naive", negatives=False, prior=False)
        files = show_pseudo(self.data_root, self.work / "pseudo", self.work / "pseudo_picture",
                            compare=self.work / "pseudo_naive", points=points_dir, step=10, max_frames=2)
        return {"naive": naive, "pictures": [str(f) for f in files]}

    def validation_reference(self, mode: str, pseudo: str = "pseudo") -> list[tuple]:
        """``(sequence, reference table)`` of the validation frames for label ``mode``: gt
        boxes (box mode) or the pseudo boxes of folder ``pseudo`` with score > 0 (points
        mode: the points user's own labels; no gt is read)."""
        return validation_labels(self.sequences(self.cfg.train_sequences), self.split.val,
                                 None if mode == "box" else self.work / pseudo)

    def _train_config(self, mode: str, points_dir: Path, pseudo: str, run_name: str,
                      frames: tuple[int, int] | None) -> TrainConfig:
        """The :class:`TrainConfig` of label ``mode`` trained into ``work/<run_name>`` on
        ``frames`` (1-based, inclusive) of the training sequences: the config's shared
        ``train`` settings plus the run's data, labels, seed and device."""
        overrides = {k: v for k, v in self.cfg.train.items() if k != "model"}
        overrides.update(data=str(self.data_root), split=self.cfg.split, labels=mode,
                         out=str(self.work / run_name), train_frames=range_text(frames),
                         seqmap=self._seqmap(self.cfg.train_sequences), seed=self.cfg.seed,
                         device=self.cfg.device, progress=self.cfg.progress)
        if mode == "points":
            overrides.update(points=str(points_dir), pseudo=str(self.work / pseudo))
        return load_train_config(None, overrides, self.cfg.train.get("model"))

    def train_mode(self, mode: str, points_dir: Path, pseudo: str = "pseudo", run_name: str | None = None):
        """Fit the detector of ``mode`` on the fit frames; validate every ``val_every``
        epochs (and at the last) on the validation frames; keep the best checkpoint as
        ``<run>/val_best.pt`` and its BYTE thresholds. Returns the run folder, the chosen
        weights and the validation (chosen epoch, thresholds, HOTA and recall there)."""
        split = self.split
        cfg = self._train_config(mode, points_dir, pseudo, run_name or f"run_{mode}", split.fit)
        run = Path(cfg.out)
        ref = self.validation_reference(mode, pseudo)
        log_path = run / "validation.jsonl"
        every = self.cfg.val_every

        def on_epoch_end(model, epoch):
            if cfg.arch != "dense" or not ref or (epoch != cfg.epochs and (not every or epoch % every)):
                return None
            v = validate(model, ref, cfg.input_size, split.val, "cpu" if self.cfg.device == "cpu"
                         else next(model.parameters()).device.type)
            row = {"epoch": epoch, **v.to_dict()}
            best = _best_validation(log_path)
            log_path.parent.mkdir(parents=True, exist_ok=True)
            with open(log_path, "a") as f:
                f.write(json.dumps(row) + "\n")
            if best is None or v.hota > best["HOTA"]:
                atomic_save(run / "val_best.pt", lambda tmp: torch.save(model.state_dict(), tmp))
            return {"val_HOTA": v.hota}

        train(cfg, resume=(run / "checkpoint.pt").is_file(), overwrite=self.overwrite, on_epoch_end=on_epoch_end)
        best = _best_validation(log_path)
        if best is None:
            return {"run": str(run), "validation": None}
        return {"run": str(run), "weights": str(run / "val_best.pt"),
                "validation": {k: best[k] for k in ("epoch", "frames", "association", "HOTA", "recall")}}


    def choose_association(self, mode: str, trained: dict, pseudo: str = "pseudo") -> dict:
        """The association method of ``associators`` and its thresholds that link the
        detections of ``trained``'s chosen checkpoint (the model fitted on the fit frames)
        best on the validation frames, against ``mode``'s own labels there
        (:meth:`validation_reference`: no gt in points mode). The detector runs once; each
        method sweeps its :func:`~pstrack.eval.validation.association_grid`. Returns
        ``{'associator', 'association' (its parameters), 'HOTA', 'frames', 'candidates'
        (method -> its best parameters and HOTA)}``."""
        from pstrack.track.dataset import check_association

        for name in self.cfg.associators:
            check_association(name)                  # a missing optional package: before any work
        frames = self.split.val
        if frames is None or not (trained or {}).get("weights"):
            raise PstrackError(f"choosing the association method needs validation frames and the "
                               f"{mode} run's validated checkpoint (val_every, val_frames)", self.work)
        device = resolve_device(self.cfg.device)
        model, run_cfg = load_model(Path(trained["run"]), device, weights=trained["weights"])
        cached = [(seq, ref, detect_frames_of(model, seq, run_cfg["input_size"], frames, device,
                                              flip_test=self.cfg.flip_test, bf16=self.bf16,
                                              nms_iou=self.cfg.nms_iou))
                  for seq, ref in self.validation_reference(mode, pseudo)]
        best, candidates = choose_associator(cached, frames, self.cfg.associators, self.cfg.fill_gaps,
                                             self.cfg.association_choice, self.cfg.smooth_seconds)
        for name, c in candidates.items():
            ranked = (f" (ranked by {100 * c['ranked_by']:.1f}, {self.cfg.association_choice})"
                      if self.cfg.association_choice != "argmax" else "")
            self.log(f"[associate_{mode}] {name}: validation HOTA {100 * c['HOTA']:.1f}{ranked} with {c['association']}")
        return {"associator": best, **candidates[best], "frames": range_text(frames),
                "candidates": candidates}

    def refit_mode(self, mode: str, points_dir: Path, trained: dict, pseudo: str = "pseudo",
                   run_name: str | None = None) -> dict:
        """Train ``mode``'s detector again, on fit + validation frames, with the same
        settings and seed, and keep its weights at the epoch chosen on validation
        (``<run>_refit/chosen.pt``); the thresholds chosen on validation are kept too.
        Returns :meth:`train_mode`'s dict for the refitted run."""
        chosen = (trained or {}).get("validation")
        if not chosen:
            raise PstrackError(f"refit: the {mode} run has no validation to take the epoch and "
                               "thresholds from (val_every / validation frames)")
        epoch = int(chosen["epoch"])
        cfg = self._train_config(mode, points_dir, pseudo, f"{run_name or 'run_' + mode}_refit",
                                 self.split.train)
        run = Path(cfg.out)

        def on_epoch_end(model, e):
            if e == epoch:
                atomic_save(run / "chosen.pt", lambda tmp: torch.save(model.state_dict(), tmp))

        train(cfg, resume=(run / "checkpoint.pt").is_file(), overwrite=self.overwrite,
              on_epoch_end=on_epoch_end, stop_after=epoch)
        return {"run": str(run), "weights": str(run / "chosen.pt"),
                "validation": {**chosen, "refit_frames": range_text(self.split.train)}}

    def refine_round(self, r: int, points_dir: Path) -> dict:
        """Self-training round ``r``: the points run of round ``r - 1`` refines that round's
        pseudo boxes into ``pseudo_round<r>/``; returns their quality against gt on the
        training frames (a diagnostic, read after the boxes are written, as for TFP's)."""
        prev_pseudo = "pseudo" if r == 1 else f"pseudo_round{r - 1}"
        prev_run = "run_points" if r == 1 else f"run_points_round{r - 1}"
        settings = {**self.cfg.refine, "run": str(self.work / prev_run), "data": str(self.data_root),
                    "split": self.cfg.split, "points": str(points_dir), "pseudo": str(self.work / prev_pseudo),
                    "out": str(self.work / f"pseudo_round{r}"), "device": self.cfg.device}
        files = refine(resolve_config(RefineConfig, None, settings))
        frames = self.split.train
        per_seq = {}
        for seq in self.sequences(self.cfg.train_sequences):
            if seq.name not in files:
                continue
            gt = read_gt(seq)
            if frames is not None:
                gt = gt.select((gt.frame >= frames[0]) & (gt.frame <= frames[1]))
            per_seq[seq.name] = pseudo_quality(read_pseudo(files[seq.name]), gt)
        return summarise_pseudo(per_seq)

    def track_and_score(self, mode: str, run_name: str | None = None, trained: dict | None = None,
                        choice: dict | None = None):
        """Track the scored frames with the model and BYTE thresholds chosen on validation
        (``trained``: what :meth:`train_mode` returned; explicit ``association`` settings of
        the config win over the chosen ones), or with the association method and thresholds
        of ``choice`` (:meth:`choose_association`), and score them; also the detector's
        recall at the chosen first-pass threshold on the scored frames and on every 4th fit
        frame."""
        frames = self.split.score
        run_dir = self.work / (run_name or f"run_{mode}")
        out = self.work / f"tracks_{mode}"
        seqs = self.sequences(self.cfg.eval_sequences)
        trained = trained or {}
        if choice:
            associator, params = choice["associator"], dict(choice["association"])
        else:
            chosen = dict((trained.get("validation") or {}).get("association") or {})
            associator, params = "byte", {**chosen, **(self.cfg.association or {})}
        dense = self.cfg.train.get("arch", "dense") == "dense"   # the other arms link with their decoders
        results = track_dataset(run_dir, self.data_root, out, self.cfg.device,
                                frames=frames, render=self.cfg.render,
                                association_params=(params or None) if dense else None,
                                progress=False, sequences=seqs, weights=trained.get("weights"),
                                keep_detections=dense, associator=associator if dense else "byte",
                                fill_gaps=self.cfg.fill_gaps, smooth_seconds=self.cfg.smooth_seconds,
                                flip_test=self.cfg.flip_test, nms_iou=self.cfg.nms_iou, precision=self.precision_used)
        raws, per_seq, fps = [], {}, []
        for seq in seqs:
            res = results[seq.name]
            raw = score_sequence(read_gt(seq), read_mot(out / f"{seq.name}.txt"), frames=frames)
            raws.append(raw)
            per_seq[seq.name] = summarise(raw)
            fps.append((res.frames, res.detector_seconds, res.association_seconds,
                        res.wall_seconds or res.detector_seconds + res.association_seconds))
        combined = summarise(combine_scores(raws))
        thr = float(params.get("high_score_threshold", params.get(          # SORT / OC-SORT: their cut
            "score_threshold", DETECTOR_BYTE_DEFAULTS["high_score_threshold"])))
        found = total = 0
        for seq in seqs if dense else []:
            gt = read_gt(seq)
            dets = results[seq.name].detections
            n_gt = int(np.isin(gt.frame, list(dets)).sum())
            found += detection_recall(dets, gt, thr) * n_gt
            total += n_gt
        recall = {"threshold": thr, "scored": found / max(total, 1) if dense else None,
                  "fit": self.fit_recall(run_dir, thr, trained.get("weights")) if dense else None}
        n = sum(f for f, _, _, _ in fps)
        timing = {"frames": n, "detector_fps": n / max(sum(d for _, d, _, _ in fps), 1e-9),
                  "association_fps": n / max(sum(a for _, _, a, _ in fps), 1e-9),
                  "fps": n / max(sum(w for _, _, _, w in fps), 1e-9)}      # end to end, decoding included
        return {"combined": combined, "sequences": per_seq, "timing": timing, "association": params,
                "associator": associator, "recall": recall, "fill_gaps": self.cfg.fill_gaps,
                "smooth_seconds": self.cfg.smooth_seconds,
                "flip_test": self.cfg.flip_test, "nms_iou": self.cfg.nms_iou, "precision": self.precision_used,
                "association_choice": self.cfg.association_choice}

    def _byte_choice(self, trained: dict) -> dict:
        """BYTE's thresholds by ``association_choice`` from the validation sweep of the
        chosen checkpoint's epoch (``<run>/validation.jsonl`` of :meth:`train_mode`'s
        ``trained``)."""
        epoch, path = trained["validation"]["epoch"], Path(trained["run"]) / "validation.jsonl"
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        row = next(r for r in rows if r["epoch"] == epoch)
        return choose_in_sweep(row["sweep"], "byte", self.cfg.association_choice)[0]

    def fit_recall(self, run_dir: Path, threshold: float, weights=None, step: int = 4) -> float:
        """Detector recall (IoU 0.5, score >= ``threshold``) on every ``step``-th fit frame of
        the training sequences, against gt (a diagnostic of the generalisation gap, read
        after training)."""
        device = resolve_device(self.cfg.device)
        model, cfg = load_model(run_dir, device, weights=weights)
        found = total = 0
        for seq in self.sequences(self.cfg.train_sequences):
            fit = self.split.fit or (1, seq.length)
            dets = detect_frames_of(model, seq, cfg["input_size"], fit, device, step=step,
                                    flip_test=self.cfg.flip_test, bf16=self.bf16, nms_iou=self.cfg.nms_iou)
            gt = read_gt(seq)
            n = int(np.isin(gt.frame, list(dets)).sum())
            found += detection_recall(dets, gt, threshold) * n
            total += n
        return found / max(total, 1)

    # -- the whole run ------------------------------------------------------------------
    def run(self) -> dict:
        """Run every step (skipping finished ones); return the results dict (also written
        to ``work/results.json``). The work folder may not be the data or points folder;
        one process at a time runs in it."""
        refuse_input_as_output(self.work, {"data": self.cfg.data, "points": self.cfg.points_dir}, "work folder")
        with folder_lock(self.work, "work folder"):
            self._dry, self._records = True, {}
            self._steps()                          # check every finished step first
            self._dry, self._records = False, {}
            save_config(self.cfg, self.work / "config.yaml")
            return self._steps()

    def _steps(self) -> dict:
        if self.cfg.data is None:
            self.step("synth", self.make_data, keys=("synth",), after=(), data=False)
        if not self._dry:
            self.log(f"[split] {self.split.describe()}")
        if self.cfg.points_dir:
            points_dir = Path(self.cfg.points_dir)
        else:
            points_dir = self.work / "points"
            self.step("points", self.make_points, keys=self._data_keys(), after=("synth",))
        pseudo = {}
        if "points" in self.cfg.modes:
            pseudo["tfp"] = self.step("pseudo", lambda: self.make_pseudo(points_dir),
                                      keys=("pseudo", *self._data_keys()), after=("synth", "points"))
            picture = self.step("pseudo_picture", lambda: self.make_pseudo_picture(points_dir),
                                keys=("pseudo", *self._data_keys()), after=("synth", "points", "pseudo"))
            pseudo["naive"] = (picture or {}).get("naive")
        scores, validation = {}, {}
        dense = self.cfg.train.get("arch", "dense") == "dense"
        for mode in self.cfg.modes:
            trained = self.step(f"train_{mode}", lambda m=mode: self.train_mode(m, points_dir),
                                keys=("train", "device", "val_every", *self._data_keys()),
                                after=("synth", "points", "pseudo") if mode == "points" else ("synth",))
            run_name = None
            if mode == "points":
                for r in range(1, self.cfg.rounds + 1):        # records: all settings, all steps before
                    pseudo[f"round{r}"] = self.step(f"refine_round{r}", lambda r=r: self.refine_round(r, points_dir))
                    run_name = f"run_points_round{r}"
                    trained = self.step(f"train_points_round{r}", lambda r=r, n=run_name: self.train_mode(
                        "points", points_dir, f"pseudo_round{r}", n))
            if not isinstance(trained, dict):          # a run from before validation, or a dry pass
                trained = {"run": trained, "validation": None}
            validation[mode] = trained.get("validation")
            choice = None
            if self.cfg.chooses_associator and dense:      # on the fitted model, before any refit
                labels = f"pseudo_round{self.cfg.rounds}" if mode == "points" and self.cfg.rounds else "pseudo"
                last_train = f"train_points_round{self.cfg.rounds}" if labels != "pseudo" else f"train_{mode}"
                choice = self.step(f"associate_{mode}", lambda m=mode, t=trained, lab=labels:
                                   self.choose_association(m, t, lab),
                                   keys=("associators", *self._link_keys(), *self._data_keys()),
                                   after=("synth", last_train))
                if isinstance(choice, dict):
                    validation[mode] = {**(validation[mode] or {}), "associator_choice": choice}
            elif dense and self.cfg.association_choice != "argmax" and (trained.get("validation") or {}).get("association"):
                # BYTE alone: the rule applied to the fitted run's saved sweep, before any refit
                choice = {"associator": "byte",
                          "association": {**self._byte_choice(trained), **(self.cfg.association or {})}}
            if self.cfg.refit:
                fitted = trained
                trained = self.step(f"refit_{mode}", lambda m=mode, t=fitted, n=run_name: self.refit_mode(
                    m, points_dir, t, f"pseudo_round{self.cfg.rounds}" if m == "points" and self.cfg.rounds
                    else "pseudo", n), keys=("train", "device", "val_every", "refit", *self._data_keys()))
                if isinstance(trained, dict):
                    run_name = Path(trained["run"]).name
                else:
                    trained = fitted
            chooses = self.cfg.chooses_associator and dense
            scores[mode] = self.step(f"track_{mode}",
                                     lambda m=mode, n=run_name, t=trained, c=choice: self.track_and_score(m, n, t, c),
                                     keys=("eval_sequences", "eval_frames", "association", "render",
                                           "device", "split", "rounds", *(("refit",) if self.cfg.refit else ()),
                                           *(("associators",) if chooses else ()), *self._link_keys()),
                                     after=(("synth", f"train_{mode}", *((f"associate_{mode}",) if chooses else ()))
                                            if run_name is None else None))
        if self._dry:
            return {}
        split = self.split
        results = {"scores": scores, "pseudo_quality": pseudo, "timings": dict(self.timings),
                   "validation": validation,
                   "split": {"fit": range_text(split.fit), "val": range_text(split.val),
                             "score": range_text(split.score), "default": split.default}}
        if len(scores) == 2:
            results["ratio"] = {k: scores["points"]["combined"][k] / max(scores["box"]["combined"][k], 1e-9)
                                for k in METRIC_KEYS}
        atomic_write_text(self.work / "results.json", json.dumps(results, indent=1))
        return results


def _best_validation(path: Path) -> dict | None:
    """The row of highest validation HOTA in a ``validation.jsonl`` (first on ties), or ``None``."""
    if not path.is_file():
        return None
    best = None
    for line in path.read_text().splitlines():
        if line.strip():
            row = json.loads(line)
            if best is None or row["HOTA"] > best["HOTA"]:
                best = row
    return best


def results_table(results: dict) -> str:
    """Markdown table of the pipeline's results (metrics as percentages, ratio as is)."""
    lines = ["| supervision | " + " | ".join(METRIC_KEYS) + " |", "|---|" + "---|" * len(METRIC_KEYS)]
    for mode, s in results["scores"].items():
        c = s["combined"]
        lines.append(f"| {mode} | " + " | ".join(f"{100 * c[k]:.1f}" for k in METRIC_KEYS) + " |")
    if "ratio" in results:
        lines.append("| ratio point/box | " + " | ".join(f"{results['ratio'][k]:.2f}" for k in METRIC_KEYS) + " |")
    return "\n".join(lines)


def write_pipeline_report(pipe: Pipeline, results: dict) -> Path:
    """``work/report.html``: the table, loss curves, a pseudo-label picture, a tracked clip."""
    work = pipe.work
    rows = {f"{m}-supervised": s["combined"] for m, s in results["scores"].items()}
    notes = [f"Scored on {', '.join(next(iter(results['scores'].values()))['sequences'])}"
             + (f", frames {results['split']['score']}" if results.get("split", {}).get("score") else "")
             + (f"; thresholds and checkpoint chosen on frames {results['split']['val']}"
                if results.get("split", {}).get("val") else "") + "."]
    for mode, s in results["scores"].items():
        t = s["timing"]
        notes.append(f"{mode}: detector {t['detector_fps']:.1f} fps, association {t['association_fps']:.0f} fps, "
                     f"end to end {t['fps']:.1f} fps on {t['frames']} frames.")
    notes.append("Time per step (s): " + ", ".join(f"{k} {v:.0f}" for k, v in results["timings"].items()))
    images = [(f"loss curves, {m}-supervised", work / f"run_{m}" / "losses.png") for m in results["scores"]]
    images += [("pseudo boxes: naive (red) and TFP (green), points in yellow", p)
               for p in sorted((work / "pseudo_picture").rglob("*.png"))[:2]]
    videos = [(f"{m}-supervised tracks on {p.stem}", p)
              for m in results["scores"] for p in sorted((work / f"tracks_{m}").glob("*.mp4"))[:1]]
    return write_report(work / "report.html", "pstrack: point- vs box-supervised tracking", rows,
                        results.get("ratio"), notes, images, videos)


def run_pipeline(cfg: PipelineConfig, log=None, overwrite: bool = False) -> dict:
    """Run (or resume) the pipeline of ``cfg``; write ``results.json`` and ``report.html``
    into ``cfg.work`` and return the results (with the report's path under ``report``).
    ``overwrite``: redo the steps made from other settings or inputs instead of stopping."""
    pipe = Pipeline(cfg, log, overwrite)
    results = pipe.run()
    results["report"] = str(write_pipeline_report(pipe, results))
    return results
