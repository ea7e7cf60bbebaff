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
