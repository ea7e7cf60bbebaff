"""The whole pipeline on a tiny synthetic dataset: every step runs, results and the report
are written, a rerun skips finished steps, and the points run never reads gt to train."""

from __future__ import annotations

import json

import pytest
import torch

from pstrack.cli import main
from pstrack.config import save_config
from pstrack.eval.metrics import evaluate
from pstrack.pipeline import PipelineConfig, results_table, run_pipeline

TINY = {"epochs": 1, "input_size": [96, 128], "batch_size": 4, "threads": 1,
        "model": {"head_channels": 16, "embed_dim": 8}}


def _cfg(work) -> PipelineConfig:
    return PipelineConfig(work=str(work), synth={"num_seqs": 2, "num_frames": 10, "num_objects": 3,
                                                 "width": 128, "height": 96, "seed": 1},
                          train_sequences=["synth-001"], eval_sequences=["synth-002"], train=dict(TINY),
                          render=True, progress=False)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    n = torch.get_num_threads()
    work = tmp_path_factory.mktemp("pipe") / "work"
    results = run_pipeline(_cfg(work), log=lambda *a: None)
    torch.set_num_threads(n)
    return work, results


def test_every_step_leaves_its_output(finished):
    work, results = finished
    for step in ("synth", "points", "pseudo", "pseudo_picture", "train_points", "track_points",
                 "train_box", "track_box"):
        assert (work / "steps" / f"{step}.json").is_file(), step
    assert (work / "pseudo" / "synth-001.txt").is_file() and not (work / "pseudo" / "synth-002.txt").exists()
    assert not (work / "points" / "synth-002.txt").exists()      # no labels of the held-out sequence
    for mode in ("points", "box"):
        assert (work / f"run_{mode}" / "model.pt").is_file()
        assert (work / f"tracks_{mode}" / "synth-002.txt").is_file()
        assert (work / f"tracks_{mode}" / "synth-002.mp4").is_file()
        combined = results["scores"][mode]["combined"]
        again = evaluate(work / "data" / "synth-002", work / f"tracks_{mode}")["combined"]
        for key in ("HOTA", "DetA", "AssA", "MOTA", "IDF1"):    # the files written score as reported
            assert combined[key] == pytest.approx(again[key], abs=1e-9), (mode, key)
    assert set(results["ratio"]) == {"HOTA", "DetA", "AssA", "MOTA", "IDF1"}
    assert 0 < results["pseudo_quality"]["tfp"]["n_gt"] == results["pseudo_quality"]["naive"]["n_gt"]
    on_disk = json.loads((work / "results.json").read_text())
    assert on_disk["scores"]["box"]["combined"]["HOTA"] == results["scores"]["box"]["combined"]["HOTA"]
    page = (work / "report.html").read_text()
    assert "HOTA" in page and "losses.png" in page and ".mp4" in page and "pseudo_picture" in page
    assert "| points |" in results_table(results)


def test_rerun_skips_finished_steps(finished):
    work, results = finished
    said = []
    again = run_pipeline(_cfg(work), log=said.append)
    assert sum("skipped" in s for s in said) == 8
    assert again["scores"] == json.loads(json.dumps(results["scores"]))


def _stops_then_overwrites(finished, tmp_path, step: str, edit, match: str) -> list[str]:
    """Copy the finished work folder, ``edit`` the record of ``step``'s marker, check that a
    rerun stops with ``match``; return the lines of a rerun with overwrite."""
    import shutil

    from pstrack.errors import PstrackError

    work = tmp_path / "work"
    shutil.copytree(finished[0], work)
    marker = work / "steps" / f"{step}.json"
    info = json.loads(marker.read_text())
    edit(info["record"])
    marker.write_text(json.dumps(info))
    with pytest.raises(PstrackError, match=match):
        run_pipeline(_cfg(work), log=lambda *a: None)
    said = []
    n = torch.get_num_threads()
    run_pipeline(_cfg(work), log=said.append, overwrite=True)
    torch.set_num_threads(n)
    return said


def test_boxes_made_under_other_pseudo_defaults_stop_the_rerun(finished, tmp_path):
    """A work folder whose pseudo boxes were made when a default was another (an upgrade
    changed it) stops at the pseudo step and names the setting; --overwrite redoes the
    pseudo boxes and keeps the box training (the steps after pseudo follow the digest of its
    record, as for any setting)."""
    from pstrack.pseudo.labelling import PseudoConfig

    now = PseudoConfig().width_scale

    def older_default(record):
        record["settings"]["pseudo_defaults"]["width_scale"] = now + 0.1

    said = _stops_then_overwrites(finished, tmp_path, "pseudo", older_default,
                                  rf"step pseudo .*pseudo_defaults.width_scale: {now + 0.1} -> {now}")
    assert "[pseudo] ..." in said
    assert any(s.startswith("[train_box] done before, skipped") for s in said)


def test_run_command_reads_a_config_file(tmp_path, capsys):
    cfg = _cfg(tmp_path / "w")
    cfg.modes = ["box"]
    cfg.render = False
    save_config(cfg, tmp_path / "pipe.yaml")
    n = torch.get_num_threads()
    assert main(["run", "--config", str(tmp_path / "pipe.yaml")]) == 0
    torch.set_num_threads(n)
    out = capsys.readouterr().out
    assert "| box |" in out and "report:" in out
    assert not (tmp_path / "w" / "pseudo").exists()


def test_bad_mode_is_refused():
    from pstrack.errors import PstrackError

    with pytest.raises(PstrackError, match="modes"):
        PipelineConfig(modes=["boxes"])


def test_a_marker_of_another_record_schema_stops_the_rerun_in_one_line(finished, tmp_path):
    """Records carry a schema number; a marker written under another one (an older pstrack,
    whose records left settings out when they were off) matches nothing: the rerun stops
    naming the step and the schema, and --overwrite redoes it."""
    said = _stops_then_overwrites(finished, tmp_path, "track_box", lambda record: record.pop("schema", None),
                                  r"step track_box was recorded by another pstrack \(record schema 1, this one writes 2")
    assert "[track_box] ..." in said and any(s.startswith("[train_box] done before, skipped") for s in said)


def test_a_finished_steps_file_changed_since_stops_the_rerun(finished, tmp_path):
    """A resume keeps a finished step only while the files it wrote are as it left them: a
    tracks file edited by hand stops the rerun naming it; --overwrite writes it again."""
    import shutil

    from pstrack.errors import PstrackError

    work = tmp_path / "work"
    shutil.copytree(finished[0], work)
    tracks = work / "tracks_points" / "synth-002.txt"
    original = tracks.read_bytes()
    info = json.loads((work / "steps" / "track_points.json").read_text())
    assert "tracks_points/synth-002.txt" in info["outputs"]
    tracks.write_bytes(original + b"1,99,10,10,20,40,1,-1,-1,-1\n")       # a track added by hand
    with pytest.raises(PstrackError, match="output tracks_points/synth-002.txt is not the file") as err:
        run_pipeline(_cfg(work), log=lambda *a: None)
    assert err.value.path == tracks
    said = []
    n = torch.get_num_threads()
    run_pipeline(_cfg(work), log=said.append, overwrite=True)
    torch.set_num_threads(n)
    assert "[track_points] ..." in said
    assert tracks.read_bytes() == original
