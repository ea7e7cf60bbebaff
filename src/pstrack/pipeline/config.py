"""The settings of one pipeline run (:class:`PipelineConfig`) and the frame ranges they
resolve to (:func:`frame_split`).

Frame-range defaults: where the tracked sequences have gt (a scored run), the split of
:mod:`pstrack.data.splits` (train and score apart, MOT17's half split when no range is
given). Where none has gt (your own footage: nothing is scored), the training frames
default to the frames that have clicks (the first to the last clicked frame of the
training sequences) and the tracked frames to all frames; the validation frames are
carved from the training frames as always.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from pstrack.data.splits import FrameSplit, carve_validation, parse_range, resolve_split
from pstrack.data.synthetic import SynthConfig
from pstrack.devices import inference_bf16
from pstrack.errors import PstrackError
from pstrack.eval.validation import CHOICE_RULES
from pstrack.formats import EXPORT_FORMATS
from pstrack.model.decode import DEFAULT_NMS_IOU, check_nms_iou
from pstrack.pseudo.labelling import PseudoConfig
from pstrack.track.byte import ByteTracker
from pstrack.track.interpolate import DEFAULT_MAX_GAP
from pstrack.track.smoothing import DEFAULT_SMOOTH_SECONDS, check_smooth_seconds
from pstrack.train.config import TrainConfig
from pstrack.train.refine import RefineConfig


@dataclass
class PipelineConfig:
    """Settings of one pipeline run.

    Data: ``data`` (dataset root: sequence folders, video files or image folders, with or
    without ``seqinfo.ini`` and gt; ``None`` = generate a synthetic one with ``synth``
    settings), ``split``; ``train_sequences`` / ``eval_sequences`` (names; ``None``: for
    training the sequences that have a points file in ``points_dir`` (all when the points
    are synthesised), for tracking all sequences), ``train_frames`` / ``eval_frames``
    (``'FIRST-LAST'``, 1-based inclusive, or ``None``: the defaults of the module doc),
    ``val_frames`` (carved from the training frames; ``None``: their last 20 %),
    ``val_every`` (epochs between validations for the checkpoint choice; 0: only the last).
    Labels: ``points_dir`` (your own clicks; ``None`` = synthesise from gt centres with
    ``noise_sigma`` pixels of noise, ``seed``).
    Steps: ``pseudo`` (TFP settings), ``train`` (:class:`~pstrack.train.config.TrainConfig`
    fields shared by both label modes), ``modes`` (which label modes to train: ``points``,
    ``box``; box mode needs gt boxes and is skipped, with a line saying so, where the
    training sequences have none), ``association`` (BYTE parameters, fixed by hand instead
    of chosen), ``associators`` (dense runs: the association methods validation chooses
    among, of ``byte``, ``sort``, ``ocsort``; the last two need the ``trackers`` extra;
    default BYTE alone), ``render`` (mp4 of the tracks), ``export`` (formats of
    :data:`~pstrack.formats.EXPORT_FORMATS` the tracks are exported to, labels only:
    ``work/export_<mode>/<format>/``).
    Self-training: ``rounds`` (points mode: after the first training on TFP's boxes, this
    many rounds of ``refine`` -> ``pseudo_round<N>/`` and training again from scratch ->
    ``run_points_round<N>/``; the last run is the one tracked), ``refine``
    (:class:`~pstrack.train.refine.RefineConfig` settings).
    ``refit``: score a detector trained again on fit + validation frames with the choices
    made on validation instead of the one fitted on the fit frames.
    ``fill_gaps``: fill gaps of at most this many frames inside each track by linear
    interpolation (:mod:`pstrack.track.interpolate`; offline; default
    :data:`~pstrack.track.interpolate.DEFAULT_MAX_GAP`) in the tracks and in the validation
    that chooses the association method (the checkpoint is chosen without it); 0: none.
    ``smooth_seconds``: then smooth each track's boxes over time by a Gaussian-weighted local
    linear fit of this standard deviation in seconds (:mod:`pstrack.track.smoothing`;
    offline; default :data:`~pstrack.track.smoothing.DEFAULT_SMOOTH_SECONDS`; 0: none), in
    the same places as the gap filling. ``flip_test``: the dense detector's outputs fused
    with those of the mirror image (:class:`~pstrack.model.inference.DenseInference`; twice
    the network time) in the same places: the association choice, the tracks and their
    recall figures (default off). ``nms_iou``: a greedy box NMS after the dense detector's
    peaks, dropping a detection that overlaps a better-scoring one by more than this IoU
    (0: none; :func:`~pstrack.model.decode.suppress_overlaps`), in the same places.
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
    export: list[str] = field(default_factory=list)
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
        if self.flip_test and not self.is_dense:
            raise PstrackError("flip_test is for the dense detector (a MOTIP or AR-MOT run decodes queries)")
        try:
            check_nms_iou(self.nms_iou)
        except ValueError as exc:
            raise PstrackError(f"nms_iou: {exc}") from None
        if self.nms_iou and not self.is_dense:
            raise PstrackError("nms_iou is for the dense detector (a MOTIP or AR-MOT run decodes queries)")
        inference_bf16(self.precision, "cpu")            # a bad value fails here, before any work
        if self.precision == "bf16" and not self.is_dense:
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
        formats = list(self.export or [])
        if len(set(formats)) != len(formats) or set(formats) - set(EXPORT_FORMATS):
            raise PstrackError(f"export must be a list of distinct formats among {', '.join(EXPORT_FORMATS)}, "
                               f"got {self.export!r}")

    @property
    def is_dense(self) -> bool:
        """Whether the detector is the dense arm (``train.arch`` ``dense``, the default); the
        MOTIP and AR-MOT arms decode queries and link with their own decoders."""
        return self.train.get("arch", "dense") == "dense"

    @property
    def chooses_associator(self) -> bool:
        """Whether validation chooses the association method (a dense run with more than one
        candidate, or one other than BYTE)."""
        return self.is_dense and list(self.associators) != ["byte"]


# PseudoConfig fields that say where pseudo-labelling reads and writes or how it runs, not
# what boxes it makes
_PSEUDO_RUN_ONLY = ("data", "points", "out", "workers", "device", "segmenter_threads")


def pseudo_defaults(pseudo: dict) -> dict:
    """The pseudo-labelling settings a pipeline's ``pseudo`` mapping leaves to pstrack's
    defaults, with their values (:class:`~pstrack.pseudo.labelling.PseudoConfig`): part of
    the record of every step that depends on the pseudo boxes, so that a work folder whose
    boxes were made under other defaults (an upgrade) stops there and names the setting,
    instead of training on boxes the current defaults would not make."""
    defaults = PseudoConfig()
    return {f.name: getattr(defaults, f.name) for f in fields(PseudoConfig)
            if f.name not in pseudo and f.name not in _PSEUDO_RUN_ONLY}


def frame_split(cfg: PipelineConfig, train_lengths: list[int], shared: bool, scored: bool,
                clicked: tuple[int, int] | None) -> FrameSplit:
    """The :class:`~pstrack.data.splits.FrameSplit` of a run (module doc).

    ``train_lengths``: frame counts of the training sequences that are also tracked
    (``shared``: some are), else of all training sequences; ``scored``: whether the tracked
    sequences have gt; ``clicked``: the first and last frame with a click in the training
    sequences (``None``: no points file yet, the points are synthesised)."""
    if scored:
        return resolve_split(cfg.train_frames, cfg.eval_frames, cfg.val_frames,
                             min(train_lengths) if train_lengths else None, same_sequences=shared)
    train = parse_range(cfg.train_frames) or clicked
    if train is None:
        raise PstrackError("nothing to train on: no points_dir with clicks, and no gt to synthesise "
                           "points from")
    fit, val = carve_validation(train, parse_range(cfg.val_frames))
    return FrameSplit(train, fit, val, parse_range(cfg.eval_frames), default=False)
