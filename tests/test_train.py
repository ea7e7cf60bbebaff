"""Training: losses fall on point labels without any gt file, runs repeat exactly, resume
continues exactly, DDP runs on CPU, and the run folder rebuilds the model for tracking."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from helpers import forbid_gt

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.devices import amp_dtype
from pstrack.errors import PstrackError, PstrackWarning
from pstrack.labels.points import points_path, synthesize_points, write_points
from pstrack.model.transform import prepare_image
from pstrack.runs import load_model
from pstrack.train import TrainConfig, load_train_config, train
from pstrack.train.loop import lr_factor, param_groups

INPUT = (96, 128)
TINY_MODEL = {"head_channels": 32, "embed_dim": 16}


def _pseudo_from_gt(seq, out_dir: Path, rng) -> None:
    """Test fixture only: pseudo boxes = gt boxes with 5 % noise, scores in [0.3, 1], a tenth
    failed (score 0). The real pseudo boxes come from the TFP module."""
    gt = read_gt(seq)
    xywh = gt.xywh + rng.normal(0, 0.05, gt.xywh.shape) * gt.xywh[:, [2, 3, 2, 3]]
    score = rng.uniform(0.3, 1.0, len(gt))
    score[rng.random(len(gt)) < 0.1] = 0.0
    rows = [f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.3f},0.9,0.8"
            for f, i, (x, y, w, h), s in zip(gt.frame, gt.id, xywh, score)]
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{seq.name}.txt").write_text("\n".join(rows) + "\n")


def _labelled_dataset(root: Path, num_frames: int, seed: int, noise_seed: int) -> Path:
    """Two synthetic sequences (128x96, 3 figures) in ``root/data`` with ``points`` and
    ``pseudo`` folders, and ``root/nogt``: the same sequences without their gt files."""
    from pstrack.data.synthetic import generate_dataset

    generate_dataset(root / "data", num_seqs=2, num_frames=num_frames, num_objects=3, width=128, height=96,
                     seed=seed)
    rng = np.random.default_rng(noise_seed)
    for seq in find_sequences(root / "data"):
        write_points(points_path(root / "points", seq.name), synthesize_points(read_gt(seq), seq.width, seq.height))
        _pseudo_from_gt(seq, root / "pseudo", rng)
    shutil.copytree(root / "data", root / "nogt")
    for gt in (root / "nogt").glob("*/gt"):
        shutil.rmtree(gt)
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Two synthetic sequences of 12 frames (128x96, 3 figures): ``data`` with gt, and
    ``nogt``, a copy whose gt files are deleted, with ``points`` and ``pseudo`` folders."""
    return _labelled_dataset(tmp_path_factory.mktemp("train"), num_frames=12, seed=5, noise_seed=0)


def _cfg(root: Path, out: Path, **kw) -> TrainConfig:
    base = dict(data=str(root / "nogt"), labels="points", points=str(root / "points"),
                pseudo=str(root / "pseudo"), out=str(out), input_size=INPUT, epochs=2, batch_size=4,
                progress=False, seed=0, threads=1, warmup=0.25, model=dict(TINY_MODEL))
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(autouse=True, scope="module")
def _keep_thread_count():
    """The runs here use one torch thread (steadier on a busy 2-core machine); restore it."""
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def _no_gt(monkeypatch):
    forbid_gt(monkeypatch)


def _rows(path: Path) -> list[list[str]]:
    with open(path) as fh:
        return list(csv.reader(fh))



def _train_child(cfg, crash_cls: str | None = None, resume: bool = False) -> str:
    """``train(cfg)`` as a fresh process runs it (gt reads refused; with ``crash_cls`` the
    named dataset class raises KeyboardInterrupt on the first sample of the second epoch,
    returned as the string "interrupted")."""
    import pstrack.data.groundtruth as groundtruth
    import pstrack.labels.box_targets as box_targets
    from pstrack.train import datasets

    def refuse(*a, **k):
        raise AssertionError("a gt file was read in points mode")

    groundtruth.read_gt = box_targets.read_gt = refuse
    if crash_cls:
        cls = getattr(datasets, crash_cls)
        original = cls.__getitem__

        def crash(self, i):
            if self.epoch == 1:
                raise KeyboardInterrupt
            return original(self, i)

        cls.__getitem__ = crash
    try:
        return str(train(cfg, resume=resume))
    except KeyboardInterrupt:
        return "interrupted"


def train_fresh(cfg, crash_cls: str | None = None, resume: bool = False) -> str:
    """Run :func:`_train_child` in a new interpreter (spawn). Bit-exact comparisons of runs
    are made between fresh processes, as the command line runs them: within one long test
    process, runs after some other test modules were seen to differ in their second epoch
    (an in-process state not yet found; see the issue-14/15 notes)."""
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(_train_child, (cfg, crash_cls, resume))


@pytest.fixture(scope="module")
def straight_run(dataset, tmp_path_factory):
    """Two epochs in points mode on the copy without gt files, gt reads refused."""
    return Path(train_fresh(_cfg(dataset, tmp_path_factory.mktemp("runs") / "straight")))


def test_points_training_without_gt_loss_falls(straight_run):
    run = straight_run
    for name in ("config.yaml", "checkpoint.pt", "model.pt", "losses.csv", "epochs.csv", "losses.png"):
        assert (run / name).is_file(), name
    epochs = _rows(run / "epochs.csv")
    assert epochs[0][:2] == ["epoch", "loss"] and len(epochs) == 3
    first, second = float(epochs[1][1]), float(epochs[2][1])
    assert second < first
    steps = _rows(run / "losses.csv")
    assert steps[0] == ["epoch", "step", "lr", "loss", "loss_cls", "loss_reg", "loss_id"]
    assert len(steps) == 1 + 2 * 6                                 # 24 frames / batch 4, 2 epochs
    lrs = [float(r[2]) for r in steps[1:]]
    assert lrs[0] < lrs[2] and lrs[-1] < max(lrs)                  # warm-up, then step decay
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["labels"] == "points" and cfg["input_size"] == list(INPUT)
    assert cfg["model"]["num_ids"] == 6 and cfg["model"]["head_channels"] == 32


def test_load_model_rebuilds_the_detector(straight_run, dataset):
    model, cfg = load_model(straight_run)
    assert not model.training and cfg["model"]["num_ids"] == 6
    seq = find_sequences(dataset / "nogt")[0]
    tensor, scale, pad = prepare_image(seq.frame(1), cfg["input_size"])
    with torch.no_grad():
        (det,) = model(tensor[None])
    assert det["boxes"].shape[1] == 4 and det["embeddings"].shape[1] == 16
    saved = torch.load(straight_run / "model.pt", weights_only=True)
    for k, v in model.state_dict().items():
        assert torch.equal(v, saved[k]), k


def test_same_seed_same_losses(dataset, tmp_path):
    runs = [train(_cfg(dataset, tmp_path / name, epochs=1, seed=seed)) for name, seed in
            (("a", 3), ("b", 3), ("c", 4))]
    a, b, c = ((r / "losses.csv").read_text() for r in runs)
    assert a == b
    assert a != c


def test_two_fresh_processes_train_bit_identical_weights(dataset, straight_run, tmp_path):
    """What makes two runs of ``pstrack demo`` print the same tables: the same config trained
    in a new process gives the same weights, bit for bit."""
    again = Path(train_fresh(_cfg(dataset, tmp_path / "again")))
    a = torch.load(again / "model.pt", weights_only=True)
    b = torch.load(straight_run / "model.pt", weights_only=True)
    assert a.keys() == b.keys()
    assert [k for k in a if not torch.equal(a[k], b[k])] == []
    assert (again / "losses.csv").read_text() == (straight_run / "losses.csv").read_text()


@pytest.mark.slow
def test_interrupted_run_resumes_exactly(dataset, straight_run, tmp_path, monkeypatch):
    _no_gt(monkeypatch)
    out = tmp_path / "resumed"
    assert train_fresh(_cfg(dataset, out), crash_cls="FrameDataset") == "interrupted"
    assert (out / "checkpoint.pt").is_file() and not (out / "model.pt").exists()
    with pytest.warns(PstrackWarning, match="no model.pt"):
        load_model(out)
    train_fresh(_cfg(dataset, out))                # the same call again resumes (no resume flag)
    assert (out / "losses.csv").read_text() == (straight_run / "losses.csv").read_text()
    a = torch.load(out / "model.pt", weights_only=True)
    b = torch.load(straight_run / "model.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(PstrackError, match="other settings or inputs.*batch_size: 4 -> 2"):
        train(_cfg(dataset, out, batch_size=2, epochs=3), resume=True)


def test_cli_box_baseline_and_errors(dataset, tmp_path, capsys):
    out = tmp_path / "box"
    args = ["train", "--data", str(dataset / "data"), "--labels", "box", "--out", str(out), "--epochs", "1",
            "--input-size", "96x128", "--batch-size", "8", "--train-frames", "1-6", "--no-pewa",
            "--box-loss", "giou", "--threads", "1", "--quiet"]
    cfg_file = tmp_path / "tiny.yaml"
    cfg_file.write_text(yaml.safe_dump({"model": TINY_MODEL, "lr": 5e-4}))
    assert main(args + ["--config", str(cfg_file)]) == 0
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["labels"] == "box" and cfg["train_frames"] == "1-6" and cfg["lr"] == 5e-4
    assert cfg["model"]["use_pewa"] is False and cfg["model"]["box_loss"] == "giou"
    assert len(_rows(out / "losses.csv")) == 1 + 2                # 12 frames / batch 8
    # more epochs on the same run: --resume reads the run's own config
    assert main(["train", "--out", str(out), "--resume", "--epochs", "2", "--threads", "1", "--quiet"]) == 0
    assert len(_rows(out / "losses.csv")) == 1 + 4
    capsys.readouterr()
    assert main(["train", "--data", str(dataset / "nogt"), "--labels", "points", "--points",
                 str(dataset / "points"), "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "needs --points DIR and --pseudo DIR" in capsys.readouterr().err
    assert main(["train", "--data", str(dataset / "nogt"), "--labels", "box", "--out", str(tmp_path / "y"),
                 "--quiet"]) == 2
    assert "no gt" in capsys.readouterr().err


def test_config_checks(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"model": {"nonsense": 1}}))
    with pytest.raises(PstrackError, match="unknown config key model.nonsense") as err:
        load_train_config(bad)
    assert err.value.path == bad
    bad.write_text("epochz: 3\n")
    with pytest.raises(PstrackError, match="unknown config key epochz") as err:
        load_train_config(bad)
    assert err.value.path == bad
    with pytest.raises(PstrackError, match="multiples of 32"):
        TrainConfig(input_size=(100, 128))
    with pytest.raises(PstrackError, match="frame range"):
        TrainConfig(train_frames="9-1")


def test_schedule_groups_and_precision():
    total = 100
    f = [lr_factor(s, total, 0.1, (0.6, 0.9), 0.1) for s in range(total)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0) and f[30] == 1.0
    assert f[60] == pytest.approx(0.1) and f[89] == pytest.approx(0.1) and f[95] == pytest.approx(0.01)
    model = torch.nn.ModuleDict({"backbone": torch.nn.Conv2d(3, 4, 3), "head": torch.nn.Linear(4, 2)})
    groups = param_groups(model, 1e-3, 0.1, 5e-4)
    by = {(g["lr"], g["weight_decay"]): sum(p.numel() for p in g["params"]) for g in groups}
    assert by == {(1e-4, 5e-4): 108, (1e-4, 0.0): 4, (1e-3, 5e-4): 8, (1e-3, 0.0): 2}
    assert amp_dtype("off", "cpu") is None
    with pytest.raises(PstrackError, match="fp16"):
        amp_dtype("fp16", "cpu")


@pytest.mark.parametrize("has_units", [True, False])
def test_training_amp_auto_is_bf16_only_on_a_cpu_with_bf16_units(monkeypatch, has_units):
    import warnings

    from pstrack import devices
    from pstrack.errors import PstrackWarning

    monkeypatch.setattr(devices, "cpu_has_bf16_units", lambda: has_units)
    expected_auto = torch.bfloat16 if has_units else None
    assert amp_dtype("auto", "cpu") is expected_auto
    assert amp_dtype("off", "cpu") is None
    devices._warn_emulated_bf16.cache_clear()
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        assert [amp_dtype("bf16", "cpu") for _ in range(2)] == [torch.bfloat16, torch.bfloat16]
    emulated = [w for w in said if issubclass(w.category, PstrackWarning) and "without bf16 units" in str(w.message)]
    assert len(emulated) == (0 if has_units else 1)
    with pytest.raises(PstrackError, match="amp must be one of"):
        amp_dtype("float8", "cpu")


@pytest.mark.slow
def test_ddp_two_processes_on_cpu(dataset, tmp_path):
    out = tmp_path / "ddp"
    cfg_file = tmp_path / "tiny.yaml"
    cfg_file.write_text(yaml.safe_dump({"model": TINY_MODEL}))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "pstrack.cli", "train", "--data", str(dataset / "nogt"), "--labels", "points",
           "--points", str(dataset / "points"), "--pseudo", str(dataset / "pseudo"), "--out", str(out),
           "--config", str(cfg_file), "--epochs", "1", "--input-size", "96x128", "--batch-size", "4",
           "--device", "cpu", "--threads", "1", "--quiet"]
    # the timeout only stops a hung rendezvous: on a 2-core machine busy with other jobs two
    # processes took over 120 s
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert proc.stdout.count("trained model:") == 1                # rank 0 alone reports and writes
    steps = _rows(out / "losses.csv")
    assert len(steps) == 1 + 3                                     # 24 frames / 2 processes / batch 4
    assert all(np.isfinite(float(v)) for r in steps[1:] for v in r[3:])
    model, cfg = load_model(out)
    assert cfg["model"]["num_ids"] == 6 and not any(k.startswith("module.") for k in model.state_dict())


# -- the query-based arm (arch: motip) -------------------------------------------------------
MOTIP_TINY = Path(__file__).resolve().parents[1] / "configs" / "motip_tiny.yaml"


@pytest.fixture(scope="module")
def motip_data(tmp_path_factory):
    """Two synthetic sequences of 8 frames (128x96, 3 figures), points + pseudo boxes, and
    ``nogt``: the same sequences without gt files."""
    return _labelled_dataset(tmp_path_factory.mktemp("motip"), num_frames=8, seed=7, noise_seed=1)


@pytest.fixture(scope="module")
def motip_run(motip_data, tmp_path_factory):
    """``pstrack train --arch motip --config configs/motip_tiny.yaml``, 1 epoch, points mode on
    the copy without gt, gt reads refused."""
    run = tmp_path_factory.mktemp("motip_runs") / "run"
    mp = pytest.MonkeyPatch()
    _no_gt(mp)
    try:
        assert main(["train", "--arch", "motip", "--config", str(MOTIP_TINY), "--data", str(motip_data / "nogt"),
                     "--points", str(motip_data / "points"), "--pseudo", str(motip_data / "pseudo"),
                     "--out", str(run), "--epochs", "1", "--threads", "1", "--quiet"]) == 0
    finally:
        mp.undo()
    return run


def test_motip_cli_train_then_track(motip_run, motip_data, tmp_path, capsys):
    from pstrack.data.motio import read_mot
    from pstrack.model.motip import MOTIP, MotipConfig

    cfg = yaml.safe_load((motip_run / "config.yaml").read_text())
    assert cfg["arch"] == "motip" and cfg["labels"] == "points" and cfg["input_size"] == [128, 160]
    assert set(cfg["model"]) == {f.name for f in __import__("dataclasses").fields(MotipConfig)}
    assert cfg["model"]["clip_length"] == 4 and cfg["model"]["frozen_bn"] is False
    steps = _rows(motip_run / "losses.csv")
    assert steps[0][3:] == ["loss", "loss_cls", "loss_reg", "loss_id"]
    assert len(steps) == 1 + 5                      # 2 x (8 - 4 + 1) clips / 2 clips per step
    assert all(np.isfinite(float(v)) and float(v) > 0 for r in steps[1:] for v in r[3:])
    epochs = _rows(motip_run / "epochs.csv")
    assert epochs[1][epochs[0].index("images")] == "40"   # frames: 10 clips x 4
    model, loaded = load_model(motip_run)
    assert isinstance(model, MOTIP) and not model.training and loaded["arch"] == "motip"
    saved = torch.load(motip_run / "model.pt", weights_only=True)
    assert all(torch.equal(v, saved[k]) for k, v in model.state_dict().items())

    capsys.readouterr()
    out = tmp_path / "tracks"
    args = ["track", "--run", str(motip_run), "--data", str(motip_data / "nogt"), "--device", "cpu"]
    assert main(args + ["--out", str(out)]) == 0
    assert "ID decoder" in capsys.readouterr().out
    seqs = find_sequences(motip_data / "nogt")
    assert all((out / f"{s.name}.txt").is_file() for s in seqs)
    # the thresholds flags reach the tracker: with 0 every query is kept and born
    loose = tmp_path / "loose"
    assert main(args + ["--out", str(loose), "--det-thresh", "0", "--newborn-thresh", "0", "--id-thresh", "0.2",
                        "--miss-tolerance", "3"]) == 0
    k = cfg["model"]["num_id_vocabulary"]
    for s in seqs:
        table = read_mot(loose / f"{s.name}.txt")
        counts = np.bincount(table.frame)
        assert counts[1] == k and counts.max() <= k and set(table.frame.tolist()) == set(s.frame_numbers)
        assert len(table.frame) > len(read_mot(out / f"{s.name}.txt").frame)
    capsys.readouterr()
    assert main(args + ["--out", str(tmp_path / "e"), "--embeddings"]) == 2
    assert "ID decoder" in capsys.readouterr().err


def test_motip_thresholds_refused_for_dense_runs():
    from pstrack.track.dataset import run_association

    with pytest.raises(PstrackError, match="dense-detector run"):
        run_association(None, {"input_size": [96, 128]}, 30.0, motip_thresholds={"det_thresh": 0.5})
    with pytest.raises(PstrackError, match="unknown MOTIP thresholds: det"):
        run_association(None, {"input_size": [96, 128], "arch": "motip"}, 30.0, motip_thresholds={"det": 0.5})
    with pytest.raises(PstrackError, match="arch must be one of"):
        TrainConfig(arch="detr")


@pytest.mark.slow
def test_motip_interrupted_run_resumes_exactly(motip_data, tmp_path, monkeypatch):
    _no_gt(monkeypatch)
    over = dict(data=str(motip_data / "nogt"), points=str(motip_data / "points"),
                pseudo=str(motip_data / "pseudo"), epochs=2, threads=1, progress=False, train_frames="1-6")
    straight = Path(train_fresh(load_train_config(MOTIP_TINY, {**over, "out": str(tmp_path / "a")})))
    cfg = load_train_config(MOTIP_TINY, {**over, "out": str(tmp_path / "b")})
    assert train_fresh(cfg, crash_cls="ClipDataset") == "interrupted"
    assert (tmp_path / "b" / "checkpoint.pt").is_file() and not (tmp_path / "b" / "model.pt").exists()
    train_fresh(cfg, resume=True)
    a, b = ((r / "losses.csv").read_text() for r in (straight, tmp_path / "b"))
    assert a == b and len(a.splitlines()) == 1 + 2 * 3          # 2 x 3 clips / 2 per step, 2 epochs
    wa = torch.load(straight / "model.pt", weights_only=True)
    wb = torch.load(tmp_path / "b" / "model.pt", weights_only=True)
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    changed = load_train_config(MOTIP_TINY, {**over, "out": str(tmp_path / "b"), "epochs": 3})
    changed.model["clip_length"] = 3
    with pytest.raises(PstrackError, match="other settings or inputs.*model.clip_length"):
        train(changed, resume=True)


def test_pipeline_trains_and_tracks_a_motip_run(tmp_path):
    from pstrack.pipeline import PipelineConfig, run_pipeline

    tiny = yaml.safe_load(MOTIP_TINY.read_text())
    cfg = PipelineConfig(work=str(tmp_path / "w"), synth={"num_seqs": 2, "num_frames": 8, "num_objects": 3,
                                                          "width": 128, "height": 96, "seed": 1},
                         train_sequences=["synth-001"], eval_sequences=["synth-002"], modes=["box"],
                         render=False, progress=False,
                         train={"arch": "motip", "epochs": 1, "threads": 1, "input_size": tiny["input_size"],
                                "batch_size": 2, "model": tiny["model"]})
    results = run_pipeline(cfg, log=lambda *a: None)
    run_cfg = yaml.safe_load((tmp_path / "w" / "run_box" / "config.yaml").read_text())
    assert run_cfg["arch"] == "motip" and run_cfg["labels"] == "box"
    assert (tmp_path / "w" / "tracks_box" / "synth-002.txt").is_file()
    assert 0 <= results["scores"]["box"]["combined"]["HOTA"] <= 1


def test_resume_refuses_a_checkpoint_another_run_wrote(dataset, tmp_path, monkeypatch):
    """A checkpoint copied in from another run (same shape-setting keys, other seed) is not
    resumed as if it were this run's: each checkpoint is sealed with its run's record."""
    _no_gt(monkeypatch)
    ours, other = tmp_path / "ours", tmp_path / "other"
    train(_cfg(dataset, ours, epochs=1, seed=0))
    train(_cfg(dataset, other, epochs=1, seed=1))
    shutil.copyfile(other / "checkpoint.pt", ours / "checkpoint.pt")
    with pytest.raises(PstrackError, match="written by another run") as err:
        train(_cfg(dataset, ours, epochs=2, seed=0))
    assert err.value.path == ours / "checkpoint.pt"
