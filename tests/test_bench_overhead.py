"""bench/overhead.py (the paper's Table S2) and bench/track_speed.py in their smoke modes:
every row is measured, PEWA adds parameters only to the training graph and leaves the
inference FLOPs unchanged, the table holds every row; the tracking split and the
prefetching loop's equal tracks."""

from __future__ import annotations

import json
import re

import pytest
from helpers import load_bench, run_bench


@pytest.mark.slow
def test_overhead_smoke_rows(tmp_path, capsys):
    overhead = load_bench("overhead")
    out = tmp_path / "rows.json"
    assert run_bench(overhead, ["--smoke", "--threads", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [(r["arm"], r["variant"]) for r in rows] == [
        ("dense", "baseline"), ("dense", "PS-Track (PEWA + UGL)"),
        ("motip", "baseline"), ("motip", "PS-Track (PEWA + UGL)")]
    for base, ps in (rows[0:2], rows[2:4]):
        assert not base["pewa"] and ps["pewa"] and ps["ugl"]
        assert ps["params_m"] > base["params_m"]                 # PEWA's branch is trained
        assert ps["params_infer_m"] == pytest.approx(base["params_m"])   # and bypassed after
        assert ps["gflops_infer"] == pytest.approx(base["gflops_infer"], rel=1e-9)
        assert ps["gflops_train_fwd"] >= base["gflops_train_fwd"] > 0
        for r in (base, ps):
            assert r["train_images_s"] > 0 and r["infer_fps"] > 0 and r["train_mem_gb"] >= -1e-6
    text = capsys.readouterr().out
    assert text.count("| dense |") == 2 and text.count("| motip |") == 2 and "load average" in text


@pytest.mark.slow
def test_track_speed_smoke(tmp_path, capsys):
    track_speed = load_bench("track_speed")
    out = tmp_path / "speed.json"
    assert run_bench(track_speed, ["--synthetic", "--frames", "1-6", "--rounds", "1", "--threads", "1",
                               "--input-size", "64x96", "--batch-size", "4", "--flip-test", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert set(payload["split"]) == {"decode", "letterbox", "network", "peaks", "to frame", "BYTE"}
    assert all(w >= 0 and c >= 0 for w, c in payload["split"].values())
    assert set(payload["end_to_end"]) == {"fp32", "fp32 + prefetch", "bf16 + prefetch", "fp32 + prefetch + flip test",
                                          "bf16 + prefetch + flip test", "default (no embedding head)"}
    text = capsys.readouterr().out
    assert "identical to fp32" in text and "(with the embedding head): yes" in text


def test_suite_cost_prints_the_duration_and_the_peak_memory(capsys):
    from helpers import load_bench

    suite_cost = load_bench("suite_cost")
    assert suite_cost.main(["--", "tests/test_progress.py", "-k", "each_bar_is_one_line"]) == 0
    pytest_out, out = capsys.readouterr().out.split("== suite cost", 1)
    assert "1 passed" in pytest_out and "peak memory raised by (MB)" in pytest_out
    seconds = float(re.search(r"wall time: (\d+) s", out).group(1))
    peak = float(re.search(r"peak resident memory: (\d+) MB", out).group(1))
    assert 0 < seconds < 600 and peak > 50      # MB: a Python process with pytest loaded
    assert re.search(r"load average \(1 min\) before / after: [\d.]+ / [\d.]+", out)
