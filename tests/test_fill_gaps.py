"""Gap filling inside tracks (pstrack.track.interpolate): the boxes written, where it applies
(validation's linking, track_dataset, ``pstrack track --fill-gaps``, the pipeline's
``fill_gaps``) and what it leaves alone."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.track.interpolate import fill_track_gaps


def test_a_gap_is_filled_linearly_and_nothing_else_is_guessed():
    # track 7: frames 2, 3, 6 (gap 4-5) and 20 (gap of 13); track 9: frames 4 and 5
    frame = np.array([6, 2, 3, 20, 4, 5])
    ids = np.array([7, 7, 7, 7, 9, 9])
    xyxy = np.array([[40, 10, 60, 50], [0, 0, 10, 40], [10, 10, 30, 50], [0, 0, 5, 5],
                     [100, 0, 110, 20], [102, 0, 112, 20]], np.float32)
    scores = np.array([0.9, 0.5, 0.6, 0.7, 0.8, 0.8], np.float32)
    f, i, b, s = fill_track_gaps(frame, ids, xyxy, scores, max_gap=5)
    # sorted by frame, then ID; the given rows untouched
    assert list(zip(f.tolist(), i.tolist())) == [(2, 7), (3, 7), (4, 7), (4, 9), (5, 7), (5, 9), (6, 7), (20, 7)]
    got = {(int(a), int(c)): (box, sc) for a, c, box, sc in zip(f, i, b, s)}
    np.testing.assert_allclose(got[(4, 7)][0], [20, 10, 40, 50])       # 1/3 of the way from 3 to 6
    np.testing.assert_allclose(got[(5, 7)][0], [30, 10, 50, 50])
    assert got[(4, 7)][1] == pytest.approx(0.7) and got[(5, 7)][1] == pytest.approx(0.8)
    np.testing.assert_allclose(got[(6, 7)][0], [40, 10, 60, 50])
    # the 13-frame gap is longer than max_gap: frames 7-19 stay empty; nothing before 2
    assert not ({*range(7, 20)} | {1}) & set(f[i == 7].tolist())
    assert len(fill_track_gaps(frame, ids, xyxy, scores, max_gap=13)[0]) == len(f) + 13
    assert len(fill_track_gaps(frame, ids, xyxy, scores, max_gap=0)[0]) == len(frame)


def test_bad_input_is_refused():
    box = np.zeros((2, 4), np.float32)
    with pytest.raises(ValueError, match="track 3 has two boxes in frame 5"):
        fill_track_gaps(np.array([5, 5]), np.array([3, 3]), box, np.ones(2), 4)
    with pytest.raises(ValueError, match="max_gap"):
        fill_track_gaps(np.array([5, 8]), np.array([3, 3]), box, np.ones(2), -1)
    empty = fill_track_gaps(np.zeros(0), np.zeros(0), np.zeros((0, 4)), np.zeros(0), 3)
    assert all(len(a) == 0 for a in empty) and empty[2].shape == (0, 4)


def test_validation_links_with_the_gap_filled():
    """A walker missed for 3 frames keeps its ID through BYTE's buffer; filling the gap gives
    back the 3 boxes and the HOTA against the walker's full track rises."""
    from helpers import walker_missed

    from pstrack.eval.metrics import score_sequence, summarise
    from pstrack.eval.validation import link

    dets, gt = walker_missed()
    plain, filled = link(dets, 25.0, {}), link(dets, 25.0, {}, fill_gaps=5)
    assert len(set(plain.id.tolist())) == 1 and len(plain.frame) == 27
    assert sorted(filled.frame.tolist()) == list(range(1, 31))
    # halfway between the (Kalman-smoothed) boxes of frames 13 and 17: about x = 10 + 3 * 15
    np.testing.assert_allclose(filled.xywh[filled.frame == 15][0], [55, 10, 30, 80], atol=0.5)
    hota = [summarise(score_sequence(gt, t, frames=(1, 30)))["HOTA"] for t in (plain, filled)]
    assert hota[1] > hota[0]
    assert len(link(dets, 25.0, {}, fill_gaps=2).frame) == 27              # 3 missed > 2


def test_cli_fill_gaps_reaches_track_dataset_and_bad_values_are_refused(monkeypatch, tmp_path, capsys):
    import pstrack.commands.track as cmd
    from pstrack.cli import main

    got = {}
    monkeypatch.setattr(cmd, "track_dataset", lambda *a, **kw: got.update(kw) or {})
    monkeypatch.setattr(cmd, "read_run_config", lambda path: {"arch": "dense"})
    monkeypatch.setattr(cmd, "tracks_record", lambda *a: {"settings": {}})   # no data to digest
    base = ["track", "--run", str(tmp_path / "run"), "--data", str(tmp_path / "d"), "--out", str(tmp_path / "o")]
    assert main(base) == 0 and got["fill_gaps"] == 20                      # the default
    assert main([*base, "--fill-gaps", "0"]) == 0 and got["fill_gaps"] == 0
    for bad, says in (("-1", "must be >= 0"), ("2.5", "not a whole number")):
        with pytest.raises(SystemExit):
            main([*base, "--fill-gaps", bad])
        assert says in capsys.readouterr().err


@pytest.mark.parametrize("value", [-1, 2.5, True, "20"])
def test_pipeline_refuses_a_bad_fill_gaps(value):
    from pstrack.errors import PstrackError
    from pstrack.pipeline import PipelineConfig

    with pytest.raises(PstrackError, match="fill_gaps must be"):
        PipelineConfig(fill_gaps=value)
