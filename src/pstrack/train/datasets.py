"""Training samples: labelled frames (the dense arm) and clips of frames (the query-based arm).

The dense detector is per-frame, so its sample is one frame with its labels
(:class:`FrameDataset`); the query-based arm (MOTIP) trains on clips of frames of one
sequence (:class:`ClipDataset`), built from the same cached frames and labels, with one
augmentation draw for the whole clip.

Frames go through the models' letterbox (:mod:`pstrack.model.transform`), labels come from
the label modes (:mod:`pstrack.labels.modes`: ``points`` reads points and pseudo boxes only,
``box`` the gt boxes), augmentation is :mod:`pstrack.train.augment`. With augmentation off a
sample is exactly :func:`~pstrack.model.transform.prepare_image` of the frame.

All coordinates are pixels; boxes are ``xyxy``; points ``(x, y)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch
from pstrack.progress import progress_bar

from pstrack.data.ranges import parse_frame_range
from pstrack.data.sequence import FrameCache
from pstrack.errors import PstrackError, warn
from pstrack.labels.modes import sequence_labels
from pstrack.labels.targets import FrameLabels, identity_classes
from pstrack.model.transform import (
    DEFAULT_INPUT_SIZE,
    check_input_size,
    letterbox_params,
    resize_frame,
)
from pstrack.train.augment import Augment, augment_sample, copy_paste, mosaic


# -- the dataset ---------------------------------------------------------------------------
class LazyFrames:
    """Resized training frames decoded on demand (for datasets too large to keep in memory,
    e.g. DanceTrack at 800 px): ``frames[i]`` reads frame ``k`` of its sequence from disk and
    resizes it. Meant for image-folder sequences; a video is decoded sequentially, so random
    access to it is slow (cache such datasets instead)."""

    def __init__(self):
        self._where: list[tuple[object, int, tuple[int, int]]] = []

    def append(self, seq, k: int, size: tuple[int, int]) -> None:
        self._where.append((seq, k, size))

    def __len__(self) -> int:
        return len(self._where)

    def __getitem__(self, i: int) -> np.ndarray:
        seq, k, size = self._where[i]
        return resize_frame(seq.frame(k), size)


class _Samples:
    """``(resized frame, labels)`` of the samples at ``index``, read when asked for: with
    :class:`LazyFrames` only the frames copy-paste draws are decoded."""

    def __init__(self, images, labels, index):
        self.images, self.labels, self.index = images, labels, index

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> tuple[np.ndarray, FrameLabels]:
        j = self.index[k]
        return self.images[j], self.labels[j]


def _uncached(seq):
    """A view of ``seq`` that keeps no full-size decoded frames (they are cached resized here)."""
    return dataclasses.replace(seq, _cache=FrameCache(0))


@dataclass
class FrameDataset(torch.utils.data.Dataset):
    """Labelled frames as training samples; frames decoded once and kept resized (uint8) in memory.

    Build it with :func:`build_frame_dataset`. ``dataset[i]`` is a dict: ``image`` uint8
    tensor ``(3, H, W)`` RGB, ``points`` ``(N, 2)`` float32, ``ids`` ``(N,)`` int64 identity
    class (or -1), ``boxes`` ``(N, 4)`` float32 xyxy, ``box_scores`` ``(N,)`` float32 — all
    pixels of the input canvas — and ``seq`` / ``frame`` naming the frame. Sample ``i`` of
    epoch ``e`` draws its augmentation from ``(seed, e, i)``, so samples do not depend on
    worker count or order (call :meth:`set_epoch` each epoch).

    Memory: about ``H * W * 3`` bytes per frame (0.33 MB at 288x384).
    """

    input_size: tuple[int, int]
    items: list[tuple[str, int]]                  # (sequence name, frame) per sample
    images: list[np.ndarray] | LazyFrames = field(repr=False)  # resized uint8 frames, one per sample
    labels: list[FrameLabels] = field(repr=False)  # in resized-frame pixels, ids = classes
    pads: list[tuple[int, int]] = field(repr=False)
    scales: list[float] = field(repr=False)
    id_classes: dict[tuple[str, int], int] = field(repr=False)
    augment: Augment | None = None
    seed: int = 0
    epoch: int = 0

    def __len__(self) -> int:
        return len(self.items)

    @property
    def num_ids(self) -> int:
        """Number of identity classes."""
        return len(self.id_classes)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __getitem__(self, i: int) -> dict:
        rng = np.random.default_rng([self.seed, self.epoch, int(i)])
        canvas, lab = augment_sample(self.images[i], self.labels[i], self.input_size, self.pads[i],
                                     self.augment, rng)
        if self.augment is not None and self.augment.mosaic_p > 0 and rng.random() < self.augment.mosaic_p:
            others = rng.integers(0, len(self.items), size=3)
            parts = [(canvas, lab)] + [augment_sample(self.images[j], self.labels[j], self.input_size,
                                                      self.pads[j], self.augment, rng) for j in others]
            canvas, lab = mosaic(parts, self.input_size, rng)
        if self.augment is not None and self.augment.copy_paste_p > 0 and rng.random() < self.augment.copy_paste_p:
            others = rng.integers(0, len(self.items), size=self.augment.copy_paste_max)
            canvas, lab = copy_paste(canvas, lab, _Samples(self.images, self.labels, others), self.augment, rng)
        seq, frame = self.items[i]
        return {
            "image": torch.from_numpy(np.ascontiguousarray(canvas.transpose(2, 0, 1))),   # numpy: cheaper
            **lab.tensors(),
            "seq": seq,
            "frame": frame,
        }


def build_frame_dataset(sequences, mode: str, input_size=DEFAULT_INPUT_SIZE, points_dir=None,
                        pseudo_dir=None, frame_range=None, augment: Augment | None = None,
                        seed: int = 0, include_empty: bool = False, progress: bool = True,
                        cache_frames: bool = True) -> FrameDataset:
    """Training frames of ``sequences`` in label ``mode`` (``points`` or ``box``).

    ``frame_range`` ``(first, last)`` keeps those frames (1-based, inclusive). A frame is a
    sample when it has at least one label (``include_empty`` also keeps the unlabelled frames
    of the range: all background). With ``cache_frames`` frames are decoded once, resized by
    the letterbox scale and kept in memory; without, each sample is read from disk when drawn
    (:class:`LazyFrames`). Identity classes are contiguous over (sequence, track id) pairs.
    """
    input_size = check_input_size(input_size)
    frame_range = parse_frame_range(frame_range) if frame_range is not None else None
    seqs = list(sequences)
    if not seqs:
        raise PstrackError("no training sequences")
    all_labels = {s.name: sequence_labels(s, mode, points_dir, pseudo_dir, frame_range) for s in seqs}
    classes = identity_classes(all_labels)
    items, images, labels, pads, scales = [], [], [], [], []
    total = 0
    plan = []
    for s in seqs:
        frames = sorted(all_labels[s.name])
        if include_empty:
            frames = [k for k in s.frame_numbers if frame_range is None or frame_range[0] <= k <= frame_range[1]]
        plan.append((s, frames))
        total += len(frames)
    if total == 0:
        raise PstrackError(f"no labelled frames to train on ({mode} labels"
                           + (f", frames {frame_range[0]}-{frame_range[1]}" if frame_range else "") + ")")
    if not cache_frames:
        images = LazyFrames()
    bar = progress_bar(total=total, desc="caching frames" if cache_frames else "indexing frames", unit="frame",
                       disable=not progress, leave=False)
    empty = FrameLabels(np.zeros((0, 2), np.float32), np.zeros(0, np.int64),
                        np.zeros((0, 4), np.float32), np.zeros(0, np.float32))
    for s, frames in plan:
        view = _uncached(s) if cache_frames else s
        scale, pad, size = letterbox_params(s.width, s.height, input_size)
        for k in frames:
            lab = all_labels[s.name].get(k, empty)
            cls = np.array([classes.get((s.name, int(i)), -1) for i in lab.ids], np.int64)
            lab = FrameLabels(lab.points, cls, lab.boxes, lab.box_scores).scaled(scale)
            items.append((s.name, k))
            if cache_frames:
                images.append(resize_frame(view.frame(k), size))
            else:
                images.append(view, k, size)
            labels.append(lab)
            pads.append(pad)
            scales.append(scale)
            bar.update()
        if cache_frames and hasattr(view.source, "close"):
            view.source.close()
    bar.close()
    return FrameDataset(input_size, items, images, labels, pads, scales, classes, augment, seed)


def collate_frames(samples: list[dict]) -> tuple[torch.Tensor, list[dict], list[tuple[str, int]]]:
    """Batch samples: ``(images uint8 (B, 3, H, W), targets, [(seq, frame), ...])`` where each
    target holds ``points``, ``ids``, ``boxes``, ``box_scores`` (input pixels)."""
    images = torch.stack([s["image"] for s in samples])
    targets = [{k: s[k] for k in ("points", "ids", "boxes", "box_scores")} for s in samples]
    return images, targets, [(s["seq"], s["frame"]) for s in samples]


# -- clips (the query-based arm) -----------------------------------------------------------
@dataclass
class ClipDataset(torch.utils.data.Dataset):
    """Training clips: ``clip_length`` frames of one sequence at a random interval.

    Build it with :func:`build_clip_dataset`. The frames, labels and identity classes are
    those of a :class:`FrameDataset` (``frames``), whose samples of each sequence, in
    frame order, are the clip's candidates (the labelled frames, or all frames of the range
    with ``include_empty``). Clip ``i`` starts at candidate ``starts[i] = (sequence,
    position)``; its interval is drawn from ``1..max_interval`` (lowered where the sequence
    is too short) and the start moved back when the clip would run past the last frame.

    ``dataset[i]`` is a dict: ``images`` uint8 ``(T, 3, H, W)`` RGB, ``targets`` a list of
    ``T`` dicts as :class:`FrameDataset` gives them (``points``, ``ids`` = identity classes,
    the same for the same object in every frame, ``boxes`` xyxy, ``box_scores``; pixels of
    the input canvas), ``seq`` and ``frames`` (the frame numbers). One augmentation draw
    (zoom, crop, flip, colour) is applied to every frame of a clip, from ``(seed, epoch,
    i)`` (call :meth:`set_epoch` each epoch).
    """

    frames: FrameDataset = field(repr=False)
    clip_length: int
    max_interval: int
    sequences: list[list[int]] = field(repr=False)   # per sequence: sample indices of frames
    starts: list[tuple[int, int]] = field(repr=False)  # (sequence index, position) per clip

    def __len__(self) -> int:
        return len(self.starts)

    @property
    def num_ids(self) -> int:
        """Number of identity classes."""
        return self.frames.num_ids

    @property
    def epoch(self) -> int:
        return self.frames.epoch

    def set_epoch(self, epoch: int) -> None:
        self.frames.set_epoch(epoch)

    def clip_indices(self, i: int, rng: np.random.Generator) -> list[int]:
        """The :class:`FrameDataset` sample indices of clip ``i`` (draws its interval from ``rng``)."""
        s, pos = self.starts[i]
        idx = self.sequences[s]
        n, t = len(idx), self.clip_length
        if t == 1:
            return [idx[pos]]
        top = max(1, min(self.max_interval, (n - 1) // (t - 1)))
        interval = int(rng.integers(1, top + 1))
        start = min(pos, n - 1 - (t - 1) * interval)
        return [idx[start + j * interval] for j in range(t)]

    def __getitem__(self, i: int) -> dict:
        fd = self.frames
        key = [fd.seed, fd.epoch, int(i)]
        picks = self.clip_indices(i, np.random.default_rng(key + [0]))
        canvases, targets = [], []
        for p in picks:
            # a fresh generator in the same state per frame: the same augmentation draw
            canvas, lab = augment_sample(fd.images[p], fd.labels[p], fd.input_size, fd.pads[p],
                                         fd.augment, np.random.default_rng(key + [1]))
            canvases.append(canvas.transpose(2, 0, 1))
            targets.append(lab.tensors())
        return {"images": torch.from_numpy(np.ascontiguousarray(np.stack(canvases))),
                "targets": targets, "seq": fd.items[picks[0]][0],
                "frames": [fd.items[p][1] for p in picks]}


def build_clip_dataset(sequences, mode: str, input_size=DEFAULT_INPUT_SIZE, points_dir=None,
                       pseudo_dir=None, frame_range=None, augment: Augment | None = None,
                       seed: int = 0, clip_length: int = 30, max_interval: int = 4,
                       include_empty: bool = False, progress: bool = True,
                       cache_frames: bool = True) -> ClipDataset:
    """Training clips of ``sequences`` in label ``mode`` (``points`` or ``box``): the frames of
    :func:`build_frame_dataset` (same arguments; ``points`` mode reads only the points and
    pseudo-box files) grouped by sequence, one clip starting at each candidate frame from
    which ``clip_length`` consecutive candidates remain. ``max_interval`` (>= 1): clip frames
    are ``1..max_interval`` candidates apart. A sequence with fewer than ``clip_length``
    candidates gives no clip (a warning); none at all is an error."""
    clip_length, max_interval = int(clip_length), int(max_interval)
    if clip_length < 1 or max_interval < 1:
        raise PstrackError(f"clip_length and max_interval must be >= 1, got {clip_length}, {max_interval}")
    frames = build_frame_dataset(sequences, mode, input_size, points_dir, pseudo_dir, frame_range,
                                 augment, seed, include_empty, progress, cache_frames)
    by_seq: dict[str, list[tuple[int, int]]] = {}
    for i, (name, k) in enumerate(frames.items):
        by_seq.setdefault(name, []).append((k, i))
    groups, starts, short = [], [], []
    for name in sorted(by_seq):
        idx = [i for _, i in sorted(by_seq[name])]
        if len(idx) < clip_length:
            short.append(f"{name} ({len(idx)})")
            continue
        starts += [(len(groups), p) for p in range(len(idx) - clip_length + 1)]
        groups.append(idx)
    if short:
        warn(f"sequences with fewer than clip_length={clip_length} training frames give no clips: "
             + ", ".join(short))
    if not starts:
        raise PstrackError(f"no sequence has clip_length={clip_length} training frames")
    return ClipDataset(frames, clip_length, max_interval, groups, starts)


def collate_clips(samples: list[dict]) -> tuple[torch.Tensor, list[list[dict]], list[tuple[str, list[int]]]]:
    """Batch clips: ``(images uint8 (B, T, 3, H, W), targets [B][T], [(seq, frames), ...])``;
    targets as in :func:`collate_frames` (input pixels)."""
    images = torch.stack([s["images"] for s in samples])
    return images, [s["targets"] for s in samples], [(s["seq"], s["frames"]) for s in samples]
