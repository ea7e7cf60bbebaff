"""What a pipeline run reads: :class:`RunData` holds a run's data root, sequences (the
training ones, the tracked ones), clicks, frame split and the detector's arithmetic."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

from pstrack.data.sequence import find_sequences
from pstrack.devices import inference_bf16, resolve_device
from pstrack.errors import PstrackError
from pstrack.fingerprint import digest, file_digest, frames_digest
from pstrack.fsutil import atomic_write_text
from pstrack.labels.points import load_sequence_points, points_path
from pstrack.pipeline.config import PipelineConfig, frame_split


class RunData:
    """The data side of a run of ``cfg`` (a :class:`~pstrack.pipeline.config.PipelineConfig`)."""

    def __init__(self, cfg: PipelineConfig):
        self.cfg = cfg
        self.work = Path(cfg.work)
        self._data_digest: str | None = None
        self._split = None

    def data_digest(self) -> str:
        """Digest of the data a run reads: every sequence's frames (list and sizes) and gt
        file, and your points folder's files (``points_dir``)."""
        if self._data_digest is None:
            parts = {s.name: [frames_digest(s), file_digest(s.gt_path) if s.gt_path else None]
                     for s in find_sequences(self.data_root, split=self.cfg.split)}
            if self.cfg.points_dir:
                parts["points_dir"] = {p.name: file_digest(p) for p in sorted(Path(self.cfg.points_dir).glob("*.txt"))}
                drawn = sorted(Path(self.cfg.points_dir).glob("drawn/*.txt"))       # drawn boxes, if any
                parts["points_dir"].update({f"drawn/{p.name}": file_digest(p) for p in drawn})
            self._data_digest = digest(parts)
        return self._data_digest

    @property
    def data_root(self) -> Path:
        return Path(self.cfg.data) if self.cfg.data else self.work / "data"

    @property
    def points_dir(self) -> Path:
        """Your clicks (``points_dir``), or the points the ``points`` step synthesises."""
        return Path(self.cfg.points_dir) if self.cfg.points_dir else self.work / "points"

    def sequences(self, names: list[str] | None):
        """The sequences called ``names`` (``None``: all) of the data."""
        seqs = find_sequences(self.data_root, split=self.cfg.split)
        if names is None:
            return seqs
        by = {s.name: s for s in seqs}
        missing = [n for n in names if n not in by]
        if missing:
            raise PstrackError(f"sequences not found: {', '.join(missing)}", self.data_root)
        return [by[n] for n in names]

    @property
    def train_names(self) -> list[str] | None:
        """Names of the training sequences: ``train_sequences``, else those with a points
        file in your ``points_dir``, else (synthesised points) ``None``: all."""
        if self.cfg.train_sequences is not None or not self.cfg.points_dir:
            return self.cfg.train_sequences
        names = [s.name for s in self.sequences(None) if points_path(self.points_dir, s.name).is_file()]
        if not names:
            raise PstrackError("no points file of any sequence of the data (<sequence>.txt)", self.points_dir)
        return names

    @property
    def train_seqs(self):
        return self.sequences(self.train_names)

    @property
    def eval_seqs(self):
        """The sequences to track (``eval_sequences``, else all)."""
        return self.sequences(self.cfg.eval_sequences)

    @cached_property
    def scored(self) -> bool:
        """Whether the run scores its tracks: some tracked sequence has gt (synthetic data
        always has)."""
        return self.cfg.data is None or any(s.gt_path is not None for s in self.eval_seqs)

    @cached_property
    def box_mode_possible(self) -> bool:
        """Whether every training sequence has gt boxes to train box mode on."""
        return self.cfg.data is None or all(s.gt_path is not None for s in self.train_seqs)

    def clicked_frames(self) -> tuple[int, int] | None:
        """First and last frame with a click in the training sequences (``None``: the
        points are synthesised)."""
        if not self.cfg.points_dir:
            return None
        frames = [load_sequence_points(self.points_dir, s).frame for s in self.train_seqs]
        frames = [f for f in frames if len(f)]
        if not frames:
            raise PstrackError("the points files hold no click", self.points_dir)
        return int(min(f.min() for f in frames)), int(max(f.max() for f in frames))

    @property
    def split(self):
        """The :class:`~pstrack.data.splits.FrameSplit` of this run (overlapping training and
        scored frames of the same sequences are refused here, before any step runs)."""
        if self._split is None:
            train, score = self.train_seqs, self.eval_seqs
            shared = {s.name for s in train} & {s.name for s in score}
            lengths = [s.length for s in train if s.name in shared] or [s.length for s in train]
            self._split = frame_split(self.cfg, lengths, bool(shared), self.scored,
                                      None if self.scored else self.clicked_frames())
        return self._split

    @property
    def precision_used(self) -> str:
        """``bf16`` or ``fp32``: :attr:`bf16` as the setting's name."""
        return "bf16" if self.bf16 else "fp32"

    @cached_property
    def bf16(self) -> bool:
        """Whether the dense detector detects in bf16 for tracking and its choices
        (``precision`` as it resolves on this machine)."""
        return self.cfg.is_dense and inference_bf16(self.cfg.precision, resolve_device(self.cfg.device))

    def seqmap(self, names: list[str] | None) -> str | None:
        """A seqmap file in the work folder listing ``names`` (``None``: none, all sequences)."""
        if names is None:
            return None
        path = self.work / "train_seqmap.txt"
        atomic_write_text(path, "name\n" + "".join(f"{n}\n" for n in names))
        return str(path)

