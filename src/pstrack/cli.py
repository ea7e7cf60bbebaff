"""``pstrack <command>``: the command line. Each command lives in ``pstrack.commands``.

Bad input raises :class:`~pstrack.errors.PstrackError`; here it becomes one line on
stderr and exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
import warnings

# command name -> (module, one-line help). Modules are imported only when used, so that
# `pstrack --help` and light commands start fast.
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("pstrack.commands.synth", "write synthetic MOTChallenge sequences"),
    "points": ("pstrack.commands.points", "synthesise point labels from gt boxes"),
    "propagate": ("pstrack.commands.propagate", "fill the frames between keyframe points"),
    "eval": ("pstrack.commands.evaluate", "score tracker output (HOTA, CLEAR, Identity, OSPA)"),
    "track": ("pstrack.commands.track", "track sequences or videos with a trained model"),
    "run": ("pstrack.commands.run", "run the whole pipeline from one config file (resumable)"),
    "demo": ("pstrack.commands.demo", "run the pipeline end to end on synthetic data"),
    "pseudo": ("pstrack.commands.pseudo", "points -> pseudo boxes with quality scores (TFP)"),
    "pseudo-eval": ("pstrack.commands.pseudo_eval", "score pseudo boxes against gt boxes"),
    "fetch-model": ("pstrack.commands.fetch_model", "fetch a pretrained model file (blazepose: TFP's person segmenter)"),
    "size-template": ("pstrack.commands.size_template", "fit a person-size template on pseudo boxes (for pseudo --size-template)"),
    "show": ("pstrack.commands.show", "draw labels on frames (show pseudo: pseudo boxes, Fig. 4)"),
    "train": ("pstrack.commands.train", "train a point-supervised detector"),
    "refine": ("pstrack.commands.refine", "self-training: fuse a trained detector's boxes with the pseudo boxes"),
    "import": ("pstrack.commands.import_points", "clicks from CVAT, Label Studio or CSV -> a points folder"),
    "export": ("pstrack.commands.export", "pseudo boxes or tracks -> CVAT, Label Studio, COCO, YOLO or MOT"),
    "annotate": ("pstrack.commands.annotate", "label sequences with clicks in a local web page (live pseudo boxes)"),
}


def _format_warning(message, category, filename, lineno, line=None):
    return f"warning: {message}\n"


class _StdoutHandler(logging.Handler):
    """Progress messages of the "pstrack" logger as plain lines on the current stdout."""

    def emit(self, record: logging.LogRecord) -> None:
        print(self.format(record), file=sys.stdout, flush=True)


def _show_progress_messages() -> None:
    root = logging.getLogger("pstrack")
    if not any(isinstance(h, _StdoutHandler) for h in root.handlers):
        root.addHandler(_StdoutHandler())
    root.setLevel(logging.INFO)


def build_parser() -> argparse.ArgumentParser:
    from pstrack import __version__

    parser = argparse.ArgumentParser(
        prog="pstrack", description="Point-supervised multi-object tracking (PS-Track).")
    parser.add_argument("--version", action="version", version=f"pstrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = sys.argv[1] if len(sys.argv) > 1 else None
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen or chosen in (None, "-h", "--help"):
            if name == chosen:
                importlib.import_module(module).add_arguments(p)
    return parser


def reference_markdown() -> str:
    """The command-line reference (docs/cli.md) as Markdown: every subcommand with its flags,
    grouped as its ``--help`` groups them, each with its help text. Built from the parsers
    themselves, so that a test can tell when docs/cli.md is stale."""
    lines = ["# Command-line reference", "",
             "Generated from the parsers by `python docs/make_cli.py`; `pstrack COMMAND --help` "
             "prints the same.", ""]
    lines += [f"- [`pstrack {name}`](#pstrack-{name}): {help_text}" for name, (_, help_text) in COMMANDS.items()]
    for name, (module, help_text) in COMMANDS.items():
        p = argparse.ArgumentParser(prog=f"pstrack {name}", description=help_text)
        importlib.import_module(module).add_arguments(p)
        lines += ["", f"## pstrack {name}", "", help_text[:1].upper() + help_text[1:] + "."]
        for group in p._action_groups:
            actions = [a for a in group._group_actions
                       if a.help is not argparse.SUPPRESS and not isinstance(a, argparse._HelpAction)]
            if not actions:
                continue
            title = {"positional arguments": "arguments", "options": "options"}.get(group.title, group.title)
            lines += ["", f"**{title}**", "", "| flag | meaning |", "|---|---|"]
            for action in actions:
                flags = ", ".join(action.option_strings) or action.dest
                if action.option_strings and action.nargs != 0:
                    flags += f" {action.metavar or action.dest.upper()}"
                text = (action.help or "") % {**vars(action), "prog": p.prog}
                if action.choices and "{" not in flags:
                    text += f" (one of: {', '.join(map(str, action.choices))})"
                cell = text.replace("|", "\\|")
                lines.append(f"| `{flags}` | {cell} |")
    lines += ["", "## Environment variables", "", "| variable | meaning |", "|---|---|"]
    lines += [f"| `{name}` | {meaning} |" for name, meaning in ENVIRONMENT.items()]
    return "\n".join(lines) + "\n"


# the environment variables pstrack reads, for docs/cli.md
ENVIRONMENT = {
    "PSTRACK_FRAME_CACHE_MB": "memory for decoded frames shared by all open sequences of a process, "
                              "in MB (default 2048)",
    "PSTRACK_PEWA_COMPILE": "compile PEWA's wavelet arithmetic with torch.compile in training: `auto` "
                            "(default: for feature maps large enough to pay for the compilation), `1` "
                            "always, `0` never",
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pstrack`` command; returns the exit status."""
    from pstrack.errors import PstrackError

    warnings.formatwarning = _format_warning
    _show_progress_messages()
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:])
    if not args.command:
        parser.print_help()
        return 0
    module = importlib.import_module(COMMANDS[args.command][0])
    previous = _sigterm_as_interrupt()
    try:
        return int(module.run(args) or 0)
    except PstrackError as exc:
        print(f"pstrack {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:            # an output path that cannot be written: one line naming it
        print(f"pstrack {args.command}: error: {_os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pstrack {args.command}: interrupted (finished work is kept; rerun to resume)",
              file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _sigterm_as_interrupt():
    """SIGTERM (``kill``, a job scheduler) ends a command like Ctrl-C: finished work is
    kept, temporary files are removed. Returns the previous handler (``None`` when not
    on the main thread)."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:
        return None


def _os_error_line(exc: OSError) -> str:
    """``path: reason`` for an operating-system error (no traceback)."""
    where = exc.filename if exc.filename is not None else ""
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    reason = exc.strerror or str(exc)
    return f"{where}: {reason}" if where else reason


if __name__ == "__main__":
    sys.exit(main())
