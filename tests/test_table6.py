"""bench/table6.py's choices that need no training: the associator validation picks for a
detector, the point / box ratio of its spread over seeds, and refused detector names."""

from __future__ import annotations

import json

import pytest
from helpers import load_bench


@pytest.fixture(scope="module")
def table6():
    return load_bench("table6")


def _row(val_hota: float, hota: float) -> dict:
    return {"val_HOTA": val_hota, "combined": {k: hota for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")},
            "association": {}}


def test_chosen_row_is_the_best_on_validation_first_on_ties(table6):
    rows = {("ps-track", "byte"): _row(0.60, 0.30), ("ps-track", "sort"): _row(0.65, 0.20),
            ("ps-track", "ocsort"): _row(0.65, 0.50)}
    best, row = table6.chosen_row(rows, "ps-track", ["byte", "sort", "ocsort"])
    assert best == "sort" and row["combined"]["HOTA"] == 0.20   # the scored HOTA plays no part
    assert table6.chosen_row(rows, "ps-track", ["byte"])[0] == "byte"


def test_spread_prints_the_point_box_ratio_per_associator(table6, tmp_path):
    for seed, (pts, box) in enumerate([(0.4, 0.5), (0.3, 0.6)]):
        out = tmp_path / f"s{seed}"
        out.mkdir()
        rows = {"ps-track/byte": _row(0.6, pts), "box/byte": _row(0.7, box), "naive/byte": _row(0.6, 0.1)}
        (out / "table6.json").write_text(json.dumps(rows))
    text = table6.spread([tmp_path / "s0", tmp_path / "s1"])
    assert "| ps-track/byte | 2 | 35.0 [30.0-40.0]" in text
    assert "byte 0.65 [0.50-0.80]" in text                         # mean of 0.8 and 0.5


def test_unknown_detector_is_refused(table6, tmp_path, capsys):
    with pytest.raises(SystemExit):
        table6.main(["--work", str(tmp_path), "--detectors", "ps-track,boxes"])
    assert "unknown boxes" in capsys.readouterr().err


def test_a_sweep_made_with_other_gap_filling_is_made_again(table6, tmp_path):
    """``choose`` keeps its sweep per folder, but one made with another ``--fill-gaps`` is
    swept again, and the filled sweep sees the walker BYTE lost for 3 frames."""
    from types import SimpleNamespace

    from helpers import walker_missed

    dets, ref = walker_missed()
    seq = SimpleNamespace(name="walk", fps=25.0)
    bench = table6.Table6.__new__(table6.Table6)
    bench.out, bench.split = tmp_path, SimpleNamespace(val=(1, 30))
    bench.detections = lambda name, part: {"walk": dets}
    bench.reference = lambda name: [(seq, ref)]
    hota = {}
    for gaps in (0, 5, 0):
        bench.fill_gaps = gaps
        r = bench.choose("ps-track", "byte")
        assert r["fill_gaps"] == gaps
        hota[gaps] = r["HOTA"]
    assert hota[5] > hota[0]
