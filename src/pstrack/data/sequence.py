"""Sequences: frames (from ``img1/`` or one video file) plus their MOTChallenge metadata.

A *sequence* is one of:
- a MOTChallenge folder with ``seqinfo.ini`` (frames in ``imDir`` with any zero padding
  and the extension ``imExt`` names, or in a single video file in the folder), and
  optionally ``gt/gt.txt``;
- a bare video file, or a folder of images (no labels), for tracking.

Frames are addressed by their 1-based number ``k`` and returned as RGB ``uint8`` arrays
``(height, width, 3)`` of the declared size. Video is decoded sequentially and decoded
frames are kept in a byte-bounded LRU cache, so random access does not reopen the file
per frame.
"""

from __future__ import annotations

import configparser
import functools
import itertools
import math
import os
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pstrack.errors import PstrackError, warn
from pstrack.fsutil import check_name

VIDEO_EXTS = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v", ".mpg", ".mpeg")
IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
SEQINFO_KEYS = ("name", "imDir", "frameRate", "seqLength", "imWidth", "imHeight", "imExt")


def _cache_budget_bytes() -> int:
    return int(float(os.environ.get("PSTRACK_FRAME_CACHE_MB", "2048")) * 2 ** 20)


class FrameCache:
    """LRU of decoded frames bounded by total bytes; keys are any hashable (the sequences
    share one process-wide cache keyed by ``(opened sequence, frame)``, :func:`shared_frame_cache`)."""

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self._items: OrderedDict = OrderedDict()
        self._bytes = 0

    @property
    def nbytes(self) -> int:
        """Bytes of the frames held now."""
        return self._bytes

    def get(self, k) -> np.ndarray | None:
        img = self._items.get(k)
        if img is not None:
            self._items.move_to_end(k)
        return img

    def put(self, k, img: np.ndarray) -> None:
        if img.nbytes > self.max_bytes or k in self._items:
            return
        self._items[k] = img
        self._bytes += img.nbytes
        while self._bytes > self.max_bytes:
            _, old = self._items.popitem(last=False)
            self._bytes -= old.nbytes

    def drop_owner(self, owner) -> None:
        """Forget the frames under keys ``(owner, frame)`` (a closed sequence's)."""
        for k in [k for k in self._items if isinstance(k, tuple) and k and k[0] == owner]:
            self._bytes -= self._items.pop(k).nbytes


_SHARED_CACHE: FrameCache | None = None
_OPENED = itertools.count()


def shared_frame_cache() -> FrameCache:
    """The one frame cache of this process (``PSTRACK_FRAME_CACHE_MB``, default 2048 MB, for
    all sequences together, however many are open)."""
    global _SHARED_CACHE
    if _SHARED_CACHE is None:
        _SHARED_CACHE = FrameCache(_cache_budget_bytes())
    return _SHARED_CACHE


def jpeg_is_whole(path: Path, tail: int = 64) -> bool:
    """Whether a JPEG file ends with its end-of-image marker (``FF D9``) within its last
    ``tail`` bytes (some writers pad after it); a cut-off file does not, and libjpeg
    decodes it with a grey tail and only a warning naming no file."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - tail))
            return b"\xff\xd9" in fh.read()
    except OSError:
        return False


class ImageFolderSource:
    """Frames stored one file each; frame number = the integer in the file name plus
    ``offset`` (1 for datasets that number their images from 0, e.g. JRDB)."""

    def __init__(self, folder: Path, ext: str | None = None, offset: int = 0):
        self.folder = folder
        exts = (ext.lower(),) if ext else IMAGE_EXTS
        files: dict[int, Path] = {}
        if folder.is_dir():
            for f in folder.iterdir():
                if f.suffix.lower() in exts and f.stem.isdigit():
                    files[int(f.stem) + offset] = f
            if not files and ext is None:
                # A plain folder of images with arbitrary names: number them in name order.
                names = sorted(f for f in folder.iterdir() if f.suffix.lower() in IMAGE_EXTS)
                files = {i + 1: f for i, f in enumerate(names)}
        self.files = dict(sorted(files.items()))

    def frame_numbers(self) -> list[int]:
        return list(self.files)

    def read(self, k: int) -> np.ndarray:
        path = self.files.get(k)
        if path is None:
            raise PstrackError(f"no image for frame {k}", self.folder)
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise PstrackError("unreadable frame image", path, frame=k)
        if path.suffix.lower() in (".jpg", ".jpeg") and not jpeg_is_whole(path):
            raise PstrackError("truncated JPEG: the file ends before its end marker (the decoder "
                               "would fill the rest grey)", path, frame=k)
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class NoFrames:
    """The frames source of a labels-only sequence (``seqinfo.ini`` and ``gt/gt.txt``, no
    images: TrackEval's ``data/gt/mot_challenge`` layout). Its frames are numbered
    ``1 .. seqLength`` but none can be read."""

    def __init__(self, folder: Path, length: int):
        self.folder = folder
        self.length = length

    def frame_numbers(self) -> list[int]:
        return []

    def read(self, k: int) -> np.ndarray:
        raise PstrackError(f"labels-only sequence: frame {k} has no image", self.folder, frame=k)


class VideoSource:
    """Frames of one video file; frame k is the k-th decoded frame (1-based)."""

    def __init__(self, path: Path):
        self.path = path
        self._cap = None
        self._next = 1          # frame number the open capture will decode next
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise PstrackError("unreadable video file", path)
        self.count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        ok, _ = cap.read()
        cap.release()
        if not ok:
            raise PstrackError("unreadable video file: no frame could be decoded", path)
        if self.count <= 0:
            raise PstrackError("video file reports no frame count", path)

    def frame_numbers(self) -> list[int]:
        return list(range(1, self.count + 1))

    def read_sequential(self, k: int, on_skip=None) -> np.ndarray:
        """Decode forward to frame k; frames passed on the way go to ``on_skip(j, img)``."""
        if k < 1 or k > self.count:
            raise PstrackError(f"no frame {k} in video (it has {self.count})", self.path)
        if self._cap is None or k < self._next:
            if self._cap is not None:
                self._cap.release()
            self._cap = cv2.VideoCapture(str(self.path))
            self._next = 1
        while True:
            ok, img = self._cap.read()
            if not ok or img is None:
                raise PstrackError("unreadable frame in video", self.path, frame=self._next)
            j = self._next
            self._next += 1
            rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            if j == k:
                return rgb
            if on_skip is not None:
                on_skip(j, rgb)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


@dataclass
class Sequence:
    """One sequence: its frames and metadata.

    Attributes:
        name: sequence name (seqinfo ``name`` or the folder/file stem).
        path: the sequence folder (or the video file / image folder itself).
        width, height: declared frame size in pixels.
        fps: frame rate (frames per second).
        length: number of frames (seqinfo ``seqLength``, or counted when unlabelled).
        gt_path: ``gt/gt.txt`` if the folder has one, else ``None`` (read it with
            :func:`pstrack.data.groundtruth.read_gt`).
    """

    name: str
    path: Path
    width: int
    height: int
    fps: float
    length: int
    gt_path: Path | None
    source: ImageFolderSource | VideoSource | NoFrames = field(repr=False)
    _cache: FrameCache = field(default=None, repr=False)

    def __post_init__(self):
        check_name(self.name, "sequence name", self.path)   # it names the files written for it
        if self._cache is None:
            self._cache = shared_frame_cache()
        self._frames = set(self.source.frame_numbers())
        # this object's part of the shared cache: a fresh key per opened sequence, so a
        # folder rewritten and opened again never gets the old frames
        self._key = (str(self.path), next(_OPENED))
        # nothing reads those frames once this object is gone: they leave the cache with it
        weakref.finalize(self, self._cache.drop_owner, self._key)

    # -- frames -----------------------------------------------------------------------
    @property
    def labels_only(self) -> bool:
        """True for a sequence opened without its frames (``frames_required=False``)."""
        return isinstance(self.source, NoFrames)

    @property
    def frame_numbers(self) -> list[int]:
        """1-based numbers of the frames that have an image, sorted."""
        return sorted(self._frames)

    @property
    def num_frames(self) -> int:
        """How many frames have an image."""
        return len(self._frames)

    def has_frame(self, k: int) -> bool:
        return k in self._frames

    def frame(self, k: int) -> np.ndarray:
        """Frame ``k`` (1-based) as RGB uint8 ``(height, width, 3)``."""
        img = self._cache.get((self._key, k))
        if img is not None:
            return img
        if k not in self._frames:
            raise PstrackError(f"frame {k} has no image (frames found: {self.num_frames})", self.path)
        if isinstance(self.source, VideoSource):
            img = self.source.read_sequential(
                k, on_skip=lambda j, im: self._cache.put((self._key, j), self._checked(im, j)))
        else:
            img = self.source.read(k)
        img = self._checked(img, k)
        self._cache.put((self._key, k), img)
        return img

    def _checked(self, img: np.ndarray, k: int) -> np.ndarray:
        if img.shape[:2] != (self.height, self.width):
            raise PstrackError(
                f"frame is {img.shape[1]}x{img.shape[0]} but seqinfo declares "
                f"{self.width}x{self.height}", self.path, frame=k)
        return img

    def __iter__(self):
        for k in self.frame_numbers:
            yield k, self.frame(k)

    # -- labels -----------------------------------------------------------------------
    def check_labelled_frames(self, frames: np.ndarray, lines: np.ndarray, path: Path, what: str) -> None:
        """Raise :class:`PstrackError` at the first label row whose frame has no image (for a
        labels-only sequence: whose frame lies outside ``1 .. seqLength``, TrackEval's check)."""
        frames = np.asarray(frames)
        if self.labels_only:
            bad = np.flatnonzero((frames < 1) | (frames > self.length))
            if len(bad):
                i = bad[0]
                raise PstrackError(f"{what} row labels frame {int(frames[i])}, outside the sequence's "
                                   f"frames 1..{self.length} (labels-only {self.path})", path,
                                   int(lines[i]))
            return
        known = np.fromiter(self._frames, dtype=np.int64, count=len(self._frames))
        missing = np.flatnonzero(~np.isin(frames, known))
        if len(missing):
            i = missing[0]
            raise PstrackError(f"{what} row labels frame {int(frames[i])}, which has no image "
                               f"in {self.path}", path, int(lines[i]))


    def check_labelled_boxes(self, frames: np.ndarray, xywh: np.ndarray, lines: np.ndarray, path: Path,
                             what: str, refuse: bool = True) -> None:
        """:meth:`check_labelled_frames`, then every box (top-left xywh pixels) must overlap
        the ``width x height`` frame (touching its edge counts): the first box wholly outside
        raises :class:`PstrackError` naming the line (with ``refuse=False`` a warning says how
        many there are: ground truth may hold such boxes)."""
        self.check_labelled_frames(frames, lines, path, what)
        b = np.asarray(xywh, np.float64).reshape(-1, 4)
        out = np.flatnonzero((b[:, 0] > self.width) | (b[:, 1] > self.height) |
                             (b[:, 0] + b[:, 2] < 0) | (b[:, 1] + b[:, 3] < 0))
        if not len(out):
            return
        i = out[0]
        msg = (f"{what} row: box ({b[i, 0]:g}, {b[i, 1]:g}, {b[i, 2]:g}, {b[i, 3]:g}) lies wholly outside the "
               f"{self.width}x{self.height} frame")
        if refuse:
            raise PstrackError(msg, path, int(lines[i]))
        warn(f"{path}:{int(lines[i])}: {msg} ({len(out)} such rows)")


def read_seqinfo(path: Path) -> dict[str, str]:
    """Read ``seqinfo.ini``; every key of :data:`SEQINFO_KEYS` must be present."""
    parser = configparser.ConfigParser(interpolation=None)
    parser.optionxform = str
    try:
        text = path.read_text()
        parser.read_string(text)
    except (configparser.Error, UnicodeDecodeError) as exc:
        raise PstrackError(f"malformed seqinfo.ini: {exc}".splitlines()[0], path) from None
    if "Sequence" not in parser:
        raise PstrackError("seqinfo.ini has no [Sequence] section", path)
    info = dict(parser["Sequence"])
    for key in SEQINFO_KEYS:
        if key not in info:
            raise PstrackError(f"seqinfo.ini is missing the key '{key}'", path)
    for key in ("seqLength", "imWidth", "imHeight"):
        try:
            value = int(info[key])
        except ValueError:
            raise PstrackError(f"seqinfo.ini key '{key}' is not an integer: {info[key]!r}", path,
                               _key_line(text, key)) from None
        if value < (0 if key == "seqLength" else 1) or value > 2 ** 31:
            raise PstrackError(f"seqinfo.ini key '{key}' is out of range: {info[key]!r}", path,
                               _key_line(text, key))
    try:
        rate = float(info["frameRate"])
    except ValueError:
        raise PstrackError(f"seqinfo.ini key 'frameRate' is not a number: {info['frameRate']!r}", path,
                           _key_line(text, "frameRate")) from None
    if not (math.isfinite(rate) and rate > 0):
        raise PstrackError(f"seqinfo.ini key 'frameRate' must be a positive number: {info['frameRate']!r}",
                           path, _key_line(text, "frameRate"))
    check_name(info["name"], "seqinfo.ini key 'name':", path, _key_line(text, "name"))
    return info


def _key_line(text: str, key: str) -> int | None:
    """1-based line of ``key = ...`` in an ini text (None if not found)."""
    for lineno, raw in enumerate(text.splitlines(), start=1):
        if raw.split("=", 1)[0].split(":", 1)[0].strip() == key:
            return lineno
    return None


def _video_in(folder: Path) -> Path | None:
    videos = sorted(f for f in folder.iterdir() if f.is_file() and f.suffix.lower() in VIDEO_EXTS)
    if len(videos) > 1:
        named = [v for v in videos if v.stem == folder.name]
        return named[0] if named else videos[0]
    return videos[0] if videos else None


def open_sequence(path: str | Path, frames_required: bool = True) -> Sequence:
    """Open one sequence: a MOTChallenge folder, a video file, or a folder of images.

    With ``frames_required=False`` a MOTChallenge folder whose frames are absent (only
    ``seqinfo.ini`` and ``gt/gt.txt``, as TrackEval's gt folders and the labels-only
    downloads hold) opens as a labels-only sequence (:attr:`Sequence.labels_only`), enough
    for scoring; reading one of its frames is an error."""
    path = Path(path)
    if not path.exists():
        raise PstrackError("no such file or folder", path)
    if path.is_file():
        if path.suffix.lower() not in VIDEO_EXTS:
            raise PstrackError(f"not a video file (known: {', '.join(VIDEO_EXTS)})", path)
        src = VideoSource(path)
        return Sequence(path.stem, path, src.size[0], src.size[1], src.fps or 30.0, src.count, None, src)
    seqinfo = path / "seqinfo.ini"
    if seqinfo.is_file():
        info = read_seqinfo(seqinfo)
        width, height, length = int(info["imWidth"]), int(info["imHeight"]), int(info["seqLength"])
        img_dir = path / info["imDir"]
        source: ImageFolderSource | VideoSource | NoFrames = ImageFolderSource(img_dir, info["imExt"])
        if not source.files:
            video = _video_in(path)
            if video is None and not frames_required:
                source = NoFrames(path, length)
            elif video is None:
                raise PstrackError(f"no frames: {info['imDir']}/ holds no '*{info['imExt']}' "
                                   "images and the folder holds no video file", path)
            else:
                source = VideoSource(video)
        gt = path / "gt" / "gt.txt"
        seq = Sequence(info["name"], path, width, height, float(info["frameRate"]), length,
                       gt if gt.is_file() else None, source)
        if seq.num_frames != length and not seq.labels_only:
            warn(f"{seqinfo}: seqLength={length} but {seq.num_frames} frames were found")
        return seq
    images = ImageFolderSource(path)
    if images.files:
        first = images.read(next(iter(images.files)))
        h, w = first.shape[:2]
        return Sequence(path.name, path, w, h, 30.0, len(images.files), None, images)
    raise PstrackError("not a sequence: no seqinfo.ini, video file or images", path)


def _is_sequence_dir(p: Path) -> bool:
    return p.is_dir() and (p / "seqinfo.ini").is_file()


def read_seqmap(path: Path) -> list[str]:
    """Sequence names of a MOTChallenge seqmap (first line ``name`` is a header)."""
    try:
        lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    except OSError as exc:
        raise PstrackError(f"cannot read seqmap: {exc}", path) from None
    if lines and lines[0].lower() == "name":
        lines = lines[1:]
    return [ln.split(",")[0] for ln in lines]


def find_sequences(root: str | Path, split: str | None = None,
                   seqmap: str | Path | None = None, frames_required: bool = True) -> list[Sequence]:
    """Every sequence under ``root``, sorted by name.

    ``root`` may be a sequence itself (folder, video file, image folder), a folder of
    sequences, or a dataset root laid out as ``<root>/<split>/<seq>/`` (DanceTrack,
    SportsMOT, MOT17), or a JRDB root (:mod:`pstrack.data.jrdb`; there ``split`` names
    the view: ``stitched``, the default, or a camera ``image_0`` ...). ``split`` picks one split; ``seqmap`` (a file, or the name of one
    in ``<root>/seqmaps/``) keeps only the sequences it lists. No sequence at all is an
    error naming ``root``. ``frames_required=False`` opens sequences without frames as
    labels-only ones (see :func:`open_sequence`).
    """
    opener = functools.partial(open_sequence, frames_required=frames_required)
    root = Path(root)
    if not root.exists():
        raise PstrackError("dataset root does not exist", root)
    from pstrack.data.jrdb import is_jrdb_root, jrdb_sequences

    if root.is_file() or _is_sequence_dir(root):
        seqs = [opener(root)]
    elif is_jrdb_root(root):
        seqs = jrdb_sequences(root, view=split, frames_required=frames_required)
    else:
        base = root / split if split else root
        if split and not base.is_dir():
            raise PstrackError(f"no split '{split}' under the dataset root", root)
        dirs = sorted(p for p in base.iterdir() if _is_sequence_dir(p))
        if not dirs:
            dirs = sorted(q for p in sorted(base.iterdir()) if p.is_dir() and p.name != "seqmaps"
                          for q in p.iterdir() if _is_sequence_dir(q))
        videos = [] if dirs else sorted(p for p in base.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_EXTS)
        if videos:                    # a folder of video files: one sequence each (the seqmap applies)
            seqs = [open_sequence(v) for v in videos]
        elif not dirs:
            if ImageFolderSource(base).files:
                return [open_sequence(base)]
            # a folder of image folders: one sequence each (the seqmap applies)
            seqs = [open_sequence(p) for p in sorted(base.iterdir()) if p.is_dir() and ImageFolderSource(p).files]
            if not seqs:
                raise PstrackError("empty dataset root: no sequence (seqinfo.ini, video or images) found", root)
        else:
            seqs = [opener(d) for d in dirs]
    if seqmap is not None:
        sm = Path(seqmap)
        if not sm.is_file():
            sm = root / "seqmaps" / (str(seqmap) if str(seqmap).endswith(".txt") else f"{seqmap}.txt")
        names = read_seqmap(sm)
        by_name = {s.name: s for s in seqs}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise PstrackError(f"seqmap lists sequences not found under {root}: {', '.join(missing)}", sm)
        seqs = [by_name[n] for n in names]
    names = [s.name for s in seqs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise PstrackError(f"several sequences are named {', '.join(sorted(dup))}; pick a split", root)
    return sorted(seqs, key=lambda s: s.name)
