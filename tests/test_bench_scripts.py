"""bench/ablations.py and bench/sparse.py end to end in their --smoke mode (a tiny synthetic
dataset, a tiny model, 1 epoch): every table row is produced by a run, the JSON and the
markdown hold every row, a rerun resumes instead of retraining, and a folder made with other
settings is refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import load_bench, run_bench


@pytest.fixture(scope="module")
def ablations():
    return load_bench("ablations")


@pytest.fixture(scope="module")
def sparse():
    return load_bench("sparse")




@pytest.fixture(scope="module")
def ablation_run(ablations, tmp_path_factory):
    work = tmp_path_factory.mktemp("abl") / "work"
    assert run_bench(ablations, ["--smoke", "--work", str(work)]) == 0
    return work, json.loads((work / "ablations.json").read_text())


@pytest.fixture(scope="module")
def sparse_run(sparse, tmp_path_factory):
    work = tmp_path_factory.mktemp("sparse") / "work"
    assert run_bench(sparse, ["--smoke", "--work", str(work)]) == 0
    return work, json.loads((work / "sparse.json").read_text())


# ----------------------------------------------------------------------------------------
# ablations
# ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_ablations_every_table_has_every_row(ablations, ablation_run):
    work, payload = ablation_run
    tables = payload["tables"]
    expected = {name: rows for name, rows in ablations.table_rows(
        ablations.build_parser().parse_args(["--smoke"])).items() if rows}
    assert set(tables) == set(expected) == {"components", "noise", "lambda_reg", "pewa_p", "pseudo"}
    assert [len(tables[t]) for t in ("components", "noise", "lambda_reg", "pewa_p", "pseudo")] == [6, 5, 4, 3, 11]
    text = (work / "ablations.md").read_text()
    for name, rows in tables.items():
        assert ablations.TITLES[name] in text
        assert [r["label"] for r in rows] == [lab for lab, _ in expected[name]]
        for r in rows:
            assert "error" not in r, r
            assert set(ablations.METRICS) <= set(r["metrics"])
            assert all(-1.0 <= r["metrics"][k] <= 1.0 for k in ablations.METRICS)
            assert 0.0 <= r["pseudo_quality"]["mean_iou"] <= 1.0
            assert f"| {r['label']} |" in text
    assert "Table S3 (segmenters) skipped" in text


@pytest.mark.slow
def test_ablation_rows_run_what_they_say(ablation_run):
    work, payload = ablation_run
    t = payload["tables"]
    runs = sorted(p.name for p in (work / "runs").iterdir())
    assert len(runs) == len({r["run"] for rows in t.values() for r in rows}) == 14
    # rows of one setting share a run: full PS-Track = noise 0 = p 1 = default lambda_reg
    full = [t["components"][3], t["noise"][0], t["pewa_p"][2], t["lambda_reg"][3]]
    assert len({r["run"] for r in full}) == 1 and len({json.dumps(r["metrics"]) for r in full}) == 1
    assert t["components"][2]["run"] == t["pewa_p"][0]["run"]          # p = 0 is "no PEWA"

    def cfg(run):
        return json.loads((work / "runs" / run / "row.json").read_text())

    naive, tfp_l1, tfp_ugl = (cfg(t["components"][i]["run"]) for i in range(3))
    # the documented rows' pseudo boxes were made before TFP's width calibration
    assert naive["pseudo"] == {"width_scale": 1.0, "negatives": False, "prior": False}
    assert tfp_l1["pseudo"] == {"width_scale": 1.0}
    assert naive["precision"] == tfp_ugl["precision"] == "fp32"          # ... and detected in float32
    assert naive["association_choice"] == tfp_ugl["association_choice"] == "argmax"   # ... by the argmax
    assert naive["smooth_seconds"] == tfp_ugl["smooth_seconds"] == 0.0   # ... and not smoothed
    assert naive["train"]["model"]["box_loss"] == tfp_l1["train"]["model"]["box_loss"] == "l1"
    assert tfp_ugl["train"]["model"]["box_loss"] == "ugl" and not tfp_ugl["train"]["model"]["use_pewa"]
    assert cfg(t["pewa_p"][1]["run"])["train"]["model"]["pewa_p"] == 0.5
    l1_pewa = cfg(t["components"][4]["run"])["train"]["model"]
    assert l1_pewa["box_loss"] == "l1" and l1_pewa["use_pewa"] and l1_pewa["pewa_p"] == 1
    laplace = cfg(t["components"][5]["run"])["train"]["model"]
    assert laplace["box_loss"] == "ugl-laplace" and laplace["use_pewa"] and laplace["pewa_p"] == 1
    assert [cfg(r["run"])["noise_sigma"] for r in t["noise"]] == [0, 8, 16, 32, 48]
    assert [cfg(r["run"])["train"]["model"]["lambda_reg"] for r in t["lambda_reg"][:3]] == [1, 2, 3]
    assert len({json.dumps(cfg(r)["train"]["epochs"]) + str(cfg(r)["seed"]) for r in runs}) == 1
    # the naive row trained on naive pseudo boxes, and its quality is what table 5 shows
    step = json.loads((work / "runs" / t["components"][0]["run"] / "steps" / "pseudo.json").read_text())
    assert step["result"]["mean_iou"] == t["pseudo"][0]["pseudo_quality"]["mean_iou"]


@pytest.mark.slow
def test_ablations_resume_merge_and_refuse(ablations, ablation_run, capsys):
    work, payload = ablation_run
    model = work / "runs" / payload["tables"]["noise"][1]["run"] / "run_points" / "model.pt"
    before = model.stat().st_mtime_ns
    assert run_bench(ablations, ["--smoke", "--work", str(work), "--only", "noise"]) == 0
    assert model.stat().st_mtime_ns == before                               # resumed, not retrained
    again = json.loads((work / "ablations.json").read_text())
    assert set(again["tables"]) == set(payload["tables"])                  # other tables kept
    assert again["tables"]["noise"] == payload["tables"]["noise"]
    capsys.readouterr()
    assert run_bench(ablations, ["--smoke", "--work", str(work), "--only", "noise", "--seed", "3"]) == 2
    assert "other settings" in capsys.readouterr().err
    assert run_bench(ablations, ["--smoke", "--work", str(work), "--only", "segmenter"]) == 2
    # a subset of the noise rows reads the finished ones back (the lock lets a second
    # process wait for a shared row, then resume it)
    assert run_bench(ablations, ["--smoke", "--work", str(work), "--only", "noise", "--sigmas", "16,0"]) == 0
    sub = json.loads((work / "ablations.json").read_text())["tables"]["noise"]
    assert [r["label"] for r in sub] == ["0", "16"]
    assert sub == [r for r in payload["tables"]["noise"] if r["label"] in ("0", "16")]
    assert model.stat().st_mtime_ns == before


def test_ablations_keep_their_documented_recipe_without_copy_paste(ablations):
    import argparse

    pets = load_bench("pets")
    assert pets.RECIPE["copy_paste_p"] == 0.5                    # the headline recipe has it ...
    args = argparse.Namespace(smoke=False, data="PETS", epochs=8, input_size="288x384", batch_size=8,
                              threads=1, seed=0, refit=False)
    train = ablations.protocol(args)["train"]
    assert train["copy_paste_p"] == 0.0                          # ... the documented ablation rows not
    assert {k: v for k, v in train.items() if k not in ("copy_paste_p", "epochs", "threads")} == \
        {k: v for k, v in pets.RECIPE.items() if k not in ("copy_paste_p", "epochs")}


def test_ablation_value_lists_parse_sorted_and_refuse_bad_lists(ablations):
    assert ablations.parse_numbers("16, 0,8") == [0.0, 8.0, 16.0]
    for bad in ("", "a,b", "-4"):
        with pytest.raises(SystemExit, match="--lambdas"):
            ablations.parse_numbers(bad, "--lambdas")
    args = ablations.build_parser().parse_args(["--lambdas", "20,1"])
    rows = ablations.table_rows(args)["lambda_reg"]
    assert [lab for lab, _ in rows] == ["1", "5 (default)", "20"]
    assert rows[1][1].slug == ablations.Setting().slug


# ----------------------------------------------------------------------------------------
# sparse
# ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_sparse_table_has_every_k(sparse, sparse_run):
    work, payload = sparse_run
    rows = payload["rows"]
    assert [r["K"] for r in rows] == [1, 2, 5, 10]
    text = (work / "sparse.md").read_text()
    for r in rows:
        assert "error" not in r, r
        assert set(sparse.METRICS) <= set(r["metrics"])
        assert 0.0 <= r["pseudo_quality"]["mean_iou"] <= 1.0
        assert text.count(f"\n| {r['K']} | {r['keyframes']['clicks']} |") == 1
    clicks = [r["keyframes"]["clicks"] for r in rows]
    assert clicks == sorted(clicks, reverse=True) and clicks[0] > clicks[-1]
    k1 = rows[0]["point_error"]
    assert k1["mean"] == 0.0 and k1["n_propagated"] == 0 and k1["missing"] == 0
    assert rows[1]["point_error"]["n_propagated"] > 0
    assert 0.0 < rows[1]["point_error"]["propagated_mean"] < 20.0       # pixels: filled, not exact
    assert "K = 5 against K = 1" in text


@pytest.mark.slow
def test_sparse_clicks_are_the_keyframes_of_the_training_frames(sparse_run):
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import find_sequences
    from pstrack.labels.points import read_points

    work, payload = sparse_run
    first, last = (int(v) for v in payload["protocol"]["train_frames"].split("-"))
    seqs = find_sequences(work / "data")
    for r in payload["rows"]:
        k, folder = r["K"], work / f"k{r['K']}-kalman-noise0"
        n = 0
        for seq in seqs:
            gt = read_gt(seq)
            f = gt.frame[(gt.frame >= first) & (gt.frame <= last)]
            n += int(np.count_nonzero((f - 1) % k == 0))
            keys = read_points(folder / "keyframes" / f"{seq.name}.txt")
            assert set(np.unique(keys.frame)) <= set(range(first, last + 1, k))
            filled = read_points(folder / "points" / f"{seq.name}.txt")
            assert filled.frame.max() <= last                     # nothing invented past the training frames
        assert r["keyframes"]["clicks"] == n


def test_sparse_refuses_bad_ks(sparse, tmp_path, capsys):
    assert run_bench(sparse, ["--smoke", "--work", str(tmp_path), "--ks", "1,x"]) == 2
    assert run_bench(sparse, ["--smoke", "--work", str(tmp_path), "--ks", "0,2"]) == 2
    assert "--ks" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------
# pseudo_quality --vary
# ----------------------------------------------------------------------------------------
def test_pseudo_quality_vary_parses_one_setting_and_refuses_others():
    pq = load_bench("pseudo_quality")
    assert pq.vary_settings("") == [("", {})]
    rows = pq.vary_settings("denoise_accel_px=0.25,1")
    assert rows == [(", denoise_accel_px=0.25", {"denoise_accel_px": 0.25}),
                    (", denoise_accel_px=1", {"denoise_accel_px": 1})]
    for over in (o for _, o in rows):        # each row's settings make a valid TFP config
        assert pq.PseudoConfig(**over).denoise_accel_px == over["denoise_accel_px"]
    for bad in ("not_a_setting=1", "denoise_accel_px", "denoise_accel_px="):
        with pytest.raises(SystemExit, match="--vary wants KEY=V1,V2"):
            pq.vary_settings(bad)


def test_pets_cross_video_scores_are_made_again_for_other_weights_or_linking(tmp_path, monkeypatch):
    """bench/pets.py keeps a cross-video score per seed; it is reused only for the same
    weights (fitted or refitted model) and the same linking, never for another model's."""
    from helpers import make_sequence

    import pstrack.track.dataset as dataset_module

    pets = load_bench("pets")
    data = make_sequence(tmp_path / "data", "seqA", frames=3)
    calls, precisions = [], []

    class Result:
        fps = 30.0

    def fake_track(run, data_, out, device, **kw):
        calls.append((Path(run).name, Path(kw["weights"]).name if kw["weights"] else None, kw["fill_gaps"]))
        precisions.append(kw["precision"])
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "seqA.txt").write_text("1,1,10,10,20,40,0.9,-1,-1,-1\n")
        return {"seqA": Result()}

    monkeypatch.setattr(dataset_module, "track_dataset", fake_track)
    work = tmp_path / "seed0"
    for run in ("run_box", "run_box_refit"):
        (work / run).mkdir(parents=True)
        (work / run / ("chosen.pt" if run.endswith("refit") else "val_best.pt")).write_bytes(b"w")
    results = {"scores": {"box": {"associator": "sort", "association": {"score_threshold": 0.3}, "fill_gaps": 20}}}
    first = pets.score_models(work, data, results, "cross", refit=False)
    assert calls == [("run_box", "val_best.pt", 20)] and "HOTA" in first["box"]
    assert pets.score_models(work, data, results, "cross", refit=False) == first and len(calls) == 1
    pets.score_models(work, data, results, "cross", refit=True)                  # the refitted model
    assert calls[-1] == ("run_box_refit", "chosen.pt", 20)
    results["scores"]["box"]["fill_gaps"] = 0                                    # other linking
    pets.score_models(work, data, results, "cross", refit=True)
    assert calls[-1] == ("run_box_refit", "chosen.pt", 0) and len(calls) == 3
    assert precisions == ["fp32"] * 3                     # a results file from before the setting
    results["scores"]["box"]["precision"] = "bf16"                               # detected in bf16
    pets.score_models(work, data, results, "cross", refit=True)
    assert len(calls) == 4 and precisions[-1] == "bf16"


def test_recall_regions_counts_each_gt_box_in_its_groups():
    from pstrack.data.motio import MotTable
    from pstrack.eval.validation import found_gt_boxes

    regions = load_bench("recall_regions")
    # a 300 x 300 frame: a tall person top-left (found), a short one bottom-right (missed),
    # and two overlapping ones in the middle (one found, one only by a detection below the cut)
    xywh = np.array([[10, 10, 30, 95], [250, 250, 20, 40], [120, 120, 30, 70], [130, 120, 30, 70]], np.float32)
    gt = MotTable(np.ones(4, int), np.arange(4), xywh, np.ones(4, np.float32), np.zeros((4, 0)), np.arange(4))
    boxes = np.array([[10, 10, 40, 105], [120, 120, 150, 190], [130, 120, 160, 190]], np.float32)
    det = {"boxes": boxes, "scores": np.array([0.9, 0.8, 0.2], np.float32)}
    assert found_gt_boxes(gt.xyxy, det, 0.3).tolist() == [True, False, True, False]
    assert found_gt_boxes(gt.xyxy, det, 0.1).tolist() == [True, False, True, True]
    counts = regions.found_by_group({1: det}, gt, 0.3, 300, 300)
    assert counts["all"] == [2, 4]
    assert counts["top"] == [1, 1] and counts["bottom"] == [0, 1] and counts["middle"] == [1, 2]
    assert counts["left"] == [1, 1] and counts["right"] == [0, 1] and counts["centre"] == [1, 2]
    assert counts["h >= 90"] == [1, 1] and counts["h < 60"] == [0, 1] and counts["h 60-90"] == [1, 2]
    assert counts["overlap 0"] == [1, 2] and counts["overlap >= 0.3"] == [1, 2]    # IoU 20/40 = 0.5
    rows = regions.table(counts, counts)
    assert rows[0] == "| all | 50.0 (4) | 50.0 (4) | 0.0 |"


# ----------------------------------------------------------------------------------------
# heldout
# ----------------------------------------------------------------------------------------
def test_heldout_pseudo_only_table_and_the_clicked_scored_split(tmp_path, capsys):
    """``bench/heldout.py --pseudo-only`` on a tiny synthetic look: the table has its columns
    and one row per sequence plus the mean row; clicks and pseudo boxes lie on the clicked
    half only (frames 1-5 of 10), though the scored half has gt; a rerun resumes."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import find_sequences
    from pstrack.labels.points import read_points
    from pstrack.labels.pseudo_boxes import read_pseudo

    heldout = load_bench("heldout")
    work = tmp_path / "work"
    argv = ["--pseudo-only", "--seqs", "synth-plain", "--synth-frames", "10", "--seeds", "0,1",
            "--noise", "2", "--work", str(work)]
    assert run_bench(heldout, argv) == 0
    out = capsys.readouterr().out
    start = out.index("| " + " | ".join(heldout.COLUMNS) + " |")
    lines = out[start:].split("\n\n")[0].splitlines()
    assert len(lines) == 4                       # header, rule, synth-plain, mean
    ugl = [ln for ln in out.split("Where UGL's box loss goes")[1].splitlines() if ln.startswith("| synth")]
    assert len(ugl) == 1 and all(0.0 <= float(c) <= 1.0 for c in ugl[0].strip("|").split("|")[1:3])
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[:3] == ["synth-plain", "1-5 / 6-10", "0,1"]
    assert 0.0 < float(cells[3].split()[0]) <= 1.0 and cells[5:] == ["-", "-", "-"]
    assert lines[3].startswith("| mean over 1 |")

    seq = find_sequences(work / "data" / "synth-plain-10")[0]
    gt = read_gt(seq)
    assert gt.frame.max() == 10
    folders = sorted(work.glob("synth-plain/pseudo-*/noise2-seed*"))
    assert [f.name for f in folders] == ["noise2-seed0", "noise2-seed1"]
    for f in folders:
        pts = read_points(f / "points" / f"{seq.name}.txt", seq.width, seq.height)
        boxes = read_pseudo(f / "pseudo" / f"{seq.name}.txt")
        assert set(pts.frame.tolist()) == set(gt.frame[gt.frame <= 5].tolist())
        assert len(boxes) and boxes.frame.max() <= 5
    a, b = (read_points(f / "points" / f"{seq.name}.txt", seq.width, seq.height) for f in folders)
    assert not np.array_equal(a.xy, b.xy)        # each seed draws its own click noise

    stamp = (folders[0] / "quality.json").stat().st_mtime_ns
    assert run_bench(heldout, argv) == 0          # resumed: nothing made again
    assert (folders[0] / "quality.json").stat().st_mtime_ns == stamp


def test_heldout_set_and_seqs_refuse_unknown_names():
    heldout = load_bench("heldout")
    assert heldout.parse_sets(["pseudo.width_scale=0.9", "train.model.pewa_p=0.5"]) == {
        "pseudo": {"width_scale": 0.9}, "train": {"model": {"pewa_p": 0.5}}, "pipeline": {}}
    with pytest.raises(SystemExit, match="not a pseudo setting"):
        heldout.parse_sets(["pseudo.no_such=1"])
    with pytest.raises(SystemExit, match="unknown sequence"):
        heldout.resolve_sequences("nowhere", Path("unused"), 10)
