"""Self-training (pstrack.train.refine, ``pstrack refine``): the cell's box, the flip
agreement, the fusion by reliabilities, and a refine round on a dataset whose gt files are
deleted (gt reads refused), resumable and refusing a folder of another config."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from helpers import forbid_gt

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError
from pstrack.labels.points import points_path, synthesize_points, write_points
from pstrack.labels.pseudo_boxes import read_pseudo
from pstrack.train import TrainConfig, train
from pstrack.train.refine import (
    RefineConfig,
    cell_boxes,
    fuse_boxes,
    refine,
    unflip_boxes,
)


def test_the_box_comes_from_the_cell_under_the_point():
    ltrb = torch.zeros(4, 3, 5)
    ltrb[:, 1, 2] = torch.tensor([4.0, 6.0, 8.0, 10.0])        # cell (row 1, col 2)
    boxes = cell_boxes(ltrb, np.array([[9.5, 5.0], [0.0, 0.0]]), stride=4.0)
    # cell centre (2.5 * 4, 1.5 * 4) = (10, 6)
    np.testing.assert_allclose(boxes[0], [10 - 4, 6 - 6, 10 + 8, 6 + 10])
    np.testing.assert_allclose(boxes[1], [2, 2, 2, 2])         # zeros: a point box at cell (0, 0)'s centre
    far = cell_boxes(ltrb, np.array([[1000.0, 1000.0]]), stride=4.0)   # outside: the edge cell
    np.testing.assert_allclose(far[0], [18, 10, 18, 10])
    np.testing.assert_allclose(unflip_boxes(np.array([[1, 2, 5, 6]]), 10), [[5, 2, 9, 6]])


def test_fusion_weighs_by_reliability_and_scores_agreement():
    bt = np.array([[0, 0, 10, 20], [0, 0, 10, 20], [5, 5, 5, 5], [5, 5, 5, 5]], np.float32)
    bp = np.array([[0, 0, 20, 40], [0, 0, 10, 20], [0, 0, 10, 10], [0, 0, 10, 10]], np.float32)
    st = np.array([0.5, 0.8, 0.0, 0.0])
    cp = np.array([0.5, 0.8, 0.9, 0.1])
    fused, score, iou = fuse_boxes(bt, st, bp, cp, recentre=True, alpha=0.8, beta=0.2, min_confidence=0.3)
    # equal weights: mean size (15 x 30) centred on the pseudo box's centre (5, 10)
    np.testing.assert_allclose(fused[0], [5 - 7.5, 10 - 15, 5 + 7.5, 10 + 15])
    assert iou[0] == pytest.approx(0.25)
    assert score[0] == pytest.approx(0.5 * (0.8 * 0.25 + 0.2))
    # agreeing estimates keep the box and score higher
    np.testing.assert_allclose(fused[1], bt[1])
    assert score[1] == pytest.approx(0.8) and score[1] > score[0]
    # a failed pseudo box takes a confident prediction, centred on its point ...
    np.testing.assert_allclose(fused[2], [0, 0, 10, 10])
    assert score[2] == pytest.approx(0.9 * (0.8 * 0.5 + 0.2))
    # ... and stays failed when the prediction is not confident
    np.testing.assert_allclose(fused[3], bt[3])
    assert score[3] == 0.0
    # not recentred: the centre moves by the weights too
    f2, _, _ = fuse_boxes(bt[:1], [0.25], bp[:1], [0.75], recentre=False)
    np.testing.assert_allclose((f2[0, :2] + f2[0, 2:]) / 2, [0.25 * 5 + 0.75 * 10, 0.25 * 10 + 0.75 * 20])


@pytest.fixture(scope="module")
def trained(tmp_path_factory, one_torch_thread):
    """Two synthetic sequences, points and rough pseudo boxes (gt boxes scaled by 1.3 about
    their centres, a tenth failed), a copy without gt files and a tiny detector trained on it
    for one epoch."""
    from pstrack.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("refine")
    generate_dataset(root / "data", num_seqs=2, num_frames=8, num_objects=3, width=128, height=96, seed=3)
    rng = np.random.default_rng(0)
    for seq in find_sequences(root / "data"):
        gt = read_gt(seq)
        write_points(points_path(root / "points", seq.name), synthesize_points(gt, seq.width, seq.height))
        c = gt.xywh[:, :2] + gt.xywh[:, 2:] / 2
        wh = gt.xywh[:, 2:] * 1.3
        score = rng.uniform(0.3, 0.9, len(gt))
        score[rng.random(len(gt)) < 0.1] = 0.0
        rows = [f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.3f},0.9,0.8"
                for f, i, (x, y), (w, h), s in zip(gt.frame, gt.id, c - wh / 2, wh, score)]
        (root / "pseudo").mkdir(exist_ok=True)
        (root / "pseudo" / f"{seq.name}.txt").write_text("\n".join(rows) + "\n")
    shutil.copytree(root / "data", root / "nogt")
    for gt in (root / "nogt").glob("*/gt"):
        shutil.rmtree(gt)
    mp = pytest.MonkeyPatch()
    forbid_gt(mp)
    try:
        run = train(TrainConfig(data=str(root / "nogt"), labels="points", points=str(root / "points"),
                                pseudo=str(root / "pseudo"), out=str(root / "run"), input_size=(96, 128),
                                epochs=1, batch_size=4, progress=False, seed=0, threads=1,
                                model={"head_channels": 32, "embed_dim": 16}))
    finally:
        mp.undo()
    return root, run


def test_refine_without_gt_writes_every_row_and_resumes(trained, monkeypatch):
    root, run = trained
    forbid_gt(monkeypatch)
    out = root / "round1"
    assert main(["refine", "--run", str(run), "--data", str(root / "nogt"), "--points", str(root / "points"),
                 "--pseudo", str(root / "pseudo"), "--out", str(out), "--device", "cpu"]) == 0
    for seq in find_sequences(root / "nogt"):
        before = read_pseudo(root / "pseudo" / f"{seq.name}.txt").sorted()
        after = read_pseudo(out / f"{seq.name}.txt")
        np.testing.assert_array_equal(after.frame, before.frame)
        np.testing.assert_array_equal(after.id, before.id)
        assert np.all((after.score >= 0) & (after.score <= 1))
        assert np.all((after.s_seg >= 0) & (after.s_seg <= 1))           # flip agreement
        ok = before.score > 0
        # recentred: a refined box keeps its pseudo box's centre
        cb = before.xywh[ok, :2] + before.xywh[ok, 2:] / 2
        ca = after.xywh[ok, :2] + after.xywh[ok, 2:] / 2
        np.testing.assert_allclose(ca, cb, atol=1e-2)
    assert (out / "config.yaml").is_file()
    stamp = {p.name: p.stat().st_mtime_ns for p in out.glob("*.txt")}
    refine(RefineConfig(run=str(run), data=str(root / "nogt"), points=str(root / "points"),
                        pseudo=str(root / "pseudo"), out=str(out), device="cpu", batch_size=3))
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.txt")} == stamp   # nothing redone
    with pytest.raises(PstrackError, match="another config"):
        refine(RefineConfig(run=str(run), data=str(root / "nogt"), points=str(root / "points"),
                            pseudo=str(root / "pseudo"), out=str(out), device="cpu", flip=False))
    with pytest.raises(PstrackError, match="must differ"):
        refine(RefineConfig(run=str(run), data=str(root / "nogt"), points=str(root / "points"),
                            pseudo=str(root / "pseudo"), out=str(root / "pseudo"), device="cpu"))


def test_a_pseudo_box_without_its_point_is_an_error_naming_the_line(trained, tmp_path):
    root, run = trained
    pts = tmp_path / "points"
    shutil.copytree(root / "points", pts)
    f = min(pts.glob("*.txt"))
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[1:]) + "\n")
    with pytest.raises(PstrackError) as err:
        refine(RefineConfig(run=str(run), data=str(root / "nogt"), points=str(pts), pseudo=str(root / "pseudo"),
                            out=str(tmp_path / "out"), device="cpu"))
    assert "has no point" in str(err.value) and err.value.line is not None


def test_pipeline_rounds_refine_train_again_and_track_with_the_last_run(tmp_path, one_torch_thread, monkeypatch):
    from pstrack.pipeline import PipelineConfig, run_pipeline

    tiny = {"epochs": 1, "input_size": [96, 128], "batch_size": 4, "threads": 1,
            "model": {"head_channels": 16, "embed_dim": 8}}
    cfg = PipelineConfig(work=str(tmp_path / "work"), synth={"num_seqs": 2, "num_frames": 8, "num_objects": 3,
                                                            "width": 128, "height": 96, "seed": 2},
                         train_sequences=["synth-001"], eval_sequences=["synth-002"], train=tiny,
                         modes=["points"], rounds=1, refine={"batch_size": 4}, render=False, progress=False)
    tracked = []
    import pstrack.pipeline.steps as pipeline_module

    real = pipeline_module.track_dataset
    monkeypatch.setattr(pipeline_module, "track_dataset", lambda run, *a, **k: tracked.append(run) or real(run, *a, **k))
    results = run_pipeline(cfg, log=lambda *a: None)
    work = tmp_path / "work"
    for step in ("refine_round1", "train_points_round1", "track_points"):
        assert (work / "steps" / f"{step}.json").is_file(), step
    assert (work / "pseudo_round1" / "synth-001.txt").is_file()
    assert (work / "run_points_round1" / "model.pt").is_file()
    assert tracked == [work / "run_points_round1"]
    q = results["pseudo_quality"]["round1"]
    assert q["n_gt"] == results["pseudo_quality"]["tfp"]["n_gt"] > 0 and 0 <= q["mean_iou"] <= 1
    with pytest.raises(PstrackError, match="rounds"):
        PipelineConfig(rounds=-1)


def test_refine_resume_redoes_nothing_stale(trained, tmp_path, monkeypatch):
    """A rerun keeps a refined file only while it is the one written from the same inputs:
    a refined pseudo-box input changed in place is refused by name; a kept output changed
    since it was written is refused too."""
    root, run = trained
    forbid_gt(monkeypatch)
    pseudo = tmp_path / "pseudo"
    shutil.copytree(root / "pseudo", pseudo)
    out = tmp_path / "round1"
    args = ["refine", "--run", str(run), "--data", str(root / "nogt"), "--points", str(root / "points"),
            "--pseudo", str(pseudo), "--out", str(out), "--device", "cpu"]
    assert main(args) == 0
    victim = sorted(pseudo.glob("*.txt"))[0]
    lines = victim.read_text().splitlines()
    victim.write_text("\n".join(lines[:-1]) + "\n")             # one row fewer, same path
    with pytest.raises(PstrackError, match=f"refined pseudo-box file {victim.stem}.txt"):
        refine(RefineConfig(run=str(run), data=str(root / "nogt"), points=str(root / "points"),
                            pseudo=str(pseudo), out=str(out), device="cpu"))
    victim.write_text("\n".join(lines) + "\n")
    kept = out / victim.name
    kept.write_text(kept.read_text().replace(",", " ,", 1))
    with pytest.raises(PstrackError, match="changed after") as err:
        refine(RefineConfig(run=str(run), data=str(root / "nogt"), points=str(root / "points"),
                            pseudo=str(pseudo), out=str(out), device="cpu"))
    assert err.value.path == kept
