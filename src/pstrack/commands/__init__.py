"""One module per ``pstrack`` subcommand.

Each module defines ``add_arguments(parser)`` and ``run(args) -> int`` for the command
line, and a plain Python function doing the work (named in the module docstring) so that
every command is callable from Python.
"""

import argparse
import sys


class _Renamed(argparse.Action):
    """A flag's old spelling: hidden from ``--help``, it sets the new flag's value and says
    once on stderr what replaced it."""

    def __init__(self, option_strings, dest, new: str, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: {option_string} is now {self.new}; the old name still works for now",
              file=sys.stderr)
        setattr(namespace, self.dest, self.const if self.nargs == 0 else values)


def add_renamed(parser, new: str, *old: str, **kwargs) -> argparse.Action:
    """Add flag ``new`` with ``kwargs`` (as ``parser.add_argument``) and ``old`` spellings
    that still work, hidden and deprecated. A ``required=True`` flag stays required: the new
    and old spellings form a required group, so either satisfies it."""
    required = kwargs.pop("required", False)
    target = parser.add_mutually_exclusive_group(required=True) if required else parser
    action = target.add_argument(new, **kwargs)
    passed = {k: kwargs[k] for k in ("type", "nargs", "choices", "metavar") if k in kwargs}
    if kwargs.get("action") in ("store_true", "store_false"):
        passed = {"nargs": 0, "const": kwargs["action"] == "store_true"}
    for name in old:
        target.add_argument(name, dest=action.dest, action=_Renamed, new=new, help=argparse.SUPPRESS,
                            default=argparse.SUPPRESS, **passed)
    return action
