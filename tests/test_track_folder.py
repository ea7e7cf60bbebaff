"""``pstrack track --out`` into a folder that already holds tracks: the same job again (or
another shard of it) writes beside them; another run, other data or other settings are
refused by name, and ``--overwrite`` replaces those tracks (no stale sequence left)."""

from __future__ import annotations

import pytest
import torch

from pstrack.cli import main


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    from helpers import firing_dense_run

    from pstrack.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("track_folder")
    generate_dataset(root / "data", num_seqs=2, num_frames=5, num_objects=2, seed=5, width=96, height=80)
    generate_dataset(root / "other", num_seqs=1, num_frames=5, num_objects=2, seed=6, width=96, height=80)
    firing_dense_run(root / "run")
    return root


def _track(job, out, *extra, data="data") -> int:
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return main(["track", "--run", str(job / "run"), "--data", str(job / data), "--device", "cpu",
                     "--out", str(out), *extra])
    finally:
        torch.set_num_threads(n)


def test_the_same_job_again_is_kept_and_another_is_refused(job, tmp_path, capsys):
    out = tmp_path / "tracks"
    assert _track(job, out) == 0
    first = {p.name: p.read_bytes() for p in out.glob("*.txt")}
    assert len(first) == 2
    assert _track(job, out) == 0                                       # the same command again
    assert {p.name: p.read_bytes() for p in out.glob("*.txt")} == first
    capsys.readouterr()
    assert _track(job, out, "--fill-gaps", "0") == 2
    err = capsys.readouterr().err
    assert "fill_gaps: 20 -> 0" in err and "--overwrite" in err
    assert _track(job, out, data="other") == 2                         # other data, same names
    assert "the content of frames" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.glob("*.txt")} == first   # nothing replaced
    assert _track(job, out, "--overwrite", data="other") == 0
    assert sorted(p.name for p in out.glob("*.txt")) == ["synth-001.txt"]  # no stale sequence


def test_tracks_without_a_record_are_not_replaced_silently(job, tmp_path, capsys):
    out = tmp_path / "tracks"
    out.mkdir()
    (out / "synth-001.txt").write_text("1,1,10,10,20,40,1,-1,-1,-1\n")    # another tool's tracks
    assert _track(job, out) == 2
    assert "without a record" in capsys.readouterr().err
    assert (out / "synth-001.txt").read_text() == "1,1,10,10,20,40,1,-1,-1,-1\n"
    assert _track(job, out, "--overwrite") == 0
    assert len(list(out.glob("*.txt"))) == 2
