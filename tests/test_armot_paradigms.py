"""bench/paradigms.py (the paper's Table 7 on PETS09-S2L1): its dry run names the three arms'
commands under the one validation protocol and runs nothing; its table averages the seeds
and gives each arm's point / box ratio beside the paper's. And bench/armot_tiny.py's
detection replay: one detector pass per sequence, whatever the number of threshold passes."""

from __future__ import annotations

import json

from helpers import load_bench

paradigms = load_bench("paradigms")


def test_dry_run_prints_each_arm_under_the_protocol_and_runs_nothing(tmp_path, capsys):
    assert paradigms.main(["--work", str(tmp_path / "w"), "--seeds", "0,1", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[1].rsplit("/", 1)[1] for line in lines] == ["pets.py", "motip_tiny.py", "armot_tiny.py"] * 2
    for line in lines[1:3] + lines[4:6]:
        assert "--fit 1-317 --val 318-397 --score 398-795" in line and "--modes box,points" in line
    assert "--pets-labels " + str(tmp_path / "w" / "dense" / "seed1") in lines[5]
    assert not (tmp_path / "w").exists()


def test_table_averages_the_seeds_and_gives_the_ratios(tmp_path):
    work = tmp_path / "w"
    figures = {"box": 0.5, "points": 0.4}
    for seed, shift in ((0, 0.0), (1, 0.1)):
        dense = work / "dense" / f"seed{seed}"
        dense.mkdir(parents=True)
        scores = {m: {"combined": {k: v + shift for k in paradigms.KEYS}} for m, v in figures.items()}
        (dense / "pets.json").write_text(json.dumps({"scores": scores}))
        for arm in ("motip", "armot"):
            d = work / arm / f"seed{seed}"
            d.mkdir(parents=True)
            for m, v in figures.items():
                (d / f"result_{m}.json").write_text(json.dumps({"row": {k: v / 2 + shift for k in paradigms.KEYS}}))
    text = paradigms.table(paradigms.read_rows(work))
    assert "| BYTE (dense) | box | 2 | 55.0 (50.0-60.0) |" in text
    assert "| AR-MOT | points | 2 | 25.0 (20.0-30.0) |" in text
    assert "BYTE (dense): point / box HOTA 0.82 (paper 0.91)" in text       # 45 / 55
    assert "MOTIP: point / box HOTA 0.83 (paper 0.81)" in text               # 25 / 30
    assert "AR-MOT: point / box HOTA 0.83 (paper 0.87)" in text


def test_the_armot_bench_detects_each_sequence_once_across_threshold_passes():
    armot_tiny = load_bench("armot_tiny")
    calls = []

    class Detector:
        def detect_frames(self, frames):
            calls.append(list(frames))
            return [{"frame": f} for f in frames]

    replay = armot_tiny.ReplayDetector(Detector())
    for _ in range(3):                                  # three threshold pairs
        for name in ("a", "b"):
            replay.start(name)
            assert [replay.detect_frames([f"{name}{k}"]) for k in range(2)] == [
                [{"frame": f"{name}0"}], [{"frame": f"{name}1"}]]
    assert calls == [["a0"], ["a1"], ["b0"], ["b1"]]
