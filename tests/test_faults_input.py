"""Untrusted input (issue 34): a name read from a file never becomes a path, a value that is
NaN, infinite or wrong for its frame is refused where it is read, and import / export never
lose or mix labels silently.

Every case runs the real command on tiny synthetic data and asserts exit status 2, one line
on stderr naming the file (and line), and that nothing was written outside ``--out`` (nor
the inputs changed). The annotation server's cases are in ``test_annotate_api.py``, the
formats' own (CVAT, Label Studio, CSV) in ``test_formats.py``.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
import yaml

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.data.synthetic import generate_dataset
from pstrack.errors import PstrackWarning
from pstrack.labels.points import synthesize_points, write_points
from test_faults import cli, fails, snapshot

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SEQ = "synth-001"
TRAIN_TINY = ["--epochs", "1", "--input-size", "64x64", "--batch-size", "4", "--threads", "1", "--quiet",
              "--no-augment"]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """Two 64x64 sequences of 6 frames, their points, pseudo boxes, tracks (the gt boxes)
    and a model trained one epoch."""
    root = tmp_path_factory.mktemp("untrusted")
    generate_dataset(root / "data", num_seqs=2, num_frames=6, num_objects=2, width=64, height=64, seed=1)
    (root / "tracks").mkdir()
    for s in find_sequences(root / "data"):
        gt = read_gt(s)
        write_points(root / "points" / f"{s.name}.txt", synthesize_points(gt, s.width, s.height))
        (root / "tracks" / f"{s.name}.txt").write_text("".join(
            f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},0.9,-1,-1,-1\n" for f, i, (x, y, w, h) in
            zip(gt.frame, gt.id, gt.xywh)))
    assert cli(["pseudo", "--data", root / "data", "--points", root / "points", "--out", root / "pseudo",
                "--quiet"]) == 0
    (root / "tiny.yaml").write_text(yaml.safe_dump({"model": {"head_channels": 8, "embed_dim": 4}}))
    assert cli(["train", "--data", root / "data", "--points", root / "points", "--pseudo", root / "pseudo",
                "--out", root / "run", "--config", root / "tiny.yaml", *TRAIN_TINY]) == 0
    return root


@pytest.fixture
def case(base, tmp_path):
    """A fresh copy of the inputs under ``tmp_path`` (the commands read and write there)."""
    for name in ("data", "points", "pseudo", "tracks"):
        shutil.copytree(base / name, tmp_path / name)
    return tmp_path


def command(case, base, name, out):
    """The argument list of command ``name`` on the copied inputs, writing to ``out``."""
    d, p, ps, t = case / "data", case / "points", case / "pseudo", case / "tracks"
    return {
        "points": ["points", "--data", d, "--out", out],
        "pseudo": ["pseudo", "--data", d, "--points", p, "--out", out, "--quiet"],
        "propagate": ["propagate", "--data", d, "--points", p, "--out", out],
        "track": ["track", "--run", base / "run", "--data", d, "--out", out],
        "eval": ["eval", "--data", d, "--tracks", t, "--json", out / "eval.json"],
        "pseudo-eval": ["pseudo-eval", "--data", d, "--pseudo", ps, "--json", out / "pe.json"],
        "export-pseudo": ["export", "--pseudo", ps, "--data", d, "--to", "mot", "--out", out],
        "export-tracks": ["export", "--tracks", t, "--data", d, "--to", "yolo", "--out", out, "--no-images"],
        "train": ["train", "--data", d, "--points", p, "--pseudo", ps, "--out", out, "--config",
                  base / "tiny.yaml", *TRAIN_TINY],
        "size-template": ["size-template", "--data", d, "--pseudo", ps, "--template", out / "t.json"],
        "show-pseudo": ["show", "pseudo", "--data", d, "--pseudo", ps, "--points", p, "--out", out],
    }[name]


def set_key(case, key, value, seq=SEQ) -> Path:
    ini = case / "data" / seq / "seqinfo.ini"
    ini.write_text("".join(f"{key}={value}\n" if ln.startswith(f"{key}=") else f"{ln}\n"
                           for ln in ini.read_text().splitlines()))
    return ini


def set_row(path: Path, row: str, index: int = 0) -> int:
    """Replace line ``index`` of ``path`` (0-based) by ``row``; returns its 1-based number."""
    lines = path.read_text().splitlines()
    lines[index] = row
    path.write_text("\n".join(lines) + "\n")
    return index + 1


def refused_and_nothing_outside(capsys, case, args, out, *words):
    """``fails`` and: no file anywhere under the case folder but inside ``out`` changed."""
    before = snapshot(case)
    line = fails(capsys, args, *words)
    after = snapshot(case)
    changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
    rel = str(out.relative_to(case))
    outside = sorted(k for k in changed if not (k == rel or k.startswith(rel + "/")))
    assert not outside, f"written outside --out: {outside}"
    return line


# -- class 1: a name read from a file never becomes a path --------------------------------

NAME_COMMANDS = ["points", "pseudo", "propagate", "track", "eval", "pseudo-eval", "export-pseudo", "train",
                 "size-template", "show-pseudo"]


@pytest.mark.parametrize("name_kind", ["dotdot", "absolute", "dot"])
@pytest.mark.parametrize("cmd", NAME_COMMANDS)
def test_1_a_sequence_name_with_a_path_is_refused_by_every_command(base, case, capsys, cmd, name_kind):
    target = case / "ABS"
    name = {"dotdot": "../../X", "absolute": str(target), "dot": ".."}[name_kind]
    ini = set_key(case, "name", name)
    out = case / "a" / "b" / "out"
    refused_and_nothing_outside(capsys, case, command(case, base, cmd, out), out, f"{ini}:2", repr(name))
    assert not list(case.rglob("X*")) and not list(case.glob("ABS*"))


def test_1_an_annotation_server_refuses_the_name_too(base, case):
    pytest.importorskip("fastapi")
    from pstrack.annotate.app import Session
    from pstrack.errors import PstrackError

    set_key(case, "name", "../escaped")
    with pytest.raises(PstrackError, match="seqinfo.ini key 'name'"):
        Session(case / "data", case / "pts", preview=False)
    assert not (case / "escaped.txt").exists() and not (case / "pts" / "escaped.json").exists()


def test_1_the_name_checker_refuses_each_kind(tmp_path):
    from pstrack.errors import PstrackError
    from pstrack.fsutil import check_name

    for bad in ("", ".", "..", "a/b", "/abs", "a\\b", "a\x00b", "tab\there", " lead", 7, None):
        with pytest.raises(PstrackError):
            check_name(bad, "sequence name", tmp_path / "f.ini", 3)
    for good in ("MOT17-02-FRCNN", "synth-001", "seq.v2", "été", "a..b"):
        assert check_name(good) == good


# -- class 6: NaN, infinity, the wrong type: one line naming the file and line -----------

NONFINITE = [
    ("points", "pseudo", "1,1,30.00,40.00,nan", "column 5"),
    ("points", "propagate", "1,1,30.00,40.00,inf", "column 5"),
    ("tracks", "eval", "1,1,23,30,15,21,nan,-1,-1,-1", "column 7"),
    ("tracks", "export-tracks", "1,1,23,30,15,21,inf,-1,-1,-1", "column 7"),
    ("gt", "eval", "1,1,23,30,15,21,1,1,inf", "column 9"),
    ("gt", "eval", "1,1,23,30,15,21,nan,1,1", "column 7"),
]


@pytest.mark.parametrize("what,cmd,row,col", NONFINITE)
def test_6_a_nan_or_infinity_in_any_column_is_refused(base, case, capsys, what, cmd, row, col):
    path = {"points": case / "points" / f"{SEQ}.txt", "tracks": case / "tracks" / f"{SEQ}.txt",
            "gt": case / "data" / SEQ / "gt" / "gt.txt"}[what]
    line = set_row(path, row)
    out = case / "out"
    refused_and_nothing_outside(capsys, case, command(case, base, cmd, out), out, f"{path}:{line}", col,
                                "non-finite")


@pytest.mark.parametrize("key,value", [("frameRate", "nan"), ("frameRate", "inf"), ("seqLength", "-1"),
                                       ("imWidth", "0")])
def test_6_seqinfo_values_out_of_range(base, case, capsys, key, value):
    ini = set_key(case, key, value)
    line = ini.read_text().splitlines().index(f"{key}={value}") + 1
    out = case / "out"
    refused_and_nothing_outside(capsys, case, command(case, base, "pseudo", out), out, f"{ini}:{line}", key)


def test_6_csv_import_with_nan_frame_or_huge_id(base, case, capsys):
    for row in ("nan,1,30,40", "1,1e30,30,40", "inf,1,30,40"):
        csv = case / "clicks.csv"
        csv.write_text(f"frame,id,x,y\n1,1,30,40\n{row}\n")
        out = case / "imported"
        refused_and_nothing_outside(capsys, case, ["import", "--from", "csv", csv, "--data", case / "data",
                                                   "--sequence", SEQ, "--out", out], out, f"{csv}:3")


# -- class 5: values that pass the type but are wrong for the frame ----------------------

def test_5_a_box_wholly_outside_the_frame_is_refused(base, case, capsys):
    pseudo = case / "pseudo" / f"{SEQ}.txt"
    row = pseudo.read_text().splitlines()[0].split(",")
    line = set_row(pseudo, ",".join(row[:2] + ["900", "900"] + row[4:]))
    for cmd in ("train", "pseudo-eval", "export-pseudo", "size-template"):
        out = case / f"out-{cmd}"
        refused_and_nothing_outside(capsys, case, command(case, base, cmd, out), out, f"{pseudo}:{line}",
                                    "wholly outside the 64x64 frame")
    tracks = case / "tracks" / f"{SEQ}.txt"
    line = set_row(tracks, "1,1,-50,10,20,20,0.9,-1,-1,-1")
    out = case / "out-export-tracks"
    refused_and_nothing_outside(capsys, case, command(case, base, "export-tracks", out), out,
                                f"{tracks}:{line}", "wholly outside")
    # eval scores a tracker's file as the benchmarks' toolkits do (the box is a false positive)
    # and names the row
    out = case / "out-eval"
    out.mkdir()
    with pytest.warns(PstrackWarning, match=f"{re.escape(str(tracks))}:{line}: .*wholly outside"):
        assert main([str(a) for a in command(case, base, "eval", out)]) == 0
    assert (out / "eval.json").is_file()


def test_5_pseudo_eval_checks_frames_and_says_when_ids_are_not_the_gts(base, case, capsys):
    pseudo = case / "pseudo" / f"{SEQ}.txt"
    saved = pseudo.read_text()
    row = saved.splitlines()[0].split(",")
    line = set_row(pseudo, ",".join(["99"] + row[1:]))
    out = case / "out"
    refused_and_nothing_outside(capsys, case, command(case, base, "pseudo-eval", out), out,
                                f"{pseudo}:{line}", "frame 99")
    # ids shifted by 100: no pseudo box shares an id with the gt -> not a tiny score, an error
    pseudo.write_text("".join(",".join([r.split(",")[0], str(int(r.split(",")[1]) + 100), *r.split(",")[2:]])
                              + "\n" for r in saved.splitlines()))
    refused_and_nothing_outside(capsys, case, command(case, base, "pseudo-eval", out), out, pseudo,
                                "0 of", "track id")
    # a sequence without pseudo boxes is left out, and the output says so
    pseudo.unlink()
    with pytest.warns(PstrackWarning, match=f"left out \\(no pseudo-box file .*\\): {SEQ}"):
        assert cli(command(case, base, "pseudo-eval", out)) == 0


# -- class 4: import and export never replace or mix labels silently ---------------------

def test_4_a_second_import_does_not_replace_the_first_ones_clicks(base, case, capsys):
    pts = case / "points"
    first = (pts / f"{SEQ}.txt").read_text()
    csv = case / "clicks.csv"
    csv.write_text("frame,id,x,y,label\n1,1,10,10,person\n2,1,11,10,person\n")
    args = ["import", "--from", "csv", csv, "--data", case / "data", "--sequence", SEQ, "--out", pts]
    fails(capsys, args, f"{pts / SEQ}.txt", "--overwrite", unchanged=[pts])
    assert (pts / f"{SEQ}.txt").read_text() == first
    assert cli([*args, "--overwrite"]) == 0
    assert (pts / f"{SEQ}.txt").read_text() == "1,1,10.00,10.00\n2,1,11.00,10.00\n"
    assert cli(args) == 0                                   # the same import again: nothing to replace


def test_4_an_export_into_an_earlier_export_leaves_nothing_of_it(base, case, capsys):
    other = case / "other"
    generate_dataset(other, num_seqs=1, num_frames=4, num_objects=1, width=64, height=64, seed=9,
                     prefix="zzz")
    (case / "tracks_other").mkdir()
    s = find_sequences(other)[0]
    (case / "tracks_other" / f"{s.name}.txt").write_text("1,1,10,10,20,20,0.9,-1,-1,-1\n")
    out = case / "yolo"
    assert cli(["export", "--tracks", case / "tracks_other", "--data", other, "--to", "yolo", "--out", out]) == 0
    assert (out / "labels" / s.name).is_dir() and (out / "images" / s.name).is_dir()
    args = ["export", "--tracks", case / "tracks", "--data", case / "data", "--to", "yolo", "--out", out]
    fails(capsys, args, "earlier export", "--overwrite", unchanged=[out])
    assert cli([*args, "--overwrite"]) == 0
    assert sorted(p.name for p in (out / "labels").iterdir()) == ["synth-001", "synth-002"]
    assert sorted(p.name for p in (out / "images").iterdir()) == ["synth-001", "synth-002"]
    stray = case / "not-an-export"
    stray.mkdir()
    (stray / "notes.txt").write_text("mine\n")
    fails(capsys, ["export", "--tracks", case / "tracks", "--data", case / "data", "--to", "mot", "--out",
                   stray], "not empty", unchanged=[stray])


# -- class 3: a command never writes into another command's outputs ----------------------

def test_3_track_refuses_a_pseudo_folder_and_pseudo_a_tracks_folder(base, case, capsys):
    fails(capsys, command(case, base, "track", case / "pseudo"), case / "pseudo", "pseudo-box folder",
          "not a tracks folder", unchanged=[case / "pseudo"])
    tracks = case / "new_tracks"
    assert cli(command(case, base, "track", tracks)) == 0
    fails(capsys, command(case, base, "pseudo", tracks), tracks, "tracks folder", "not a pseudo-box folder",
          unchanged=[tracks])
    fails(capsys, command(case, base, "train", tracks), "tracks folder", unchanged=[tracks])
    fails(capsys, command(case, base, "points", base / "run"), "training run folder", unchanged=[base / "run"])
    fails(capsys, command(case, base, "train", base / "pseudo"), "pseudo-box folder", unchanged=[base / "pseudo"])
    assert cli(command(case, base, "track", tracks)) == 0            # its own kind: a rerun is fine


def test_3_a_report_never_lands_on_an_input_file(base, case, capsys):
    pseudo_file = case / "pseudo" / f"{SEQ}.txt"
    for out, words in ((case / "tracks" / "eval.json", "inside the prediction folder"),
                       (case / "data" / "eval.json", "inside the gt folder"),
                       (case / "points" / f"{SEQ}.txt", "not a JSON report"),
                       (pseudo_file, "pseudo-box folder")):
        args = ["eval", "--data", case / "data", "--tracks", case / "tracks", "--json", out]
        fails(capsys, args, out, words, unchanged=[case / "pseudo", case / "points", case / "tracks"])
    notes = case / "notes.txt"
    notes.write_text("my notes\n")
    fails(capsys, ["eval", "--data", case / "data", "--tracks", case / "tracks", "--json", notes], "not a JSON report")
    fails(capsys, ["pseudo-eval", "--data", case / "data", "--pseudo", case / "pseudo", "--json", pseudo_file],
          "inside the pseudo-box folder", unchanged=[case / "pseudo"])
    assert notes.read_text() == "my notes\n"


@pytest.mark.parametrize("cmd", ["track", "export-tracks", "import", "points", "propagate"])
def test_3_writers_take_the_folder_lock(base, case, capsys, cmd):
    import fcntl
    import os

    from pstrack.locks import LOCK_NAME

    out = case / "locked"
    out.mkdir()
    fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)                    # another writer holds the folder
    try:
        if cmd == "import":
            csv = case / "clicks.csv"
            csv.write_text("frame,id,x,y\n1,1,10,10\n")
            args = ["import", "--from", "csv", csv, "--data", case / "data", "--sequence", SEQ, "--out", out]
        else:
            args = command(case, base, cmd, out)
        fails(capsys, args, out, "another pstrack process", unchanged=[out])
    finally:
        os.close(fd)
