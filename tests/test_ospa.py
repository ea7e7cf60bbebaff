"""Track-level OSPA (OSPA^(2)) on cases worked out by hand, and against a slow loop-and-
permutation version of the definition on random cases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pstrack.boxes import iou_matrix
from pstrack.eval.ospa import track_ospa

# Boxes are xyxy pixels. A and A shifted right by 5 px overlap in a 5x10 strip:
# IoU = 50 / (100 + 100 - 50) = 1/3, so the per-frame distance 1 - IoU is 2/3.
A = [0, 0, 10, 10]
A5 = [5, 0, 15, 10]
B = [100, 0, 110, 10]        # far from A: IoU 0 with A, A5
B5 = [105, 0, 115, 10]       # B shifted by 5: IoU 1/3 with B
C = [300, 300, 320, 340]


def tracks(*specs):
    """Rows (frame, id, box) from ``(id, box, frames)`` triples."""
    f, i, b = [], [], []
    for tid, box, frames in specs:
        for k in frames:
            f.append(k)
            i.append(tid)
            b.append(box)
    return np.array(f, int), np.array(i, int), np.array(b, float).reshape(-1, 4)


def ospa(x, y, **kw):
    return track_ospa(*x, *y, **kw)


F4 = range(1, 5)


def test_identical_sets_are_at_distance_zero():
    # Same boxes on the same frames; the ids differ (OSPA matches tracks, not labels).
    x = tracks((1, A, F4), (2, B, range(2, 4)))
    y = tracks((7, B, range(2, 4)), (9, A, F4))
    r = ospa(x, y)
    assert r == {"OSPA": 0.0, "OSPA_LOC": 0.0, "OSPA_CARD": 0.0}


@pytest.mark.parametrize("c,p", [(1.0, 1.0), (0.7, 2.0)])
def test_one_empty_set_is_at_distance_c(c, p):
    # n = 2, m = 0: ((0 + c^p * 2) / 2)^(1/p) = c, all of it cardinality.
    x = tracks((1, A, F4), (2, B, F4))
    empty = tracks()
    for r in (ospa(x, empty, c=c, p=p), ospa(empty, x, c=c, p=p)):
        assert r["OSPA"] == pytest.approx(c) and r["OSPA_CARD"] == pytest.approx(c)
        assert r["OSPA_LOC"] == 0.0
    assert ospa(empty, empty)["OSPA"] == 0.0


def test_shifted_tracks_give_one_minus_iou():
    # Both tracks shifted by 5 px on every frame: each track pair is at 2/3 (mean of
    # 2/3 over 4 frames); both pairs match, so OSPA = 2/3 for p = 1 and for p = 2
    # (sqrt((4/9 + 4/9) / 2) = 2/3), no cardinality part.
    x = tracks((1, A, F4), (2, B, F4))
    y = tracks((1, A5, F4), (2, B5, F4))
    for p in (1.0, 2.0):
        r = ospa(x, y, p=p)
        assert r["OSPA"] == pytest.approx(2 / 3)
        assert r["OSPA_LOC"] == pytest.approx(2 / 3) and r["OSPA_CARD"] == 0.0
    # A cutoff below the box distance caps each frame at c: min(0.5, 2/3) = 0.5.
    assert ospa(x, y, c=0.5)["OSPA"] == pytest.approx(0.5)


def test_track_present_in_half_the_frames():
    # gt on frames 1-4, prediction exact on frames 1-2 only: frames 3, 4 cost c each,
    # d = (0 + 0 + c + c) / 4 = c / 2.
    x = tracks((1, A, F4))
    y = tracks((5, A, [1, 2]))
    assert ospa(x, y)["OSPA"] == pytest.approx(0.5)
    assert ospa(x, y, c=0.8)["OSPA"] == pytest.approx(0.4)
    # Prediction on frames 3-6 (exact where both exist): union = 6 frames, 4 of them
    # with only one track -> d = 4 * 1 / 6 = 2/3.
    y = tracks((5, A, range(3, 7)))
    assert ospa(x, y)["OSPA"] == pytest.approx(2 / 3)


def test_cardinality_mismatch():
    # One gt track, two predicted: one exact, one elsewhere. m = 1, n = 2:
    # p = 1: (0 + 1 * 1) / 2 = 0.5, all cardinality; p = 2: sqrt(1 / 2).
    x = tracks((1, A, F4))
    y = tracks((1, A, F4), (2, C, F4))
    r = ospa(x, y)
    assert (r["OSPA"], r["OSPA_LOC"], r["OSPA_CARD"]) == pytest.approx((0.5, 0.0, 0.5))
    assert ospa(y, x, p=2)["OSPA"] == pytest.approx(math.sqrt(0.5))
    # Two gt tracks (A exact: 0; B shifted: 2/3) against three predictions (+ C):
    # p = 1: (0 + 2/3 + 1) / 3 = 5/9 = loc 2/9 + card 1/3;
    # p = 2: sqrt((0 + 4/9 + 1) / 3) = sqrt(13/27), loc sqrt(4/27), card sqrt(1/3).
    x = tracks((1, A, F4), (2, B, F4))
    y = tracks((1, A, F4), (2, B5, F4), (3, C, F4))
    r = ospa(x, y)
    assert (r["OSPA"], r["OSPA_LOC"], r["OSPA_CARD"]) == pytest.approx((5 / 9, 2 / 9, 1 / 3))
    r = ospa(x, y, p=2)
    assert (r["OSPA"], r["OSPA_LOC"], r["OSPA_CARD"]) == pytest.approx(
        (math.sqrt(13 / 27), math.sqrt(4 / 27), math.sqrt(1 / 3)))


def test_assignment_minimises_the_sum_of_d_to_the_p():
    # x1 = A, x2 = A shifted +5; y1 = A, y2 = A shifted -5 (all on frames 1-4):
    # d(x1, y1) = 0, d(x1, y2) = d(x2, y1) = 2/3, d(x2, y2) = 1 (10 px apart, IoU 0).
    # p = 1: {x1-y1, x2-y2} costs 0 + 1 = 1 < 2/3 + 2/3, OSPA = 1/2.
    # p = 2: {x1-y2, x2-y1} costs 4/9 + 4/9 = 8/9 < 0 + 1 (the greedy pick of the
    # closest pair first would pay 1), OSPA = sqrt((8/9) / 2) = 2/3.
    x = tracks((1, A, F4), (2, A5, F4))
    y = tracks((1, A, F4), (2, [-5, 0, 5, 10], F4))
    assert ospa(x, y)["OSPA"] == pytest.approx(0.5)
    assert ospa(x, y, p=2)["OSPA"] == pytest.approx(2 / 3)


def _slow_ospa2(x, y, c, p):
    """The definition, literally: per-track dicts, loops over frames, permutations."""
    def as_tracks(rows):
        out = {}
        for f, i, b in zip(*rows):
            out.setdefault(int(i), {})[int(f)] = b
        return list(out.values())

    X, Y = as_tracks(x), as_tracks(y)
    if len(X) > len(Y):
        X, Y = Y, X
    m, n = len(X), len(Y)
    if n == 0:
        return 0.0

    def d(tx, ty):
        frames = set(tx) | set(ty)
        tot = 0.0
        for f in frames:
            if f in tx and f in ty:
                tot += min(c, 1 - float(iou_matrix(tx[f][None], ty[f][None])[0, 0]))
            else:
                tot += c
        return tot / len(frames)

    best = min(sum(d(X[i], Y[j]) ** p for i, j in enumerate(perm))
               for perm in itertools.permutations(range(n), m))
    return ((best + c ** p * (n - m)) / n) ** (1 / p)


@pytest.mark.parametrize("seed", range(4))
def test_matches_the_definition_on_random_sets(seed):
    rng = np.random.default_rng(seed)

    def random_tracks(k):
        rows = []
        for tid in range(k):
            start = rng.integers(1, 6)
            length = rng.integers(1, 6)
            xy = rng.uniform(0, 30, 2)
            for f in range(start, start + length):
                if rng.random() < 0.8:
                    xy = xy + rng.normal(0, 3, 2)
                    wh = rng.uniform(5, 15, 2)
                    rows.append((f, tid * 3 + 1, [*xy, *(xy + wh)]))
        if not rows:
            return tracks()
        f, i, b = zip(*rows)
        return np.array(f), np.array(i), np.array(b)

    x, y = random_tracks(rng.integers(1, 5)), random_tracks(rng.integers(1, 5))
    for c, p in ((1.0, 1.0), (0.6, 2.0)):
        assert ospa(x, y, c=c, p=p)["OSPA"] == pytest.approx(_slow_ospa2(x, y, c, p), abs=1e-6)


def test_bad_parameters_and_duplicate_ids():
    x = tracks((1, A, F4))
    with pytest.raises(ValueError, match="cutoff"):
        ospa(x, x, c=0)
    with pytest.raises(ValueError, match="order"):
        ospa(x, x, p=0.5)
    dup = tracks((1, A, F4), (1, B, [2]))
    with pytest.raises(ValueError, match="twice"):
        ospa(dup, x)
