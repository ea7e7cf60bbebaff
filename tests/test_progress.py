"""Progress where no terminal is attached: one plain line per bar (or per named item), never a
carriage-return stream; a tqdm bar on a terminal."""

import io

import pytest
from tqdm import tqdm

from pstrack import progress
from pstrack.progress import LineProgress, progress_bar


def test_without_a_terminal_each_bar_is_one_line(capsys):
    bar = progress_bar(range(3), desc="epoch 1/2", unit="batch")
    assert isinstance(bar, LineProgress)               # pytest's stderr is no terminal
    for _ in bar:
        bar.set_postfix(loss="0.500")
    bar.close()                                        # closing twice writes once
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("epoch 1/2: 3/3 batch in ") and lines[0].endswith("(loss=0.500)")


def test_a_line_per_named_item_and_counts_from_update():
    out = io.StringIO()
    with LineProgress(total=5, desc="pseudo", unit="obj", stream=out) as bar:
        bar.set_postfix_str("seq-a")
        bar.update(2)
        bar.set_postfix_str("seq-b")
        bar.update(3)
    lines = out.getvalue().splitlines()
    assert [line.split(" in ")[0] for line in lines] == ["pseudo: 2/5 obj", "pseudo: 5/5 obj"]
    assert lines[0].endswith("(seq-a)") and lines[1].endswith("(seq-b)")


@pytest.mark.parametrize("on_terminal", [True, False])
def test_a_terminal_gets_tqdm_and_disabled_bars_stay_silent(monkeypatch, capsys, on_terminal):
    monkeypatch.setattr(progress, "_on_terminal", lambda: on_terminal)
    bar = progress_bar(range(2), desc="track")
    assert isinstance(bar, tqdm) is on_terminal
    bar.close()
    capsys.readouterr()
    quiet = progress_bar(range(2), desc="track", disable=True)
    assert isinstance(quiet, tqdm)
    list(quiet)
    assert capsys.readouterr().err == ""


def test_step_clock_scales_the_reference_by_this_machines_pace():
    from pstrack.pipeline.eta import StepClock

    lines = []
    clock = StepClock({"synth": 10.0, "train": 30.0, "track": 20.0}, "a 2-core CPU", log=lines.append)
    assert clock.expected == 60.0 and clock.left() == 60.0
    clock.announce()
    assert lines[-1].startswith("expected runtime: about 1.0 min (a 2-core CPU)")
    clock("synth", 0.0, True)                 # skipped: done, but no pace from it
    assert clock.left() == 50.0
    clock("train", 60.0, False)               # twice the reference's time here
    assert clock.left() == 40.0
    assert lines[-1].startswith("[train] CPU ") and lines[-1].endswith("step 2/3, about 40 s left")
    assert set(clock.cpu) == {"train"} and clock.cpu["train"] >= 0


def test_the_step_cache_reports_each_step_run_or_skipped(tmp_path):
    from pstrack.pipeline.cache import StepCache

    seen = []
    record = {"schema": 2, "settings": {}, "inputs": {}}
    for _ in range(2):
        cache = StepCache(tmp_path, lambda line: None, on_step=lambda *a: seen.append(a))
        cache.start_pass(checking=False)
        assert cache.run("a", lambda: 1, lambda: record) == 1
    assert [(name, skipped) for name, _, skipped in seen] == [("a", False), ("a", True)]
    assert seen[1][1] == seen[0][1]            # the skipped step reports its recorded time


def test_the_synthetic_demo_has_a_clock_and_your_data_none():
    import argparse

    from pstrack.commands.demo import REFERENCE_EPOCHS, REFERENCE_STEPS, demo_clock

    args = argparse.Namespace(data=None, epochs=2 * REFERENCE_EPOCHS, seed=0)
    clock = demo_clock(args)
    assert set(clock.reference) == set(REFERENCE_STEPS)
    assert clock.reference["train_box"] == 2 * REFERENCE_STEPS["train_box"]     # twice the epochs
    assert clock.reference["track_box"] == REFERENCE_STEPS["track_box"]
    assert demo_clock(argparse.Namespace(data="videos", epochs=None, seed=0)) is None
