"""Evaluation: TrackEval's figures reproduced on TUD-Campus, small synthetic cases worked
out by hand, frame ranges, the ``pstrack eval`` command and its bad-input errors."""

from __future__ import annotations

import json
import math
import shutil
import warnings

import numpy as np
import pytest
from helpers import SHARED_DATA, make_sequence

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.motio import MotTable, read_mot
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError, PstrackWarning
from pstrack.eval import evaluate, evaluate_sequence, format_table, track_ospa

TUD = SHARED_DATA / "TUD-Campus"
needs_tud = pytest.mark.skipif(not (TUD / "reference" / "tracker.txt").is_file(),
                               reason="../shared/data/TUD-Campus is absent")

# TrackEval 1.3.0 on TUD-Campus gt vs reference/tracker.txt (shared/data/README.md), and
# py-motmetrics' own expectations for IDP, IDR, Recall, Precision.
TUD_EXPECTED_4 = {"HOTA": 0.3914, "DetA": 0.4180, "AssA": 0.3691, "LocA": 0.7701, "MOTA": 0.5265,
                  "MOTP": 0.7228, "IDF1": 0.5577}
TUD_EXPECTED_6 = {"IDP": 0.729730, "IDR": 0.451253, "Recall": 0.582173, "Precision": 0.941441}
TUD_COUNTS = {"IDSW": 7, "FP": 13, "FN": 150, "MT": 1, "ML": 1}


def table(rows) -> MotTable:
    """A MotTable from ``(frame, id, x, y, w, h)`` rows (xywh pixels)."""
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    n = len(a)
    return MotTable(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2:6].astype(np.float32),
                    np.ones(n, np.float32), np.zeros((n, 0)), np.arange(1, n + 1))


def three_tracks(frames=10):
    return table([(f, i, 40 * i + f, 20, 20, 40) for f in range(1, frames + 1) for i in (1, 2, 3)])


def check_tud(figs):
    for k, v in TUD_EXPECTED_4.items():
        assert round(figs[k], 4) == v, k
    for k, v in TUD_EXPECTED_6.items():
        assert round(figs[k], 6) == v, k
    for k, v in TUD_COUNTS.items():
        assert figs[k] == v, k
    assert figs["MOTP"] == pytest.approx(1 - 0.277201, abs=1e-6)   # py-motmetrics' distance


# -- real data ------------------------------------------------------------------------
@needs_tud
def test_tud_campus_reference_figures():
    (seq,) = find_sequences(TUD)
    gt = read_gt(seq, evaluated_only=True)
    pred = read_mot(TUD / "reference" / "tracker.txt")
    figs = evaluate_sequence(gt, pred, num_frames=seq.length)
    check_tud(figs)
    assert figs["Frames"] == 71 and figs["GT_dets"] == len(gt) and figs["Pred_dets"] == len(pred)
    # OSPA goes through the same IoUs as the TrackEval metrics.
    direct = track_ospa(gt.frame, gt.id, gt.xyxy, pred.frame, pred.id, pred.xyxy)
    assert figs["OSPA"] == pytest.approx(direct["OSPA"])
    assert 0 < figs["OSPA"] < 1
    assert figs["OSPA"] == pytest.approx(figs["OSPA_LOC"] + figs["OSPA_CARD"])


@needs_tud
def test_tud_campus_frame_range():
    (seq,) = find_sequences(TUD)
    gt = read_gt(seq)
    pred = read_mot(TUD / "reference" / "tracker.txt")
    part = evaluate_sequence(gt, pred, frames=(30, 60))
    sel = lambda t: t.select((t.frame >= 30) & (t.frame <= 60))  # noqa: E731
    manual = evaluate_sequence(sel(gt), sel(pred), frames=(30, 60))
    assert part == manual
    assert part["Frames"] == 31 and part["GT_dets"] == len(sel(gt))
    assert part["HOTA"] != evaluate_sequence(gt, pred)["HOTA"]


@needs_tud
def test_cli_on_tud_campus(tmp_path, capsys):
    preds = tmp_path / "preds"
    preds.mkdir()
    shutil.copy(TUD / "reference" / "tracker.txt", preds / "TUD-Campus.txt")
    out = tmp_path / "res" / "eval.json"
    assert main(["eval", "--data", str(TUD), "--tracks", str(preds), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "TUD-Campus" in text and "COMBINED" in text and "0.3914" in text
    result = json.loads(out.read_text())
    check_tud(result["sequences"]["TUD-Campus"])
    check_tud(result["combined"])
    assert result["settings"]["iou_threshold"] == 0.5 and result["config"]["ospa_cutoff"] == 1.0


# -- synthetic cases ------------------------------------------------------------------
def test_perfect_prediction():
    gt = three_tracks()
    pred = table(np.c_[gt.frame, gt.id + 10, gt.xywh])      # other ids, same boxes
    figs = evaluate_sequence(gt, pred)
    for k in ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "Recall", "Precision"):
        assert figs[k] == pytest.approx(1.0), k
    assert (figs["FP"], figs["FN"], figs["IDSW"], figs["MT"], figs["ML"]) == (0, 0, 0, 3, 0)
    assert figs["OSPA"] == 0.0


def test_empty_prediction():
    gt = three_tracks()
    figs = evaluate_sequence(gt, MotTable.empty())
    assert figs["HOTA"] == 0 and figs["MOTA"] == 0 and figs["IDF1"] == 0
    assert (figs["FN"], figs["FP"], figs["ML"], figs["MT"]) == (30, 0, 3, 0)
    assert figs["OSPA"] == 1.0 and figs["OSPA_CARD"] == 1.0
    # And no gt at all: every prediction is a false positive.
    figs = evaluate_sequence(MotTable.empty(), gt)
    assert (figs["FP"], figs["FN"], figs["HOTA"], figs["OSPA"]) == (30, 0, 0.0, 1.0)


def test_id_switch_worked_by_hand():
    # One gt track on frames 1-4; the prediction is exact but changes id after frame 2.
    # CLEAR: TP 4, IDSW 1 -> MOTA = (4 - 0 - 1) / 4 = 0.75.
    # Identity: the best gt-pred pairing covers 2 of 4 frames -> IDF1 = 2*2 / (4 + 4) = 0.5.
    # HOTA: DetA 1; each match's association A = 2 / (2 + 2 + 0) = 0.5 -> HOTA = sqrt(0.5).
    # OSPA (c = 1): d(gt, pred1) = d(gt, pred2) = 2/4; n = 2, m = 1 -> (0.5 + 1) / 2 = 0.75.
    gt = table([(f, 1, 10, 10, 20, 40) for f in range(1, 5)])
    pred = table([(f, 1 if f <= 2 else 2, 10, 10, 20, 40) for f in range(1, 5)])
    figs = evaluate_sequence(gt, pred)
    assert figs["IDSW"] == 1 and figs["MOTA"] == pytest.approx(0.75)
    assert figs["IDF1"] == pytest.approx(0.5)
    assert figs["DetA"] == pytest.approx(1.0) and figs["AssA"] == pytest.approx(0.5)
    assert figs["HOTA"] == pytest.approx(math.sqrt(0.5))
    assert figs["OSPA"] == pytest.approx(0.75)


def test_iou_threshold_half_for_clear_and_identity():
    # A 30x40 box and the same box shifted dx px right: IoU = (30 - dx) / (30 + dx).
    # dx = 9: 21/39 = 0.54 (match); dx = 10: exactly 0.5 (match: the threshold is
    # inclusive); dx = 11: 19/41 = 0.46 (no match: 1 FP + 1 FN).
    gt = table([(1, 1, 0, 0, 30, 40)])
    for dx, tp in ((9, 1), (10, 1), (11, 0)):
        figs = evaluate_sequence(gt, table([(1, 1, dx, 0, 30, 40)]))
        assert (figs["TP"], figs["FP"], figs["FN"]) == (tp, 1 - tp, 1 - tp), dx
        assert figs["IDF1"] == pytest.approx(float(tp)), dx


def test_duplicate_id_in_a_frame_is_an_error(tmp_path):
    path = tmp_path / "pred.txt"
    path.write_text("1,1,0,0,10,10\n2,1,0,0,10,10\n\n2,1,50,0,10,10\n")
    with pytest.raises(PstrackError) as exc:
        evaluate_sequence(three_tracks(3), read_mot(path))
    assert str(exc.value) == f"{path}:4: prediction has id 1 twice in frame 2"


def test_bad_frame_range():
    with pytest.raises(PstrackError, match="frame range"):
        evaluate_sequence(three_tracks(), three_tracks(), frames=(5, 2))


# -- datasets and the command line ----------------------------------------------------
@pytest.fixture
def dataset(tmp_path):
    """Two 5-frame sequences, one gt box per frame (helpers.make_sequence)."""
    root = tmp_path / "data"
    for name in ("seq01", "seq02"):
        make_sequence(root, name, frames=5)
    return root


def write_pred(folder, name, text):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.txt").write_text(text)
    return folder / f"{name}.txt"


def gt_text(root, name):
    return (root / name / "gt" / "gt.txt").read_text()


def test_evaluate_missing_prediction_is_empty_output(dataset, tmp_path):
    preds = tmp_path / "preds"
    write_pred(preds, "seq01", gt_text(dataset, "seq01"))
    with pytest.warns(PstrackWarning, match="seq02"):
        result = evaluate(dataset, preds)
    assert result["missing"] == ["seq02"]
    assert result["sequences"]["seq01"]["MOTA"] == pytest.approx(1.0)
    assert result["sequences"]["seq02"]["FN"] == 5
    # Combined as TrackEval does: counts summed -> MOTA = (5 TP) / (5 + 5) = 0.5.
    comb = result["combined"]
    assert (comb["GT_dets"], comb["FN"], comb["Frames"]) == (10, 5, 10)
    assert comb["MOTA"] == pytest.approx(0.5)
    assert comb["OSPA"] == pytest.approx(0.5)        # mean of 0 and 1
    lines = format_table(result).splitlines()
    assert [ln.split()[0] for ln in lines[2:]] == ["seq01", "seq02", "COMBINED"]


def test_cli_writes_json(dataset, tmp_path, capsys):
    preds = tmp_path / "preds"
    for name in ("seq01", "seq02"):
        write_pred(preds, name, gt_text(dataset, name))
    out = tmp_path / "out.json"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["eval", "--data", str(dataset), "--tracks", str(preds), "--json", str(out)]) == 0
    assert "COMBINED" in capsys.readouterr().out
    result = json.loads(out.read_text())
    assert set(result["sequences"]) == {"seq01", "seq02"}
    assert result["combined"]["HOTA"] == pytest.approx(1.0)


def run_cli_error(capsys, *args):
    code = main(["eval", *map(str, args)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    return err


def test_prediction_for_unknown_sequence(dataset, tmp_path, capsys):
    preds = tmp_path / "preds"
    write_pred(preds, "seq01", gt_text(dataset, "seq01"))
    bad = write_pred(preds, "seq99", "1,1,0,0,10,10,1,-1,-1,-1\n")
    err = run_cli_error(capsys, "--data", dataset, "--tracks", preds)
    assert str(bad) in err and "unknown sequence 'seq99'" in err


def test_malformed_prediction_line(dataset, tmp_path, capsys):
    preds = tmp_path / "preds"
    bad = write_pred(preds, "seq01", "1,1,6,10,10,10,1,-1,-1,-1\n2,1,abc,10,10,10,1,-1,-1,-1\n")
    err = run_cli_error(capsys, "--data", dataset, "--tracks", preds)
    assert f"{bad}:2:" in err


def test_prediction_outside_the_sequence(dataset, tmp_path, capsys):
    preds = tmp_path / "preds"
    bad = write_pred(preds, "seq01", "1,1,6,10,10,10\n2,1,7,10,10,10\n99,1,7,10,10,10\n")
    err = run_cli_error(capsys, "--data", dataset, "--tracks", preds)
    assert f"{bad}:3:" in err and "99" in err


def test_missing_prediction_folder(dataset, tmp_path, capsys):
    err = run_cli_error(capsys, "--data", dataset, "--tracks", tmp_path / "nowhere")
    assert "nowhere" in err
