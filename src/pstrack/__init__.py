"""pstrack: point-supervised multi-object tracking (PS-Track).

Train a tracker to output boxes and identities from one click (point) per object per
frame. See README.md for the command line; every command is also a Python function in
:mod:`pstrack.commands`.
"""

__version__ = "0.1.0"

import logging  # noqa: E402

from pstrack.errors import PstrackError  # noqa: E402,F401

# Progress messages go to the "pstrack" logger; a library user silences or redirects them
# with logging's own tools, and the command line prints them (pstrack.cli).
logging.getLogger("pstrack").addHandler(logging.NullHandler())
