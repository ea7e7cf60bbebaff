"""``pstrack size-template``: fit a person-size template on a dataset's pseudo boxes.

Python: :func:`size_template` ``(data, pseudo, out, frames=160) -> Path``.

The template (:mod:`pstrack.pseudo.size_template`) tells, from the pixels around a click,
the height of the person there. Fit it on footage whose pseudo boxes are good (where TFP's
masks follow the scene line; ``pstrack pseudo`` reports it), then give it to ``pstrack
pseudo --size-template FILE`` on footage where the masks fail. Reads frames and pseudo
boxes only, never gt.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError
from pstrack.folder_kind import check_report_file, report_lock
from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo
from pstrack.commands import add_renamed


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset root of the sequences the pseudo boxes label")
    p.add_argument("--pseudo", required=True, help="pseudo-box folder (<sequence>.txt)")
    add_renamed(p, "--template", "--out", dest="out", required=True, help="the template file to write (.npz)")
    add_renamed(p, "--max-frames", "--frames", dest="frames", type=int, default=160,
                help="how many frames (spread over the sequences) to learn from (default 160)")


def run(args: argparse.Namespace) -> int:
    path = size_template(args.data, args.pseudo, args.out, args.frames)
    print(f"size template in {path}")
    return 0


def size_template(data: str | Path, pseudo: str | Path, out: str | Path, frames: int = 160) -> Path:
    """Fit a template on the pseudo boxes of every sequence of ``data`` that has a file in
    ``pseudo`` (at most ``frames`` frames) and write it to ``out``; returns ``out``."""
    from pstrack.pseudo.size_template import fit_size_template, pseudo_samples

    if frames < 1:
        raise PstrackError(f"--frames must be at least 1, not {frames}")
    check_report_file(out, {"data": data, "pseudo-box": pseudo}, what="size template (.npz)",
                      is_one=lambda p: np.load(p, allow_pickle=False).close())
    pairs = []
    for seq in find_sequences(data):
        path = pseudo_path(pseudo, seq.name)
        if path.is_file():
            table = read_pseudo(path)
            seq.check_labelled_boxes(table.frame, table.xywh, table.line, path, "pseudo-box")
            pairs.append((seq.frame, table))
    if not pairs:
        raise PstrackError("no sequence of the dataset has a pseudo-box file here", pseudo)
    samples, aspects = pseudo_samples(pairs, frames)
    if not samples:
        raise PstrackError("no pseudo box with a score above 0 to learn from", pseudo)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    template = fit_size_template(samples, aspects=aspects)
    with report_lock(out):
        return template.save(out)
