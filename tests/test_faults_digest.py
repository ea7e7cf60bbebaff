"""Issue 34, class 3: a resume keeps only files that are still the ones it wrote (content
digest sealed into each record), a shard merge checks them too, a report is not written into
a folder another pstrack process is writing, and a size template is saved atomically."""

from __future__ import annotations

import fcntl
import json
import os

import numpy as np
import pytest

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError
from pstrack.labels.points import synthesize_points, write_points
from pstrack.locks import LOCK_NAME


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from pstrack.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("digest_data")
    generate_dataset(root / "data", num_seqs=2, num_frames=6, num_objects=2, seed=7, width=96, height=80)
    for s in find_sequences(root / "data"):
        write_points(root / "points" / f"{s.name}.txt", synthesize_points(read_gt(s), s.width, s.height))
    return root


def _pseudo(dataset, out, *extra) -> int:
    return main(["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"),
                 "--out", str(out), "--quiet", *extra])


def _edit(path) -> None:
    """Change one value of a pseudo-box file, keeping it a valid file."""
    rows = path.read_text().splitlines()
    f = rows[0].split(",")
    f[6] = "0.123"
    path.write_text("\n".join([",".join(f)] + rows[1:]) + "\n")


def test_resume_refuses_a_kept_file_changed_since_it_was_written(dataset, tmp_path, capsys):
    out = tmp_path / "pseudo"
    assert _pseudo(dataset, out) == 0
    victim = sorted(out.glob("*.txt"))[0]
    original = victim.read_bytes()
    _edit(victim)
    capsys.readouterr()
    assert _pseudo(dataset, out) == 2
    err = capsys.readouterr().err
    assert str(victim) in err and "changed after pstrack pseudo wrote it" in err
    assert _pseudo(dataset, out, "--overwrite") == 0
    assert victim.read_bytes() == original


def test_a_file_whose_digest_never_reached_its_record_is_redone(dataset, tmp_path):
    out = tmp_path / "pseudo"
    assert _pseudo(dataset, out) == 0
    victim = sorted(out.glob("*.txt"))[0]
    original = victim.read_bytes()
    record = out / "fingerprints" / f"{victim.stem}.json"
    rec = json.loads(record.read_text())
    assert set(rec) == {"settings", "inputs", "output"}
    del rec["output"]                              # as if stopped between the file and its seal
    record.write_text(json.dumps(rec))
    _edit(victim)
    assert _pseudo(dataset, out) == 0
    assert victim.read_bytes() == original
    assert "output" in json.loads(record.read_text())


def test_merge_refuses_a_shard_file_changed_after_it_was_written(dataset, tmp_path):
    from pstrack.pseudo.shards import merge_shards

    out = tmp_path / "sharded"
    for k in (0, 1):
        assert _pseudo(dataset, out, "--shard", f"{k}/2") == 0
    victim = next((out / "shards" / "0-of-2").glob("*.txt"))
    _edit(victim)
    with pytest.raises(PstrackError, match="changed after") as err:
        merge_shards(out)
    assert err.value.path == victim
    assert not list(out.glob("*.txt"))             # nothing merged


def test_a_report_waits_for_no_one_inside_a_folder_being_written(dataset, tmp_path, capsys):
    """eval / pseudo-eval --out inside a pstrack folder another process holds: refused at
    once, the folder untouched; the same report into a plain folder needs no lock file."""
    pseudo = tmp_path / "pseudo"
    assert _pseudo(dataset, pseudo) == 0
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.pt").write_bytes(b"")            # a training run folder (known by its model)
    fd = os.open(run / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)     # another process's training
        capsys.readouterr()
        assert main(["pseudo-eval", "--data", str(dataset / "data"), "--pseudo", str(pseudo),
                     "--json", str(run / "quality.json")]) == 2
        assert "another pstrack process is writing" in capsys.readouterr().err
        assert not (run / "quality.json").exists()
    finally:
        os.close(fd)
    plain = tmp_path / "reports"
    plain.mkdir()
    assert main(["pseudo-eval", "--data", str(dataset / "data"), "--pseudo", str(pseudo),
                 "--json", str(plain / "quality.json")]) == 0
    assert sorted(p.name for p in plain.iterdir()) == ["quality.json"]


def test_an_interrupted_size_template_save_keeps_the_old_file(tmp_path, monkeypatch):
    from pstrack.pseudo import size_template as st

    t = st.SizeTemplate(np.zeros(st.feature_size(), np.float32), 0.5)
    path = t.save(tmp_path / "size.npz")
    before = path.read_bytes()

    def cut_off(f, **arrays):
        f.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(st.np, "savez", cut_off)
    with pytest.raises(KeyboardInterrupt):
        st.SizeTemplate(np.ones(st.feature_size(), np.float32), 2.0).save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["size.npz"]
