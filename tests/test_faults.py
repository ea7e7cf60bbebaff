"""Fault injection (issue 14): bad input, changed reruns and interruptions never give a
wrong result with exit 0.

Every error case asserts exit status 2, one line on stderr naming the file (and key or
line or frame), and that the output folder is byte for byte what it was before. The kill
tests stop real ``pstrack`` processes with SIGKILL / SIGTERM and compare the rerun's
output with an uninterrupted run's, byte for byte. Synthetic data, tiny models, one thread.
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import pstrack
from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.data.synthetic import generate_dataset
from pstrack.labels.points import synthesize_points, write_points
from pstrack.locks import LOCK_NAME

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SRC = str(Path(pstrack.__file__).resolve().parents[1])
TRAIN_TINY = ["--input-size", "64x64", "--batch-size", "4", "--threads", "1", "--quiet", "--no-augment"]
MODEL_TINY = {"head_channels": 8, "embed_dim": 4}


# -- helpers --------------------------------------------------------------------------------

def cli(args) -> int:
    """``pstrack ARGS`` in this process (paths may be Path objects)."""
    return main([str(a) for a in args])


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones too) by relative path, with its bytes."""
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != LOCK_NAME}          # the (empty) lock file is no output


def fails(capsys, args, *words, unchanged=()):
    """Run ``pstrack ARGS``: exit status 2, one stderr line holding every word, and every
    folder in ``unchanged`` byte for byte as it was."""
    before = [snapshot(Path(f)) for f in unchanged]
    capsys.readouterr()
    rc = cli(args)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
    assert rc == 2, err
    assert len(lines) == 1, err
    for w in words:
        assert str(w) in lines[0], (w, lines[0])
    for f, snap in zip(unchanged, before):
        assert snapshot(Path(f)) == snap, f"{f} changed"
    return lines[0]


def child_env() -> dict:
    return {**os.environ, "PYTHONPATH": SRC, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def spawn(args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pstrack.cli", *map(str, args)], env=child_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def wait_for(cond, timeout=60.0, what="condition"):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def texts(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.txt"))}


# -- data -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    """Two 64x64 sequences of 6 frames with 2 figures, their points, and a second dataset."""
    root = tmp_path_factory.mktemp("faults")
    generate_dataset(root / "data", num_seqs=2, num_frames=6, num_objects=2, width=64, height=64, seed=1)
    generate_dataset(root / "other", num_seqs=2, num_frames=6, num_objects=2, width=64, height=64, seed=7)
    for name in ("data", "other"):
        for s in find_sequences(root / name):
            write_points(root / f"points_{name}" / f"{s.name}.txt",
                         synthesize_points(read_gt(s), s.width, s.height))
    assert cli(["pseudo", "--data", root / "data", "--points", root / "points_data",
                 "--out", root / "pseudo", "--quiet"]) == 0
    assert cli(["pseudo", "--data", root / "other", "--points", root / "points_other",
                 "--out", root / "pseudo_other", "--quiet"]) == 0
    return root


def pseudo_args(ds, out, points=None, *extra):
    return ["pseudo", "--data", ds / "data", "--points", points or ds / "points_data", "--out", out,
            "--quiet", *extra]


def train_args(ds, out, *extra):
    return ["train", "--data", ds / "data", "--points", ds / "points_data", "--pseudo", ds / "pseudo",
            "--out", out, "--epochs", "2", *TRAIN_TINY, *extra]


@pytest.fixture(scope="module")
def tiny_model_cfg(ds):
    path = ds / "tiny.yaml"
    path.write_text(yaml.safe_dump({"model": MODEL_TINY}))
    return path


@pytest.fixture(scope="module")
def trained(ds, tiny_model_cfg):
    out = ds / "run_clean"
    assert cli(train_args(ds, out, "--epochs", "3", "--config", tiny_model_cfg)) == 0
    return out


# -- 1. output folder == input folder --------------------------------------------------------

def test_1_out_is_the_points_folder(ds, capsys):
    fails(capsys, pseudo_args(ds, ds / "points_data"), "points folder", ds / "points_data",
          unchanged=[ds / "points_data"])
    fails(capsys, pseudo_args(ds, ds / "data"), "data folder", unchanged=[ds / "data"])
    fails(capsys, train_args(ds, ds / "pseudo"), "pseudo folder", unchanged=[ds / "pseudo"])


@pytest.mark.parametrize("command", ["points", "propagate", "track"])
def test_1b_other_commands_refuse_an_input_folder_as_output(ds, trained, capsys, command):
    args = {"points": ["points", "--data", ds / "data", "--out", ds / "data"],
            "propagate": ["propagate", "--data", ds / "data", "--points", ds / "points_data",
                          "--out", ds / "points_data"],
            "track": ["track", "--run", trained, "--data", ds / "data", "--out", ds / "data"]}[command]
    fails(capsys, args, "folder", "choose another --out", unchanged=[ds / "data", ds / "points_data"])


# -- 2. points changed between an interrupted run and its rerun ----------------------------

def test_2_changed_points_are_noticed(ds, tmp_path, capsys):
    pts = tmp_path / "points"
    pts.mkdir()
    for f in (ds / "points_data").glob("*.txt"):
        (pts / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "out"
    assert cli(pseudo_args(ds, out, pts)) == 0
    (out / "synth-002.txt").unlink()                          # as if killed before the 2nd sequence
    rows = (pts / "synth-001.txt").read_text().splitlines()
    x = rows[0].split(",")
    x[2] = str(float(x[2]) + (3 if float(x[2]) < 32 else -3))
    (pts / "synth-001.txt").write_text("\n".join([",".join(x)] + rows[1:]) + "\n")
    fails(capsys, pseudo_args(ds, out, pts), "synth-001.txt", "the content of points file synth-001.txt",
          "--overwrite", unchanged=[out])
    # --overwrite redoes the changed sequence (and the missing one), nothing else
    assert cli(pseudo_args(ds, out, pts, "--overwrite")) == 0
    assert (out / "synth-002.txt").read_bytes() == (ds / "pseudo" / "synth-002.txt").read_bytes()
    assert (out / "synth-001.txt").read_bytes() != (ds / "pseudo" / "synth-001.txt").read_bytes()
    # settings changed: named with old and new value
    fails(capsys, pseudo_args(ds, out, pts, "--tau-dist", "12"), "tau_dist: None -> 12.0", unchanged=[out])


def test_2b_a_file_without_record_is_not_taken_as_done(ds, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "synth-001.txt").write_text("1,1,1,1,4,4,1,1,1\n")
    fails(capsys, pseudo_args(ds, out), "synth-001.txt", "not made by pstrack pseudo", unchanged=[out])


# -- 3. the pipeline rerun with other settings ------------------------------------------------

def pipeline_cfg(work: Path, **extra) -> dict:
    cfg = {"work": str(work), "synth": {"num_seqs": 2, "num_frames": 6, "num_objects": 2, "width": 64,
                                         "height": 64, "seed": 1},
           "train_sequences": ["synth-001"], "eval_sequences": ["synth-002"], "modes": ["box"],
           "render": False, "progress": False,
           "train": {"epochs": 2, "input_size": [64, 64], "batch_size": 4, "threads": 1, "augment": False,
                     "model": MODEL_TINY}}
    cfg.update(extra)
    return cfg


@pytest.fixture(scope="module")
def pipeline_done(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipe")
    cfg = root / "pipe.yaml"
    cfg.write_text(yaml.safe_dump(pipeline_cfg(root / "work")))
    assert cli(["run", "--config", cfg]) == 0
    return root


def test_3_pipeline_rerun_with_other_settings(pipeline_done, capsys):
    root = pipeline_done
    changed = root / "changed.yaml"
    changed.write_text(yaml.safe_dump(pipeline_cfg(root / "work", eval_frames="2-6")))
    fails(capsys, ["run", "--config", changed], "track_box.json", "eval_frames: None -> '2-6'",
          "--overwrite", unchanged=[root / "work"])
    same = pipeline_cfg(root / "work")
    same["train"]["threads"] = 2                                   # how it runs: not a change
    changed.write_text(yaml.safe_dump(same))
    said = []
    from pstrack.config import resolve_config
    from pstrack.pipeline import PipelineConfig, run_pipeline

    run_pipeline(resolve_config(PipelineConfig, changed), log=said.append)
    assert sum("skipped" in s for s in said) == 4, said          # synth, points, train, track
    changed.write_text(yaml.safe_dump(pipeline_cfg(root / "work", noise_sigma=2.0)))
    fails(capsys, ["run", "--config", changed], "points.json", "noise_sigma: 0.0 -> 2.0",
          unchanged=[root / "work"])
    marker = root / "work" / "steps" / "track_box.json"          # a marker from before records
    kept = marker.read_bytes()
    info = json.loads(kept)
    del info["record"]
    marker.write_text(json.dumps(info))
    fails(capsys, ["run", "--config", root / "pipe.yaml"], "track_box.json", "older pstrack", "--overwrite")
    marker.write_bytes(kept)


# -- 4 / 10. strict config: unknown key, wrong type, out of range, at every depth -------------

@pytest.mark.parametrize("text, words", [
    ("train:\n  epocs: 1\n", ["unknown config key train.epocs", "(value 1)"]),
    ("pseudo:\n  tau_dist: near\n", ["pseudo.tau_dist = 'near'", "valid number"]),
    ("noise_sigma: lots\n", ["noise_sigma = 'lots'", "valid number"]),
    ("train:\n  model: {embed_dims: 4}\n", ["unknown config key train.model.embed_dims"]),
    ("train:\n  epochs: 0\n", ["train", "epochs and batch_size must be >= 1"]),
    ("train:\n  epochs: 2.5\n", ["train.epochs = 2.5", "integer"]),
    ("modes: points\n", ["modes = 'points'", "valid list"]),
    ("association: {high_score_threshold: high}\n", ["association.high_score_threshold = 'high'"]),
])
def test_4_10_run_config_is_strict(tmp_path, capsys, text, words):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(f"work: {tmp_path / 'work'}\n" + text)
    fails(capsys, ["run", "--config", cfg], str(cfg), *words)
    assert not (tmp_path / "work").exists()


@pytest.mark.parametrize("command, text, words", [
    ("pseudo", "tau_dist: near\n", ["tau_dist = 'near'"]),
    ("pseudo", "workers: 0\n", ["workers must be at least 1"]),
    ("pseudo", "tau_dist: -3\n", ["tau_dist must be >= 0"]),
    ("pseudo", "mode: sideways\n", ["mode must be one of"]),
    ("pseudo", "negatives: maybe\n", ["negatives = 'maybe'"]),
    ("train", "lr: fast\n", ["lr = 'fast'"]),
    ("train", "model: {pewa_p: high}\n", ["model.pewa_p = 'high'"]),
    ("train", "epochz: 3\n", ["unknown config key epochz"]),
])
def test_10_command_configs_are_strict(ds, tmp_path, capsys, command, text, words):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    out = tmp_path / "out"
    args = pseudo_args(ds, out) if command == "pseudo" else train_args(ds, out)
    fails(capsys, [*args, "--config", cfg], str(cfg), *words)
    assert not out.exists()


# -- 5. train rerun with other data, pseudo boxes, seed or lr --------------------------------

def test_5_train_rerun_with_other_inputs(ds, trained, tiny_model_cfg, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    for f in trained.iterdir():
        if f.is_file():
            (run / f.name).write_bytes(f.read_bytes())
    base = train_args(ds, run, "--epochs", "3", "--config", tiny_model_cfg)
    fails(capsys, [*base, "--lr", "0.01"], run, "lr: 0.001 -> 0.01", "--overwrite", unchanged=[run])
    fails(capsys, [*base, "--seed", "3"], "seed: 0 -> 3", unchanged=[run])
    fails(capsys, [*base, "--resume", "--lr", "0.01"], "lr: 0.001 -> 0.01", unchanged=[run])
    other_pseudo = tmp_path / "pseudo"
    other_pseudo.mkdir()
    for f in (ds / "pseudo").glob("*.txt"):
        (other_pseudo / f.name).write_bytes(f.read_bytes())
    with open(other_pseudo / "synth-001.txt", "a") as fh:      # same boxes, other bytes
        fh.write("\n")
    args = [a if a != ds / "pseudo" else other_pseudo for a in base]
    line = fails(capsys, args, "the content of pseudo-box file synth-001.txt", unchanged=[run])
    assert str(run) in line
    # the same command again is fine (nothing to do) and changes nothing but the lock
    assert cli(base) == 0
    assert snapshot(run)["losses.csv"] == snapshot(trained)["losses.csv"]


# -- 6. pseudo boxes made for another dataset ---------------------------------------------------

def test_6_pseudo_boxes_of_another_dataset(ds, tmp_path, capsys):
    out = tmp_path / "run"
    args = [a if a != ds / "pseudo" else ds / "pseudo_other" for a in train_args(ds, out)]
    fails(capsys, args, "pseudo_other", "synth-001.txt", "other points", unchanged=[ds / "pseudo_other"])
    assert not (out / "checkpoint.pt").exists()
    # without pstrack's record: the points must lie in their boxes (here: boxes moved away)
    bare = tmp_path / "bare"
    bare.mkdir()
    for f in (ds / "points_data").glob("*.txt"):
        rows = [r.split(",") for r in f.read_text().splitlines()]
        (bare / f.name).write_text("".join(f"{r[0]},{r[1]},{(float(r[2]) + 24) % 56:g},{r[3]},8,8,0.5,0.5,0.5\n"
                                           for r in rows))
    args = [a if a != ds / "pseudo" else bare for a in train_args(ds, out)]
    fails(capsys, args, "bare", "points lie inside their pseudo box", unchanged=[bare])


# -- 7. ids: fractional or too large --------------------------------------------------------

@pytest.mark.parametrize("bad_id, words", [("7.9", ["id must be an integer, got 7.9"]),
                                            ("9223372036854775808", ["too large"]),
                                            ("99999999999999999999", ["too large"])])
def test_7_ids_must_be_integers_that_fit(ds, tmp_path, capsys, bad_id, words):
    pts = tmp_path / "points"
    pts.mkdir()
    for f in (ds / "points_data").glob("*.txt"):
        (pts / f.name).write_bytes(f.read_bytes())
    rows = (pts / "synth-002.txt").read_text().splitlines()
    x = rows[2].split(",")
    x[1] = bad_id
    rows[2] = ",".join(x)
    (pts / "synth-002.txt").write_text("\n".join(rows) + "\n")
    out = tmp_path / "out"
    fails(capsys, pseudo_args(ds, out, pts), "synth-002.txt:3", *words)
    assert snapshot(out) == {}                                   # nothing written


# -- 8. truncated JPEG ------------------------------------------------------------------------

def test_8_truncated_jpeg_names_file_and_frame(ds, tmp_path, capsys):
    import shutil

    data = tmp_path / "data"
    shutil.copytree(ds / "data", data)
    frame = data / "synth-001" / "img1" / "000004.jpg"
    frame.write_bytes(frame.read_bytes()[:-300])
    out = tmp_path / "out"
    fails(capsys, ["pseudo", "--data", data, "--points", ds / "points_data", "--out", out, "--quiet"],
          "000004.jpg", "frame 4", "truncated JPEG")
    assert "synth-001.txt" not in texts(out)


# -- lock: one process per output folder, never stuck after a kill ----------------------------

def test_lock_refuses_a_second_process_and_a_killed_one_leaves_none(ds, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT)
    script = ("import fcntl, os, sys, time; "
              f"fd = os.open({str(out / LOCK_NAME)!r}, os.O_RDWR); "
              "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", script],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        fails(capsys, pseudo_args(ds, out), str(out), "another pstrack process", unchanged=[out])
    finally:
        holder.kill()
        holder.wait()
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)             # free again after the kill
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
    assert cli(pseudo_args(ds, out)) == 0
    assert texts(out) == texts(ds / "pseudo")


# -- OS errors on output paths, corrupt checkpoints -------------------------------------------

def test_os_errors_on_output_paths_are_one_line(ds, tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    fails(capsys, pseudo_args(ds, a_file), str(a_file))
    assert a_file.read_text() == "x"
    out = tmp_path / "out"
    (out / "config.yaml").mkdir(parents=True)                   # a folder where a file goes
    fails(capsys, pseudo_args(ds, out), "config.yaml", unchanged=[out])
    fails(capsys, ["eval", "--data", ds / "data", "--tracks", ds / "pseudo", "--json", out], str(out))
    fails(capsys, train_args(ds, a_file), str(a_file))


def test_corrupt_checkpoint_is_one_line(ds, trained, tiny_model_cfg, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("config.yaml", "fingerprint.json", "checkpoint.pt"):
        (run / name).write_bytes((trained / name).read_bytes())
    data = (run / "checkpoint.pt").read_bytes()
    (run / "checkpoint.pt").write_bytes(data[: len(data) // 2])
    fails(capsys, train_args(ds, run, "--epochs", "3", "--config", tiny_model_cfg), "checkpoint.pt",
          "corrupt checkpoint", "--overwrite", unchanged=[run])
    assert cli(train_args(ds, run, "--epochs", "1", "--config", tiny_model_cfg, "--overwrite")) == 0
    assert len((run / "losses.csv").read_text().splitlines()) == 1 + 3      # 12 frames / 4, 1 epoch


# -- 9. workers end with their parent; SIGTERM like Ctrl-C ------------------------------------

@pytest.fixture(scope="module")
def slow_ds(tmp_path_factory):
    """Three sequences long enough that the workers are busy when the parent dies (on a
    loaded machine 40 frames were not: the run had finished and was exiting)."""
    root = tmp_path_factory.mktemp("slow")
    generate_dataset(root / "data", num_seqs=3, num_frames=200, num_objects=4, width=96, height=96, seed=2)
    for s in find_sequences(root / "data"):
        write_points(root / "points" / f"{s.name}.txt", synthesize_points(read_gt(s), s.width, s.height))
    assert cli(["pseudo", "--data", root / "data", "--points", root / "points", "--out", root / "clean",
                 "--quiet"]) == 0
    return root


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
@pytest.mark.slow
def test_9_workers_end_with_their_parent(slow_ds, tmp_path, sig):
    out = tmp_path / "out"
    args = ["pseudo", "--data", slow_ds / "data", "--points", slow_ds / "points", "--out", out,
            "--workers", "2", "--quiet"]
    proc = spawn(args)
    wait_for(lambda: len(children(proc.pid)) >= 2 and (out / "fingerprints").is_dir(), what="workers")
    workers = children(proc.pid)
    time.sleep(0.5)
    assert proc.poll() is None and len(list(out.glob("*.txt"))) < 3, "the run ended before the signal"
    os.kill(proc.pid, sig)
    rc = proc.wait(timeout=30)
    assert rc == (-signal.SIGKILL if sig == signal.SIGKILL else 130)
    wait_for(lambda: not any(alive(w) for w in workers), timeout=10, what="the workers to end")
    after = snapshot(out)
    time.sleep(1.0)
    assert snapshot(out) == after                                  # nothing written after the end
    assert not [p for p in out.rglob("*.tmp")]
    assert cli(args) == 0                                         # the same command resumes
    assert texts(out) == texts(slow_ds / "clean")


# -- kill tests: rerun == uninterrupted, byte for byte ----------------------------------------

@pytest.mark.slow
def test_kill_pseudo_without_workers_then_rerun(slow_ds, tmp_path):
    out = tmp_path / "out"
    args = ["pseudo", "--data", slow_ds / "data", "--points", slow_ds / "points", "--out", out, "--quiet"]
    proc = spawn(args)
    wait_for(lambda: (out / "synth-001.txt").is_file(), what="the first sequence")
    time.sleep(random.Random(14).uniform(0.0, 0.5))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert len(texts(out)) < 3
    assert cli(args) == 0
    assert texts(out) == texts(slow_ds / "clean")


@pytest.mark.slow
def test_kill_training_then_rerun_the_same_command(ds, trained, tiny_model_cfg, tmp_path):
    run = tmp_path / "run"
    args = train_args(ds, run, "--epochs", "3", "--config", tiny_model_cfg)
    proc = spawn(args)
    wait_for(lambda: (run / "checkpoint.pt").is_file(), timeout=120, what="the first checkpoint")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert not (run / "model.pt").exists()
    assert cli(args) == 0                                          # no --resume needed
    for name in ("losses.csv", "model.pt"):
        assert (run / name).read_bytes() == (trained / name).read_bytes(), name


@pytest.mark.slow
def test_kill_pipeline_then_rerun(pipeline_done, tmp_path):
    cfg = tmp_path / "pipe.yaml"
    work = tmp_path / "work"
    cfg.write_text(yaml.safe_dump(pipeline_cfg(work)))
    proc = spawn(["run", "--config", cfg])
    wait_for(lambda: (work / "run_box" / "checkpoint.pt").is_file(), timeout=120, what="training")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert not (work / "results.json").exists()
    assert cli(["run", "--config", cfg]) == 0
    ref = pipeline_done / "work"
    for rel in ("points/synth-001.txt", "run_box/losses.csv", "run_box/model.pt", "tracks_box/synth-002.txt"):
        assert (work / rel).read_bytes() == (ref / rel).read_bytes(), rel
    scores = [json.loads((w / "results.json").read_text())["scores"]["box"] for w in (work, ref)]
    for key in ("combined", "sequences"):                          # (timings differ, of course)
        assert scores[0][key] == scores[1][key], key
    assert np.isfinite(scores[0]["combined"]["HOTA"])
