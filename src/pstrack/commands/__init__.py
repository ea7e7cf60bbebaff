"""One module per ``pstrack`` subcommand.

Each module defines ``add_arguments(parser)`` and ``run(args) -> int`` for the command
line, and a plain Python function doing the work (named in the module docstring) so that
every command is callable from Python.
"""
