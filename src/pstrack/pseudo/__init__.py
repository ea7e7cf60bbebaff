"""Pseudo boxes from points: Temporal-Feedback Prompting (TFP), its segmenters, the Joint
Quality Score and the pseudo-box file format.

The trainer reads the files with :func:`read_pseudo`.
"""

from pstrack.pseudo.io import PseudoTable, read_pseudo, write_pseudo  # noqa: F401
