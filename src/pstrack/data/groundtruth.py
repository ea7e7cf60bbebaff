"""The ground-truth reader: ``gt/gt.txt`` of a sequence as a table of boxes.

Ground truth enters pstrack only where the paper's protocol needs it: synthesising points
from box centres (``pstrack points``), the box-supervised baseline's labels
(:mod:`pstrack.labels.box_targets`) and scoring (:mod:`pstrack.eval`). The layer contracts
in ``pyproject.toml`` (``lint-imports``) forbid every module that point-supervised
labelling or training reaches from importing this one.
"""

from __future__ import annotations

from pstrack.data.jrdb import read_jrdb_labels
from pstrack.data.motio import MotTable, read_mot
from pstrack.errors import PstrackError


def read_gt(seq, evaluated_only: bool = True) -> MotTable:
    """Ground truth of a :class:`~pstrack.data.sequence.Sequence` as a
    :class:`~pstrack.data.motio.MotTable` (xywh pixels).

    ``gt/gt.txt`` is read as a MOT file, a JRDB ``.json`` label file with
    :func:`pstrack.data.jrdb.read_jrdb_labels`. With ``evaluated_only`` the rows with
    conf == 0 are dropped. Every row's frame must have
    an image, else :class:`PstrackError` names the gt line.
    """
    if seq.gt_path is None:
        raise PstrackError("sequence has no gt/gt.txt", seq.path)
    if seq.gt_path.suffix.lower() == ".json":      # a JRDB label file
        table = read_jrdb_labels(seq.gt_path)
    else:
        table = read_mot(seq.gt_path, what="gt")
    seq.check_labelled_boxes(table.frame, table.xywh, table.line, seq.gt_path, "gt", refuse=False)
    if evaluated_only:
        table = table.select(table.score != 0)
    return table
