"""What a training run is made from, so that rerunning the same command resumes it and a
changed one stops (see :mod:`pstrack.fingerprint`).

``RUN/fingerprint.json`` holds the settings that shape the run (every
:class:`~pstrack.train.config.TrainConfig` value but those in :data:`RUN_ONLY`) and digests
of its inputs: per training sequence its frames' list and sizes, and its points and
pseudo-box files (label mode ``points``) or its gt file (``box``). It is written before
the first epoch; the checkpoint carries it too.
"""

from __future__ import annotations

from pstrack.config import config_to_dict
from pstrack.errors import PstrackError, warn
from pstrack.fingerprint import file_digest, frames_digest, read_record
from pstrack.labels.points import points_path, read_points
from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo
from pstrack.pseudo.labelling import OUTPUT, RECORDS, record_path

# values a resumed run may differ in: how it runs, how long (more epochs continue the run),
# and where its inputs are (they are recorded by content)
RUN_ONLY = ("epochs", "progress", "threads", "num_workers", "device", "out", "data", "points",
            "pseudo", "seqmap")
RECORD_NAME = "fingerprint.json"

def run_record(cfg, seqs) -> dict:
    """The fingerprint record of training ``cfg`` on ``seqs`` (the sequences it reads)."""
    settings = {k: v for k, v in config_to_dict(cfg).items() if k not in RUN_ONLY}
    model = config_to_dict(cfg.model_config())
    model.pop("num_ids", None)                      # set from the data, which is recorded
    settings["model"] = model
    settings["sequences"] = sorted(s.name for s in seqs)
    inputs = {}
    for s in seqs:
        inputs[f"frames of {s.name}"] = frames_digest(s)
        if cfg.labels == "points":
            inputs[f"points file {s.name}.txt"] = file_digest(points_path(cfg.points, s.name))
            inputs[f"pseudo-box file {s.name}.txt"] = file_digest(pseudo_path(cfg.pseudo, s.name))
        else:
            inputs[f"gt of {s.name}"] = file_digest(s.gt_path) if s.gt_path else "missing"
    return {"settings": settings, "inputs": inputs}

def check_pseudo_matches_points(cfg, seqs, min_inside: float = 0.5) -> None:
    """Refuse pseudo boxes that were not made from these points and frames: when the
    pseudo-box folder holds ``pstrack pseudo``'s record of a sequence, its points and
    frames digests must equal this data's (a file edited since it was written, by its
    sealed digest, is used with a warning); without a record, at least ``min_inside`` of
    the points matched to a pseudo box (same frame and id, box not failed) must lie in
    their box. Raises :class:`PstrackError` naming the pseudo-box file."""
    for s in seqs:
        pfile = pseudo_path(cfg.pseudo, s.name)
        rec = read_record(record_path(cfg.pseudo, s.name))
        if rec is not None:
            sealed = rec.get(OUTPUT)
            if sealed is not None and pfile.is_file() and file_digest(pfile) != sealed:
                warn(f"{pfile}: changed after it was written (its digest in {RECORDS}/{s.name}.json "
                     "differs); training on the file as it is now")
            made = rec.get("inputs", {})
            if made.get(f"points file {s.name}.txt") != file_digest(points_path(cfg.points, s.name)):
                raise PstrackError(f"these pseudo boxes were made from other points than "
                                   f"{points_path(cfg.points, s.name)}; make them again with pstrack "
                                   "pseudo from these points", pfile)
            if made.get(f"frames of {s.name}") != frames_digest(s):
                raise PstrackError(f"these pseudo boxes were made for other frames than those of "
                                   f"{s.path}; make them again with pstrack pseudo", pfile)
            continue
        if not pfile.is_file() or not points_path(cfg.points, s.name).is_file():
            continue                                # the dataset builder names what is missing
        pts, boxes = read_points(points_path(cfg.points, s.name)), read_pseudo(pfile)
        key_p = {(int(f), int(i)): k for k, (f, i) in enumerate(zip(pts.frame, pts.id))}
        inside = total = 0
        for j, (f, i) in enumerate(zip(boxes.frame, boxes.id)):
            k = key_p.get((int(f), int(i)))
            x, y, w, h = (float(v) for v in boxes.xywh[j])
            if k is None or boxes.score[j] <= 0 or w <= 0 or h <= 0:
                continue
            px, py = pts.xy[k]
            total += 1
            inside += bool(x - 1 <= px <= x + w + 1 and y - 1 <= py <= y + h + 1)
        if total >= 5 and inside < min_inside * total:
            raise PstrackError(f"only {inside} of {total} points lie inside their pseudo box: these "
                               f"pseudo boxes were not made from {points_path(cfg.points, s.name)}",
                               pfile)

