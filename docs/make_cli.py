"""Write docs/cli.md, the command-line reference, from pstrack's parsers.

Usage: ``.venv/bin/python docs/make_cli.py`` (from the repository root). tests/test_cli_reference.py
fails when docs/cli.md differs from what this writes.
"""

from pathlib import Path

from pstrack.cli import reference_markdown

if __name__ == "__main__":
    target = Path(__file__).resolve().parent / "cli.md"
    target.write_text(reference_markdown())
    print(f"wrote {target.name}")
