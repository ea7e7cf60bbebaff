"""The evaluation protocol: train / validation / score frame ranges, refusal of overlapping
ranges, BYTE's thresholds and the checkpoint chosen on validation frames, and the scored
frames read only to score (a frame-access spy over a whole pipeline run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pstrack.data.splits import carve_validation, resolve_split
from pstrack.errors import PstrackError

TINY = {"epochs": 2, "input_size": [96, 128], "batch_size": 4, "threads": 1,
        "model": {"head_channels": 16, "embed_dim": 8}}


# -- ranges --------------------------------------------------------------------------------
def test_default_split_is_the_half_protocol_with_validation_carved_from_training():
    s = resolve_split(num_frames=795)
    assert s.default and s.train == (1, 397) and s.score == (398, 795)
    assert s.fit == (1, 317) and s.val == (318, 397)          # last 20 %, rounded up
    given = resolve_split("1-397", "398-795", num_frames=795)
    assert not given.default and (given.fit, given.val, given.score) == ((1, 317), (318, 397), (398, 795))


def test_one_range_given_fills_the_other_side():
    assert resolve_split("1-100", None, num_frames=150).score == (101, 150)
    assert resolve_split(None, "51-150", num_frames=150).train == (1, 50)


@pytest.mark.parametrize("train, score, val, match", [
    ("1-400", "398-795", None, "overlap the scored frames"),
    ("1-795", None, None, "leave no frames to score"),
    (None, "1-300", None, "no earlier frames"),
    ("1-397", "398-795", "390-400", "overlap the scored frames|inside the training"),
    ("1-397", "398-795", "100-200", "start or the end"),
    ("1-397", "398-795", "1-397", "leave no training frames"),
])
def test_bad_ranges_are_refused(train, score, val, match):
    with pytest.raises(PstrackError, match=match):
        resolve_split(train, score, val, num_frames=795)


def test_disjoint_sequences_may_use_all_frames_and_validation_stays_on_training_side():
    s = resolve_split(None, None, num_frames=10, same_sequences=False)
    assert s.score is None and s.fit == (1, 8) and s.val == (9, 10)
    assert carve_validation((1, 397), (1, 80)) == ((81, 397), (1, 80))


# -- the threshold sweep --------------------------------------------------------------------
def test_sweep_picks_thresholds_that_keep_the_weak_true_detections():
    """Detections of two walking people score 0.35 (true) and a ghost 0.9 only on one frame:
    the sweep must choose a first-pass threshold <= 0.35, since above it nothing is tracked."""
    from pstrack.data.motio import MotTable
    from pstrack.eval.metrics import score_sequence, summarise
    from pstrack.eval.validation import detection_recall, link, threshold_grid

    frames = range(1, 31)
    rows, dets = [], {}
    for k in frames:
        boxes = np.array([[10 + k, 10, 30 + k, 60], [100 - k, 20, 120 - k, 70]], np.float32)
        for i, b in enumerate(boxes):
            rows.append((k, i + 1, b[0], b[1], b[2] - b[0], b[3] - b[1]))
        dets[k] = {"boxes": boxes, "scores": np.array([0.35, 0.35], np.float32), "embeddings": None}
    a = np.asarray(rows, np.float64)
    gt = MotTable(a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2:6].astype(np.float32),
                  np.ones(len(a), np.float32), np.zeros((len(a), 0)), np.arange(len(a)))
    assert detection_recall(dets, gt, 0.3) == 1.0 and detection_recall(dets, gt, 0.4) == 0.0
    hota = {}
    for p in threshold_grid():
        hota[(p["high_score_threshold"], p["new_track_threshold"])] = summarise(
            score_sequence(gt, link(dets, 25.0, p), frames=(1, 30)))["HOTA"]
    best = max(hota, key=hota.get)
    assert best[0] <= 0.35 and best[1] <= 0.35 and hota[best] > 0.5
    assert hota[(0.4, 0.5)] == 0.0


# -- the whole pipeline under a frame-access spy --------------------------------------------
def run_spied(cfg, gt_reads: list | None = None):
    """Run the pipeline of ``cfg`` with every frame read recorded as ``(step, frame)``;
    returns ``(results, reads)``. ``gt_reads``: also record the step of each gt read there."""
    from pstrack.data import groundtruth
    from pstrack.data.sequence import Sequence
    from pstrack.pipeline import Pipeline

    reads: list[tuple[str, int]] = []
    current = {"step": None}
    original_frame, original_step = Sequence.frame, Pipeline.step

    def frame(self, k):
        reads.append((current["step"], int(k)))
        return original_frame(self, k)

    def step(self, name, fn, *args, **kwargs):
        current["step"] = name
        return original_step(self, name, fn, *args, **kwargs)

    n = torch.get_num_threads()
    mp = pytest.MonkeyPatch()
    mp.setattr(Sequence, "frame", frame)
    mp.setattr(Pipeline, "step", step)
    if gt_reads is not None:
        real_read_gt = groundtruth.read_gt

        def read_gt(seq, *a, **k):
            gt_reads.append(current["step"])
            return real_read_gt(seq, *a, **k)

        mp.setattr(groundtruth, "read_gt", read_gt)   # what the pipeline and the other modules call
    try:
        results = Pipeline(cfg, log=lambda *a: None).run()
    finally:
        mp.undo()
        torch.set_num_threads(n)
    return results, reads


@pytest.fixture(scope="module")
def spied_run(tmp_path_factory):
    from pstrack.pipeline import PipelineConfig

    work = tmp_path_factory.mktemp("proto") / "work"
    cfg = PipelineConfig(work=str(work), synth={"num_seqs": 1, "num_frames": 14, "num_objects": 3,
                                                "width": 128, "height": 96, "seed": 2},
                         train_frames="1-10", eval_frames="11-14", val_every=1, train=dict(TINY),
                         render=False, progress=False)
    results, reads = run_spied(cfg)
    return work, results, reads


def test_scored_frames_are_read_only_to_score(spied_run):
    _, results, reads = spied_run
    scored = [(s, k) for s, k in reads if k >= 11]
    assert scored, "the spy saw no scored frame at all"
    assert {s for s, _ in scored} <= {"track_points", "track_box"}
    # the pseudo-labelling step (GrabCut's background model included) reads labelled frames only
    assert {k for s, k in reads if s in ("pseudo", "pseudo_picture")} <= set(range(1, 11))
    # validation frames are read while training (the choices), never trained on
    assert results["split"] == {"fit": "1-8", "val": "9-10", "score": "11-14", "default": False}


def test_choices_come_from_validation_and_are_saved(spied_run):
    from pstrack.eval.validation import choose_in_sweep

    work, results, _ = spied_run
    for mode in ("points", "box"):
        v = results["validation"][mode]
        assert v["frames"] == [9, 10] and v["epoch"] in (1, 2)
        rows = [json.loads(r) for r in (work / f"run_{mode}" / "validation.jsonl").read_text().splitlines()]
        assert [r["epoch"] for r in rows] == [1, 2]
        assert v["HOTA"] == max(r["HOTA"] for r in rows)
        assert (work / f"run_{mode}" / "val_best.pt").is_file()
        # BYTE's thresholds: by the default rule from the chosen epoch's sweep
        sweep = next(r for r in rows if r["epoch"] == v["epoch"])["sweep"]
        assert results["scores"][mode]["association"] == choose_in_sweep(sweep, "byte", "smoothed")[0]
        assert results["scores"][mode]["association_choice"] == "smoothed"
        saved = json.loads((work / "steps" / f"train_{mode}.json").read_text())["result"]
        assert saved["validation"]["association"] == v["association"]
        assert 0.0 <= results["scores"][mode]["recall"]["scored"] <= 1.0


def test_argmax_choice_relinks_a_byte_run_without_training_again(spied_run, tmp_path):
    import shutil

    from pstrack.pipeline import Pipeline, PipelineConfig

    work, results, _ = spied_run
    copy = tmp_path / "work"
    shutil.copytree(work, copy)
    cfg = PipelineConfig(work=str(copy), synth={"num_seqs": 1, "num_frames": 14, "num_objects": 3,
                                                "width": 128, "height": 96, "seed": 2},
                         train_frames="1-10", eval_frames="11-14", val_every=1, train=dict(TINY),
                         render=False, progress=False, association_choice="argmax")
    with pytest.raises(PstrackError, match="association_choice"):
        Pipeline(cfg, log=lambda *a: None).run()                  # a changed rule stops a rerun
    lines = []
    redo = Pipeline(cfg, log=lines.append, overwrite=True).run()
    assert any(line.startswith("[train_box] done before, skipped") for line in lines)
    for mode in ("points", "box"):
        assert redo["scores"][mode]["association"] == results["validation"][mode]["association"]
        assert redo["scores"][mode]["association_choice"] == "argmax"


def test_overlapping_ranges_refused_by_the_pipeline_and_the_commands(tmp_path, capsys):
    from helpers import make_sequence

    from pstrack.cli import main
    from pstrack.config import save_config
    from pstrack.pipeline import PipelineConfig, run_pipeline

    seq = make_sequence(tmp_path / "data", frames=12)
    cfg = PipelineConfig(work=str(tmp_path / "w"), data=str(seq), train_frames="1-8", eval_frames="6-12",
                         train=dict(TINY), progress=False)
    with pytest.raises(PstrackError, match="overlap the scored frames"):
        run_pipeline(cfg, log=lambda *a: None)
    assert not (tmp_path / "w" / "points").exists()             # refused before any step ran
    save_config(cfg, tmp_path / "pipe.yaml")
    assert main(["run", "--config", str(tmp_path / "pipe.yaml")]) == 2
    assert "overlap the scored frames" in capsys.readouterr().err
    assert main(["demo", "--data", str(seq), "--work", str(tmp_path / "d"),
                 "--train-frames", "1-12"]) == 2
    assert "leave no frames to score" in capsys.readouterr().err


@pytest.mark.slow
def test_refit_retrains_on_fit_and_validation_frames_with_the_choices_fixed(tmp_path):
    from pstrack.pipeline import Pipeline, PipelineConfig

    work = tmp_path / "work"
    cfg = PipelineConfig(work=str(work), synth={"num_seqs": 1, "num_frames": 14, "num_objects": 3,
                                                "width": 128, "height": 96, "seed": 2},
                         train_frames="1-10", eval_frames="11-14", val_every=1,
                         train={**TINY, "epochs": 3}, modes=["box"], refit=True, render=False, progress=False)
    results, reads = run_spied(cfg)
    chosen = results["validation"]["box"]
    refit = work / "run_box_refit"
    # the refit trains on fit + validation frames and stops at the epoch chosen on validation
    assert {k for s, k in reads if s == "refit_box"} == set(range(1, 11))
    epochs = (refit / "epochs.csv").read_text().splitlines()[1:]
    assert len(epochs) == chosen["epoch"] and (refit / "chosen.pt").is_file()
    saved = json.loads((work / "steps" / "refit_box.json").read_text())["result"]
    assert saved["weights"] == str(refit / "chosen.pt") and saved["validation"]["refit_frames"] == "1-10"
    # the thresholds chosen on the fitted run's validation are kept; scored frames are read only to score
    from pstrack.eval.validation import choose_in_sweep

    rows = [json.loads(r) for r in (work / "run_box" / "validation.jsonl").read_text().splitlines()]
    sweep = next(r for r in rows if r["epoch"] == chosen["epoch"])["sweep"]
    assert results["scores"]["box"]["association"] == choose_in_sweep(sweep, "byte", "smoothed")[0]
    assert {s for s, k in reads if k >= 11} == {"track_box"}
    # a rerun skips every finished step
    again = Pipeline(cfg, log=lambda *a: None).run()
    assert again["scores"]["box"]["combined"] == results["scores"]["box"]["combined"]


@pytest.mark.slow
def test_validation_chooses_the_associator_before_the_scored_frames_are_read(tmp_path):
    from pstrack.pipeline import Pipeline, PipelineConfig

    work = tmp_path / "work"
    cfg = PipelineConfig(work=str(work), synth={"num_seqs": 1, "num_frames": 14, "num_objects": 3,
                                                "width": 128, "height": 96, "seed": 2},
                         train_frames="1-10", eval_frames="11-14", val_every=1, train=dict(TINY),
                         modes=["points"], associators=["byte", "sort"], render=False, progress=False,
                         precision="fp32", association_choice="argmax")
    gt_reads = []
    results, reads = run_spied(cfg, gt_reads)
    choice = json.loads((work / "steps" / "associate_points.json").read_text())["result"]
    # the detector of the chosen checkpoint is run on the validation frames only, and the
    # points user's pseudo boxes, not gt, judge the candidates
    assert {k for s, k in reads if s == "associate_points"} == {9, 10}
    assert set(choice["candidates"]) == {"byte", "sort"}
    best = max(choice["candidates"].values(), key=lambda c: c["HOTA"])["HOTA"]
    assert choice["HOTA"] == best and choice["candidates"][choice["associator"]]["HOTA"] == best
    if choice["candidates"]["byte"]["HOTA"] == best:
        assert choice["associator"] == "byte"                    # ties: the first listed
    # the scored frames are linked by the chosen method and thresholds
    scored = results["scores"]["points"]
    assert (scored["associator"], scored["association"]) == (choice["associator"], choice["association"])
    assert results["validation"]["points"]["associator_choice"]["associator"] == choice["associator"]
    assert {s for s, k in reads if k >= 11} == {"track_points"}
    assert "associate_points" not in gt_reads and "track_points" in gt_reads
    again = Pipeline(cfg, log=lambda *a: None).run()             # a rerun skips every step
    assert again["scores"]["points"]["combined"] == scored["combined"]
    # gap filling, box smoothing, then the flip test, box NMS and bf16 detection (they detect the
    # validation and scored frames anew), change the linking steps only: the choice and the tracks are redone under each (a run
    # without --overwrite stops on the difference), the training is kept
    from dataclasses import replace

    assert scored["fill_gaps"] == cfg.fill_gaps == 20                # the default
    changed = cfg
    for key, value in (("fill_gaps", 3), ("smooth_seconds", 0.2), ("flip_test", True), ("nms_iou", 0.5),
                       ("precision", "bf16"),
                       ("association_choice", "smoothed")):
        changed = replace(changed, **{key: value})
        with pytest.raises(PstrackError, match="associate_points"):
            Pipeline(changed, log=lambda *a: None).run()
        lines = []
        redo = Pipeline(changed, log=lines.append, overwrite=True).run()
        assert any(line.startswith("[train_points] done before, skipped") for line in lines)
        assert "[associate_points] ..." in lines and "[track_points] ..." in lines
        assert redo["scores"]["points"][key] == value
    choice = json.loads((work / "steps" / "associate_points.json").read_text())["result"]
    assert choice["candidates"][choice["associator"]]["ranked_by"] == max(
        c["ranked_by"] for c in choice["candidates"].values())
    assert (redo["scores"]["points"]["associator"], redo["scores"]["points"]["association"]) == \
        (choice["associator"], choice["association"])


def test_smoothed_choice_prefers_a_plateau_to_a_lone_peak_along_the_score_cut():
    from pstrack.eval.validation import choose_in_sweep, smoothed_hota

    # SORT rows: a lone peak at cut 0.4 (min_iou 0.1), a plateau at 0.2-0.3; another min_iou
    # and another new-track offset are other curves, never neighbours
    def row(cut, hota, iou=0.1, off=0.0):
        return {"score_threshold": cut, "new_track_threshold": round(cut + off, 4), "min_iou": iou, "HOTA": hota}

    rows = [row(0.2, 0.66), row(0.3, 0.66), row(0.4, 0.68), row(0.5, 0.50),
            row(0.2, 0.10, iou=0.3), row(0.3, 0.10, off=0.1)]
    smooth = smoothed_hota(rows, "sort")
    assert smooth[:4] == pytest.approx([0.66, (0.66 + 0.66 + 0.68) / 3, (0.66 + 0.68 + 0.50) / 3, 0.59])
    assert smooth[4:] == pytest.approx([0.10, 0.10])          # alone on their curves
    assert choose_in_sweep(rows, "sort") == ({"score_threshold": 0.4, "new_track_threshold": 0.4,
                                              "min_iou": 0.1}, 0.68, 0.68)
    params, hota, ranked = choose_in_sweep(rows, "sort", "smoothed")
    assert params["score_threshold"] == 0.3 and hota == 0.66 and ranked == pytest.approx(2.0 / 3)
    # BYTE: the axis is the high threshold, the new-track threshold moves with it
    byte = [{"high_score_threshold": h, "new_track_threshold": round(h + o, 4), "HOTA": v}
            for (h, o), v in {(0.2, 0.0): 0.5, (0.3, 0.0): 0.7, (0.4, 0.0): 0.5, (0.2, 0.1): 0.62,
                              (0.3, 0.1): 0.62, (0.4, 0.1): 0.62}.items()]
    assert choose_in_sweep(byte, "byte")[0] == {"high_score_threshold": 0.3, "new_track_threshold": 0.3}
    assert choose_in_sweep(byte, "byte", "smoothed")[0] == {"high_score_threshold": 0.2, "new_track_threshold": 0.3}
    with pytest.raises(PstrackError, match="association choice must be one of argmax, smoothed"):
        choose_in_sweep(rows, "sort", "median")


@pytest.mark.parametrize("settings, match", [
    ({"associators": ["byte", "kalman"]}, "associators must be"),
    ({"associators": []}, "associators must be"),
    ({"associators": ["sort", "sort"]}, "associators must be"),
    ({"associators": ["byte", "sort"], "association": {"high_score_threshold": 0.3}}, "set one of the two"),
    ({"flip_test": "yes"}, "flip_test must be true or false"),
    ({"flip_test": True, "train": {"arch": "motip"}}, "flip_test is for the dense detector"),
    ({"precision": "half"}, "precision must be one of auto, bf16, fp32"),
    ({"nms_iou": 1.0}, r"nms_iou: the NMS IoU must be a number in \[0, 1\)"),
    ({"nms_iou": 0.5, "train": {"arch": "motip"}}, "nms_iou is for the dense detector"),
    ({"association_choice": "mean"}, "association_choice must be one of argmax, smoothed"),
    ({"precision": "bf16", "train": {"arch": "motip"}}, "precision bf16 is for the dense detector"),
])
def test_bad_associator_settings_are_refused(settings, match):
    from pstrack.pipeline import PipelineConfig

    with pytest.raises(PstrackError, match=match):
        PipelineConfig(**settings)
