"""docs/cli.md is the parsers' own reference: regenerated, it must not change."""

from pathlib import Path

from pstrack.cli import COMMANDS, reference_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def test_cli_reference_is_current():
    text = reference_markdown()
    assert all(f"## pstrack {name}\n" in text for name in COMMANDS)
    assert "`--out OUT`" in text                     # flags come with their metavar
    assert DOC.read_text() == text, "docs/cli.md is stale: run `python docs/make_cli.py`"
