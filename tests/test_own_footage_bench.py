"""bench/own_footage.py's click model: CVAT tracks keyed where a person appears, every K-th
frame after it and where they leave."""

from __future__ import annotations

import numpy as np
from helpers import load_bench


def test_each_visible_run_is_keyed_at_its_ends_and_every_k_frames():
    bench = load_bench("own_footage")
    # id 1 visible 5-27, id 2 visible 1-3 and again 10-12 (two tracks), id 3 one frame
    frames = np.r_[np.arange(5, 28), np.arange(1, 4), np.arange(10, 13), [30]]
    ids = np.r_[np.full(23, 1), np.full(6, 2), [3]]
    order = np.random.default_rng(0).permutation(len(frames))     # rows in any order
    keep = bench.track_keyframes(frames[order], ids[order], every=10)
    keyed = sorted((int(i), int(f)) for f, i in zip(frames[order][keep], ids[order][keep]))
    assert keyed == [(1, 5), (1, 15), (1, 25), (1, 27), (2, 1), (2, 3), (2, 10), (2, 12), (3, 30)]
