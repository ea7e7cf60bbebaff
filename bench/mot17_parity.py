"""pstrack eval --benchmark mot17 beside TrackEval's own run_mot_challenge dataset class
(MotChallenge2DBox, BENCHMARK=MOT17) on MOT17-mini's gt and a perturbed-gt tracker.

    PYTHONPATH=src .venv/bin/python bench/mot17_parity.py [--data ../shared/data/MOT17-mini/train]

Copies the gt without its frames (TrackEval's data/gt/mot_challenge layout), writes one
tracker file per sequence made from every gt row (distractors and conf-0 rows included,
jittered, a fifth dropped, some ids switched, a few false positives; seed = sequence index),
scores both ways and prints the combined figures of each, the generic (no preprocessing)
figures, and the largest difference over every sequence and field.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np

from pstrack.data.motio import read_mot
from pstrack.eval import evaluate

ROOT = Path(__file__).resolve().parents[1]
COUNTS = ("IDSW", "FP", "FN", "TP", "MT", "PT", "ML", "Frag", "IDTP", "IDFP", "IDFN", "GT_dets",
          "Pred_dets", "GT_ids", "Pred_ids", "Frames")
_FIELDS = {"HOTA": ("HOTA", "HOTA"), "DetA": ("HOTA", "DetA"), "AssA": ("HOTA", "AssA"),
           "LocA": ("HOTA", "LocA"), "DetRe": ("HOTA", "DetRe"), "DetPr": ("HOTA", "DetPr"),
           "AssRe": ("HOTA", "AssRe"), "AssPr": ("HOTA", "AssPr"), "MOTA": ("CLEAR", "MOTA"),
           "MOTP": ("CLEAR", "MOTP"), "IDF1": ("Identity", "IDF1"), "IDP": ("Identity", "IDP"),
           "IDR": ("Identity", "IDR"), "IDSW": ("CLEAR", "IDSW"), "FP": ("CLEAR", "CLR_FP"),
           "FN": ("CLEAR", "CLR_FN"), "TP": ("CLEAR", "CLR_TP"), "MT": ("CLEAR", "MT"),
           "PT": ("CLEAR", "PT"), "ML": ("CLEAR", "ML"), "Frag": ("CLEAR", "Frag"),
           "IDTP": ("Identity", "IDTP"), "IDFP": ("Identity", "IDFP"), "IDFN": ("Identity", "IDFN"),
           "GT_dets": ("Count", "GT_Dets"), "Pred_dets": ("Count", "Dets"),
           "GT_ids": ("Count", "GT_IDs"), "Pred_ids": ("Count", "IDs"), "Frames": ("CLEAR", "CLR_Frames")}
SHOWN = ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "IDSW", "FP", "FN", "GT_dets", "Pred_dets")


def perturbed_tracker(gt_path, seed):
    """Tracker text made from every row of a gt file (see the module docstring)."""
    rng = np.random.default_rng(seed)
    gt = read_mot(gt_path)
    keep = rng.random(len(gt)) > 0.2
    xywh = gt.xywh.astype(np.float64) + rng.normal(0, 4, (len(gt), 4))
    xywh[:, 2:] = np.maximum(xywh[:, 2:], 2)
    ids = gt.id.copy()
    ids[(gt.id % 3 == 0) & (gt.frame > np.median(gt.frame))] += 1000
    lines = [f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.3f},-1,-1,-1"
             for f, i, (x, y, w, h), s, k in zip(gt.frame, ids, xywh, rng.random(len(gt)), keep) if k]
    for f in np.unique(gt.frame)[::2]:
        lines.append(f"{f},{5000 + f},{rng.uniform(0, 500):.2f},{rng.uniform(0, 300):.2f},40.00,90.00,0.5,-1,-1,-1")
    return "\n".join(lines) + "\n"


def prepare(data: Path, root: Path):
    """gt copied without frames to ``root/gt``, tracker files to
    ``root/trackers/perturbed/data``; returns ``(gt_folder, tracker_data_folder, seqs)``."""
    gt_folder, trk = root / "gt", root / "trackers" / "perturbed" / "data"
    trk.mkdir(parents=True)
    seqs = sorted(p.name for p in data.iterdir() if (p / "seqinfo.ini").is_file())
    for k, name in enumerate(seqs):
        (gt_folder / name / "gt").mkdir(parents=True)
        shutil.copy(data / name / "seqinfo.ini", gt_folder / name / "seqinfo.ini")
        shutil.copy(data / name / "gt" / "gt.txt", gt_folder / name / "gt" / "gt.txt")
        (trk / f"{name}.txt").write_text(perturbed_tracker(data / name / "gt" / "gt.txt", seed=k))
    return gt_folder, trk, seqs


def trackeval_mot17(gt_folder, trackers_folder, seqs):
    """TrackEval's own MotChallenge2DBox + HOTA/CLEAR/Identity (its evaluator adds Count),
    as run_mot_challenge.py runs them; returns TrackEval's results for tracker 'perturbed'."""
    import trackeval

    ev = trackeval.Evaluator({"USE_PARALLEL": False, "PRINT_RESULTS": False, "PRINT_CONFIG": False,
                              "TIME_PROGRESS": False, "OUTPUT_SUMMARY": False, "OUTPUT_DETAILED": False,
                              "PLOT_CURVES": False, "DISPLAY_LESS_PROGRESS": True})
    ds = trackeval.datasets.MotChallenge2DBox({
        "GT_FOLDER": str(gt_folder), "TRACKERS_FOLDER": str(trackers_folder), "SKIP_SPLIT_FOL": True,
        "SEQ_INFO": {s: None for s in seqs}, "BENCHMARK": "MOT17", "TRACKERS_TO_EVAL": ["perturbed"],
        "PRINT_CONFIG": False})
    cfg = {"THRESHOLD": 0.5, "PRINT_CONFIG": False}
    res, _ = ev.evaluate([ds], [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR(cfg),
                                trackeval.metrics.Identity(cfg)])
    return res["MotChallenge2DBox"]["perturbed"]


def trackeval_figures(raw):
    """pstrack's flat names of TrackEval's results of one sequence (or COMBINED_SEQ)."""
    r = raw["pedestrian"]
    return {k: float(np.mean(r[m][f])) for k, (m, f) in _FIELDS.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "MOT17-mini" / "train"))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        gt_folder, trk, seqs = prepare(Path(args.data), Path(tmp))
        ref = trackeval_mot17(gt_folder, Path(tmp) / "trackers", seqs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ours = evaluate(gt_folder, trk, benchmark="mot17")
            generic = evaluate(gt_folder, trk)
    worst = 0.0
    for name in seqs + ["COMBINED"]:
        want = trackeval_figures(ref["COMBINED_SEQ" if name == "COMBINED" else name])
        got = ours["combined"] if name == "COMBINED" else ours["sequences"][name]
        worst = max(worst, max(abs(float(got[k]) - want[k]) for k in _FIELDS))
    want = trackeval_figures(ref["COMBINED_SEQ"])
    print(f"MOT17-mini, {len(seqs)} sequences, perturbed-gt tracker")
    print("source".ljust(30) + "".join(k.rjust(10) for k in SHOWN))
    for label, figs in (("TrackEval MotChallenge2DBox", want), ("pstrack --benchmark mot17", ours["combined"]),
                        ("pstrack --benchmark generic", generic["combined"])):
        print(label.ljust(30) + "".join((f"{int(figs[k])}" if k in COUNTS else f"{figs[k]:.4f}").rjust(10)
                                        for k in SHOWN))
    print(f"largest |pstrack - TrackEval| over {len(seqs) + 1} rows x {len(_FIELDS)} fields: {worst:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
