"""``pstrack pseudo`` / ``pseudo-eval`` / ``show pseudo``: files, no gt opened, resume,
workers, and the pseudo-box file reader."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from pstrack.cli import main
from pstrack.pseudo import labelling as pseudo_cmd
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError
from pstrack.labels.points import synthesize_points, write_points
from pstrack.labels.pseudo_boxes import PseudoTable, read_pseudo, write_pseudo
from pstrack.pseudo.labelling import PseudoConfig, pseudo_label


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from pstrack.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("pseudo_data")
    generate_dataset(root / "data", num_seqs=3, num_frames=10, num_objects=3, seed=3, width=160, height=128)
    for s in find_sequences(root / "data"):
        write_points(root / "points" / f"{s.name}.txt", synthesize_points(read_gt(s), s.width, s.height))
    return root


def files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.txt"))}


def test_pseudo_writes_files_and_config(dataset, tmp_path):
    out = tmp_path / "out"
    rc = main(["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"),
               "--out", str(out), "--quiet"])
    assert rc == 0
    assert (out / "config.yaml").is_file()
    names = sorted(s.name for s in find_sequences(dataset / "data"))
    assert sorted(files(out)) == [f"{n}.txt" for n in names]
    t = read_pseudo(out / f"{names[0]}.txt")
    pts = synthesize_points(read_gt(find_sequences(dataset / "data")[0]), 160, 128)
    assert len(t) == len(pts)                                   # one row per point
    assert all(len(line.split(",")) == 9 for line in (out / f"{names[0]}.txt").read_text().splitlines())
    assert np.all((t.score >= 0) & (t.score <= 1))
    # pseudo-eval prints and writes JSON
    rc = main(["pseudo-eval", "--data", str(dataset / "data"), "--pseudo", str(out), "--json", str(tmp_path / "q.json")])
    assert rc == 0
    q = json.loads((tmp_path / "q.json").read_text())
    assert set(q["sequences"]) == set(names)
    assert 0 <= q["overall"]["mean_iou"] <= 1 and q["overall"]["n_gt"] == sum(v["n_gt"] for v in q["sequences"].values())
    # show pseudo writes PNGs (and an mp4)
    rc = main(["show", "pseudo", "--data", str(dataset / "data"), "--pseudo", str(out), "--compare", str(out),
               "--points", str(dataset / "points"), "--out", str(tmp_path / "show"), "--max-frames", "2"])
    assert rc == 0
    assert len(list((tmp_path / "show").rglob("*.png"))) == 2 * len(names)
    rc = main(["show", "pseudo", "--data", str(dataset / "data"), "--pseudo", str(out),
               "--out", str(tmp_path / "vid"), "--format", "mp4", "--max-frames", "3"])
    assert rc == 0 and len(list((tmp_path / "vid").glob("*.mp4"))) == len(names)
    # a second run with another config into the same folder is refused
    rc = main(["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"),
               "--out", str(out), "--no-prior", "--quiet"])
    assert rc == 2


def test_no_gt_file_is_opened(dataset, tmp_path):
    copy = tmp_path / "nogt"
    shutil.copytree(dataset / "data", copy)
    for gt in copy.rglob("gt.txt"):
        gt.unlink()
    cfg = dict(points=str(dataset / "points"))
    pseudo_label(PseudoConfig(data=str(dataset / "data"), out=str(tmp_path / "a"), **cfg), progress=False)
    pseudo_label(PseudoConfig(data=str(copy), out=str(tmp_path / "b"), **cfg), progress=False)
    assert files(tmp_path / "a") == files(tmp_path / "b") and files(tmp_path / "a")


def test_resume_after_a_killed_run_gives_the_same_files(dataset, tmp_path, monkeypatch):
    base = dict(data=str(dataset / "data"), points=str(dataset / "points"))
    pseudo_label(PseudoConfig(out=str(tmp_path / "clean"), **base), progress=False)
    real = pseudo_cmd.process_sequence
    calls = []

    def dies_on_second(cfg, seq, *a, **k):
        calls.append(seq.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(cfg, seq, *a, **k)
    monkeypatch.setattr(pseudo_cmd, "process_sequence", dies_on_second)
    out = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        pseudo_label(PseudoConfig(out=str(out), **base), progress=False)
    first = out / f"{calls[0]}.txt"
    assert sorted(files(out)) == [first.name]               # nothing half-written
    assert not list(out.glob(".*tmp"))
    stamp = first.stat().st_mtime_ns
    monkeypatch.setattr(pseudo_cmd, "process_sequence", real)
    pseudo_label(PseudoConfig(out=str(out), workers=2, **base), progress=False)   # workers may differ
    assert first.stat().st_mtime_ns == stamp                 # not redone
    assert files(out) == files(tmp_path / "clean")


def test_workers_give_the_same_files(dataset, tmp_path):
    base = dict(data=str(dataset / "data"), points=str(dataset / "points"), mode="causal")
    pseudo_label(PseudoConfig(out=str(tmp_path / "one"), **base), progress=False)
    pseudo_label(PseudoConfig(out=str(tmp_path / "two"), workers=2, **base), progress=False)
    assert files(tmp_path / "one") == files(tmp_path / "two")


def test_missing_inputs_are_errors(dataset, tmp_path):
    with pytest.raises(PstrackError, match="--points"):
        pseudo_label(PseudoConfig(data=str(dataset / "data"), out=str(tmp_path / "x")))
    with pytest.raises(PstrackError, match="points file"):
        pseudo_label(PseudoConfig(data=str(dataset / "data"), points=str(tmp_path / "empty"), out=str(tmp_path / "x")))


def test_read_pseudo_round_trip_and_errors(tmp_path):
    t = PseudoTable.make([2, 1], [5, 3], [[1, 2, 3, 4], [5, 6, 7, 8]], [0.5, 0.0], [0.7, 0.0], [0.6, 0.0])
    write_pseudo(tmp_path / "s.txt", t)
    r = read_pseudo(tmp_path / "s.txt")
    np.testing.assert_array_equal(r.frame, [1, 2])
    np.testing.assert_allclose(r.xyxy[0], [5, 6, 12, 14])
    assert r.failed.tolist() == [True, False]
    (tmp_path / "bad.txt").write_text("1,1,0,0,5,5,0.5,0.5,0.5\n2,1,0,0,5,5,1.5,0.5,0.5\n")
    with pytest.raises(PstrackError, match=r"bad.txt:2"):
        read_pseudo(tmp_path / "bad.txt")
    (tmp_path / "short.txt").write_text("1,1,0,0,5,5,0.5\n")
    with pytest.raises(PstrackError, match=r"short.txt:1"):
        read_pseudo(tmp_path / "short.txt")
    (tmp_path / "dup.txt").write_text("1,1,0,0,5,5,0.5,0.5,0.5\n1,1,0,0,5,5,0.5,0.5,0.5\n")
    with pytest.raises(PstrackError, match=r"dup.txt:2"):
        read_pseudo(tmp_path / "dup.txt")


def test_click_noise_flags_reach_the_config(dataset, tmp_path):
    import yaml

    out = tmp_path / "out"
    rc = main(["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"),
               "--out", str(out), "--denoise", "on", "--click-noise-px", "4", "--quiet"])
    assert rc == 0
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["denoise"] == "on" and cfg["click_noise_px"] == 4.0
    with pytest.raises(SystemExit):
        main(["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"),
              "--out", str(out), "--denoise", "maybe"])
    assert main(["pseudo", "--data", str(dataset / "data"), "--points", str(dataset / "points"),
                 "--out", str(tmp_path / "o2"), "--click-noise-px", "-3", "--quiet"]) == 2


def test_show_refuses_a_folder_of_labels_or_an_input_as_out(dataset, tmp_path, capsys):
    """``show pseudo`` writes pictures only into a folder of its own, as every other writing
    command: not into a points folder (train would read its files) nor into an input."""
    clicks, pse = tmp_path / "clicks", tmp_path / "pse"
    assert main(["points", "--data", str(dataset / "data"), "--out", str(clicks)]) == 0
    assert main(["pseudo", "--data", str(dataset / "data"), "--points", str(clicks), "--out", str(pse),
                 "--quiet"]) == 0
    before = sorted(p.name for p in clicks.iterdir())
    args = ["show", "pseudo", "--data", str(dataset / "data"), "--pseudo", str(pse), "--max-frames", "1", "--out"]
    assert main(args + [str(clicks)]) == 2
    assert "this is a points folder, not a picture folder" in capsys.readouterr().err
    assert sorted(p.name for p in clicks.iterdir()) == before
    assert main(args + [str(dataset / "data")]) == 2
    assert "the output folder is the data folder" in capsys.readouterr().err
    assert main(args + [str(tmp_path / "pictures")]) == 0
    assert main(args + [str(tmp_path / "pictures")]) == 0              # its own folder again
    assert main(["points", "--data", str(dataset / "data"), "--out", str(tmp_path / "pictures")]) == 2
