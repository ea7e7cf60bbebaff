"""Across machines: ``--shard I/N`` splits by whole sequences, ``pstrack pseudo --merge``
gives the bytes of one unsharded run, ``pstrack track --shard`` tracks disjoint subsets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.data.shards import assign_shards, parse_shard, select_shard
from pstrack.errors import PstrackError
from pstrack.labels.points import synthesize_points, write_points


def test_parse_shard():
    assert parse_shard("2/4") == (2, 4) and parse_shard(None) is None and parse_shard("") is None
    assert parse_shard("auto", {"SLURM_ARRAY_TASK_ID": "5", "SLURM_ARRAY_TASK_MIN": "1",
                                "SLURM_ARRAY_TASK_COUNT": "8"}) == (4, 8)
    assert parse_shard("auto", {"RANK": "1", "WORLD_SIZE": "2"}) == (1, 2)
    for bad in ("4/4", "-1/2", "1", "a/b", "0/0"):
        with pytest.raises(PstrackError, match="shard"):
            parse_shard(bad)
    with pytest.raises(PstrackError, match="SLURM_ARRAY_TASK_ID"):
        parse_shard("auto", {})


def test_assignment_is_disjoint_covering_and_balanced():
    weights = {"a": 10, "b": 9, "c": 1, "d": 1, "e": 8, "f": 2}
    owner = assign_shards(weights, 3)
    assert owner == assign_shards(dict(reversed(list(weights.items()))), 3)   # order-free
    loads = [sum(w for n, w in weights.items() if owner[n] == k) for k in range(3)]
    assert sorted(loads) == [10, 10, 11]
    assert owner["a"] == 0 and owner["b"] == 1 and owner["e"] == 2

    class S:
        def __init__(self, name, length):
            self.name, self.length = name, length

    seqs = [S(n, w) for n, w in weights.items()]
    parts = [select_shard(seqs, (k, 4)) for k in range(4)]
    names = [s.name for p in parts for s in p]
    assert sorted(names) == sorted(weights) and len(names) == len(set(names))
    assert select_shard(seqs, None) == seqs and select_shard(seqs[:1], (1, 2)) == []


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from pstrack.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("shard_data")
    generate_dataset(root / "data", num_seqs=3, num_frames=6, num_objects=2, seed=5, width=96, height=80)
    for s in find_sequences(root / "data"):
        write_points(root / "points" / f"{s.name}.txt", synthesize_points(read_gt(s), s.width, s.height))
    return root


def tree(folder):
    """Every file a pseudo run leaves in ``folder`` (not the shards, not the lock), as bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and "shards" not in p.relative_to(folder).parts and p.name != ".pstrack.lock"}


def test_pseudo_shards_merge_to_the_bytes_of_one_run(dataset, tmp_path):
    args = ["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"), "--quiet"]
    assert main(args + ["--out", str(tmp_path / "one")]) == 0
    sharded = tmp_path / "sharded"
    assert main(args + ["--out", str(sharded), "--shard", "0/2"]) == 0
    assert main(args + ["--out", str(sharded), "--shard", "1/2"]) == 0
    done = {p.name for k in (0, 1) for p in (sharded / "shards" / f"{k}-of-2").glob("*.txt")}
    per = [{p.name for p in (sharded / "shards" / f"{k}-of-2").glob("*.txt")} for k in (0, 1)]
    assert per[0] and per[1] and not per[0] & per[1] and len(done) == 3
    assert main(["pseudo", "--out", str(sharded), "--merge"]) == 0
    one, merged = tree(tmp_path / "one"), tree(sharded)
    assert sorted(one) == sorted(merged) and len(one) == 3 + 3 + 1     # boxes, records, config
    for name in one:        # config.yaml names its own folder (out:), so that line differs
        want = one[name].replace(str(tmp_path / "one").encode(), str(sharded).encode())
        assert merged[name] == want, name
    # merging again is a no-op; a file that differs is refused, --overwrite replaces it
    assert main(["pseudo", "--out", str(sharded), "--merge"]) == 0
    victim = min(per[0])
    (sharded / victim).write_text("1,1,0,0,1,1,0.5,0.5,0.5\n")
    assert main(["pseudo", "--out", str(sharded), "--merge"]) == 2
    assert main(["pseudo", "--out", str(sharded), "--merge", "--overwrite"]) == 0
    assert (sharded / victim).read_bytes() == one[victim]


def test_merge_refuses_missing_or_unfinished_or_mixed_shards(dataset, tmp_path):
    from pstrack.pseudo.shards import merge_shards

    args = ["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"), "--quiet"]
    out = tmp_path / "out"
    with pytest.raises(PstrackError, match="no shard folders"):
        merge_shards(out)
    assert main(args + ["--out", str(out), "--shard", "0/2"]) == 0
    with pytest.raises(PstrackError, match=r"shard\(s\) 1/2 never ran"):
        merge_shards(out)
    assert main(args + ["--out", str(out), "--shard", "1/2", "--no-negatives"]) == 0
    with pytest.raises(PstrackError, match="other settings.*negatives"):
        merge_shards(out)
    assert main(args + ["--out", str(out), "--shard", "1/2", "--overwrite"]) == 0
    one = next((out / "shards" / "1-of-2").glob("*.txt"))
    one.unlink()
    with pytest.raises(PstrackError, match=f"shard 1/2 has no pseudo boxes for '{one.stem}'"):
        merge_shards(out)
    assert main(args + ["--out", str(out), "--shard", "1/2"]) == 0     # the shard resumes
    assert len(merge_shards(out)) == 3


def test_track_shards_are_disjoint_and_equal_the_whole_run(dataset, tmp_path):
    from helpers import firing_dense_run

    run = firing_dense_run(tmp_path / "run")
    base = ["track", "--run", str(run), "--data", str(dataset / "data"), "--device", "cpu"]
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        assert main(base + ["--out", str(tmp_path / "whole")]) == 0
        for k in range(2):
            assert main(base + ["--out", str(tmp_path / "sharded"), "--shard", f"{k}/2"]) == 0
        assert main(base + ["--out", str(tmp_path / "empty"), "--shard", "3/4"]) == 0
    finally:
        torch.set_num_threads(n)
    whole = {p.name: p.read_bytes() for p in (tmp_path / "whole").glob("*.txt")}
    sharded = {p.name: p.read_bytes() for p in (tmp_path / "sharded").glob("*.txt")}
    assert len(whole) == 3 and whole == sharded
    assert not (tmp_path / "empty").exists() or not list((tmp_path / "empty").glob("*.txt"))
    assert np.all([len(v) > 0 for v in whole.values()])
