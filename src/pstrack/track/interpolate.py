"""Filling short gaps inside a track: linear interpolation between the frames where it was seen.

An associator keeps a lost track alive for a while (BYTE's ``track_buffer``, SORT's
``lost_track_buffer``) and gives it back its ID when a detection matches it again, but
writes no box for the frames in between: a person walking behind another one is missed
there though the tracker knows who they are. :func:`fill_track_gaps` writes those frames,
the box moving linearly from the last box before the gap to the first one after it: an
offline step over a sequence's finished tracks (it needs the box after the gap), as
ByteTrack's and OC-SORT's published MOT17 results use. Gaps longer than ``max_gap`` frames
stay empty; a track's frames before its first box and after its last are never guessed.

Boxes are xyxy pixels, frames 1-based.
"""

from __future__ import annotations

import numpy as np

# the longest gap filled by the pipeline, ``pstrack track`` and ``bench/pets.py`` unless told
# otherwise (frames). Chosen on PETS09-S2L1's validation frames 318-397 by the three seeds of
# the 16-epoch recipe, both label modes, with the associator chosen under each value: mean
# validation HOTA 67.2 (no filling), 68.5 (5), 68.7 (10), 68.8 (20), 68.8 (40; the smaller
# kept), a rule written down before any scored frame was tracked with it. On synthetic
# footage no choice saw, 20 frames raised HOTA by 0.8 (BYTE) and 2.3 (SORT) (docs/results.md).
DEFAULT_MAX_GAP = 20


def fill_track_gaps(frame: np.ndarray, ids: np.ndarray, xyxy: np.ndarray, scores: np.ndarray,
                    max_gap: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fill every gap of at most ``max_gap`` missing frames inside one track.

    Args:
        frame, ids, scores: ``(N,)`` one row per track box (frame 1-based, any order).
        xyxy: ``(N, 4)`` boxes, pixels.
        max_gap: longest run of missing frames that is filled (0: none).

    Returns ``(frame, ids, xyxy, scores)`` with the filled rows added, sorted by frame then
    ID; a filled row's box and score are interpolated linearly between the rows either side
    of its gap. Rows given keep their values. Raises ``ValueError`` for a negative
    ``max_gap`` or two boxes of one ID in one frame."""
    if max_gap < 0:
        raise ValueError(f"max_gap must be >= 0 frames, got {max_gap}")
    frame = np.asarray(frame, np.int64)
    ids = np.asarray(ids, np.int64)
    xyxy = np.asarray(xyxy, np.float32).reshape(-1, 4)
    scores = np.asarray(scores, np.float32)
    order = np.lexsort((frame, ids))                  # by ID, then frame
    f, i, b, s = frame[order], ids[order], xyxy[order], scores[order]
    same = i[1:] == i[:-1]
    step = f[1:] - f[:-1]
    if np.any(same & (step == 0)):
        k = int(np.flatnonzero(same & (step == 0))[0])
        raise ValueError(f"track {int(i[k])} has two boxes in frame {int(f[k])}")
    gaps = np.flatnonzero(same & (step > 1) & (step - 1 <= max_gap))
    new = []
    for k in gaps:
        missing = np.arange(f[k] + 1, f[k + 1])
        t = ((missing - f[k]) / (f[k + 1] - f[k])).astype(np.float32)[:, None]
        new.append((missing, np.full(len(missing), i[k]), b[k] + t * (b[k + 1] - b[k]),
                    s[k] + t[:, 0] * (s[k + 1] - s[k])))
    if new:
        f = np.concatenate([f, *(n[0] for n in new)])
        i = np.concatenate([i, *(n[1] for n in new)])
        b = np.concatenate([b, *(n[2] for n in new)]).astype(np.float32)
        s = np.concatenate([s, *(n[3] for n in new)]).astype(np.float32)
    out = np.lexsort((i, f))                          # by frame, then ID
    return f[out], i[out], b[out], s[out]
