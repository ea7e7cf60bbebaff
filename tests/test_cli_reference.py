"""docs/cli.md is the parsers' own reference: regenerated, it must not change."""

from pathlib import Path

import pytest

from pstrack.cli import COMMANDS, reference_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def test_cli_reference_is_current():
    text = reference_markdown()
    assert all(f"## pstrack {name}\n" in text for name in COMMANDS)
    assert "`--out OUT`" in text                     # flags come with their metavar
    assert DOC.read_text() == text, "docs/cli.md is stale: run `python docs/make_cli.py`"


def test_old_flag_spellings_still_run_and_say_what_replaced_them(capsys):
    import argparse

    from pstrack.commands import evaluate, track

    p = argparse.ArgumentParser(prog="pstrack eval")
    evaluate.add_arguments(p)
    new = p.parse_args(["--data", "D", "--tracks", "T", "--json", "r.json"])
    assert capsys.readouterr().err == ""
    old = p.parse_args(["--gt", "D", "--pred", "T", "--out", "r.json"])
    said = capsys.readouterr().err.splitlines()
    assert vars(old) == vars(new)
    assert said == [f"pstrack eval: {o} is now {n}; the old name still works for now"
                    for o, n in (("--gt", "--data"), ("--pred", "--tracks"), ("--out", "--json"))]
    assert "--gt" not in p.format_help() and "--data" in p.format_help()

    t = argparse.ArgumentParser(prog="pstrack track")
    track.add_arguments(t)
    assert t.parse_args(["--model", "R", "--data", "D", "--out", "O"]).model == "R"   # required, old name
    with pytest.raises(SystemExit):
        t.parse_args(["--data", "D", "--out", "O"])
    assert "one of the arguments --run is required" in capsys.readouterr().err
