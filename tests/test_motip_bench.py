"""bench/motip_tiny.py --pets-labels on a small synthetic sequence standing in for PETS09-S2L1:
both label modes train on the fit frames and score, the points mode chooses its thresholds
before any ground truth is read, a rerun keeps the finished modes, and bad ranges or a seed
folder without labels are refused."""

from __future__ import annotations

import json

import pytest
from helpers import load_bench, run_bench


@pytest.fixture(scope="module")
def bench():
    return load_bench("motip_tiny")


@pytest.fixture(scope="module")
def seed_folder(tmp_path_factory):
    """A one-sequence dataset with a bench/pets.py-like seed folder: points/ and pseudo/."""
    from pstrack.commands.points import make_points
    from pstrack.data.synthetic import generate_dataset
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label

    root = tmp_path_factory.mktemp("motip_pets")
    (seq,) = generate_dataset(root / "data", num_seqs=1, num_frames=30, num_objects=3, seed=3,
                              width=160, height=128)
    labels = root / "seed0"
    make_points(root / "data", labels / "points", seed=0)
    pseudo_label(PseudoConfig(data=str(root / "data"), points=str(labels / "points"),
                              out=str(labels / "pseudo")), progress=False)
    return seq, labels, root


def _argv(seq, labels, work, *extra):
    return ["--pets-labels", str(labels), "--pets-data", str(seq), "--pets-size", "64x96",
            "--steps", "2", "--fit", "1-16", "--val", "17-20", "--score", "21-30",
            "--work", str(work), "--threads", "1", *extra]




@pytest.mark.slow
def test_pets_mode_trains_both_modes_chooses_before_reading_gt_and_resumes(bench, seed_folder,
                                                                           monkeypatch, capsys):
    from pstrack.data import groundtruth

    seq, labels, root = seed_folder
    events = []
    real_read_gt, real_track = groundtruth.read_gt, bench.track_frames

    def read_gt(*a, **k):
        events.append("gt")
        return real_read_gt(*a, **k)

    def track_frames(model, input_size, seq_, frames, *a, **k):
        events.append(("track", tuple(frames)))
        return real_track(model, input_size, seq_, frames, *a, **k)

    monkeypatch.setattr(groundtruth, "read_gt", read_gt)
    monkeypatch.setattr(bench, "track_frames", track_frames)
    work = root / "work"
    assert run_bench(bench, _argv(seq, labels, work, "--modes", "points")) == 0
    grid = len(bench.THRESHOLD_GRID)
    assert events[:grid] == [("track", (17, 20))] * grid          # points: chosen on pseudo boxes
    assert events[grid:] == ["gt", ("track", (21, 30))]           # gt read for the score only

    assert run_bench(bench, _argv(seq, labels, work, "--modes", "points,box")) == 0
    out = capsys.readouterr().out
    assert f"kept from {work / 'result_points.json'}" in out
    for mode in ("points", "box"):
        row = json.loads((work / f"result_{mode}.json").read_text())["row"]
        assert set(bench.FIGURES) <= set(row)
        assert (row["det_thresh"], row["newborn_thresh"]) in bench.THRESHOLD_GRID
        assert (work / f"tracks_{mode}" / f"{seq.name}.txt").is_file()
    assert "point / box HOTA" in out or json.loads((work / "result_box.json").read_text())["row"]["HOTA"] == 0


def test_pets_mode_refuses_overlapping_ranges_and_missing_labels(bench, seed_folder, tmp_path):
    seq, labels, _ = seed_folder
    with pytest.raises(SystemExit, match="disjoint"):
        run_bench(bench, _argv(seq, labels, tmp_path / "w", "--val", "10-20"))
    with pytest.raises(SystemExit, match="not found"):
        run_bench(bench, _argv(seq, tmp_path / "nothing", tmp_path / "w"))


@pytest.mark.slow
def test_points_giou_comes_from_the_yaml_or_the_flag_and_is_kept_with_the_result(bench, seed_folder,
                                                                                 monkeypatch, tmp_path):
    import yaml

    from pstrack.model import motip

    seq, labels, _ = seed_folder
    yaml_giou = yaml.safe_load((bench.ROOT / "configs" / "motip_tiny.yaml").read_text())["model"]["lambda_giou"]
    built = []
    real_build = motip.build_motip

    def build_motip(cfg):
        built.append((cfg.use_pewa, cfg.box_loss, cfg.lambda_giou))
        return real_build(cfg)

    monkeypatch.setattr(motip, "build_motip", build_motip)
    assert run_bench(bench, _argv(seq, labels, tmp_path / "w", "--modes", "points,box")) == 0
    # built[0]: the initial weights of tiny_setup; then points (PS-Track) and box (MOTIP's losses)
    assert built[1:] == [(True, "ugl", yaml_giou), (False, "l1", 0.4)]
    built.clear()
    work = tmp_path / "paper"
    assert run_bench(bench, _argv(seq, labels, work, "--modes", "points", "--points-giou", "0")) == 0
    assert built[1:] == [(True, "ugl", 0.0)]                   # the paper's single term
    assert json.loads((work / "result_points.json").read_text())["settings"]["points_giou"] == 0.0
