"""Benchmark modes of ``pstrack eval``: labels-only gt folders, TrackEval's MOTChallenge
preprocessing (equal to TrackEval's own MotChallenge2DBox on MOT17-mini), the JRDB
toolkit's rules and OSPA fields, and fixtures shaped like DanceTrack, SportsMOT, JRDB and
EmboTrack so that a layout change breaks a test."""

from __future__ import annotations

import importlib.util
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import SHARED_DATA, write_seqinfo

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.motio import read_mot
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError
from pstrack.eval import evaluate
from pstrack.eval.benchmarks import preprocess


def _bench(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module

BENCH = Path(__file__).resolve().parents[1] / "bench"
MOT17_MINI = SHARED_DATA / "MOT17-mini" / "train"
needs_mot17 = pytest.mark.skipif(not MOT17_MINI.is_dir(), reason="../shared/data/MOT17-mini is absent")
PARITY_KEYS = ("HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr", "MOTA", "MOTP",
               "IDF1", "IDP", "IDR", "IDSW", "FP", "FN", "TP", "MT", "PT", "ML", "Frag", "IDTP",
               "IDFP", "IDFN", "GT_dets", "Pred_dets", "GT_ids", "Pred_ids", "Frames")

COUNT_KEYS = {"IDSW", "FP", "FN", "TP", "MT", "PT", "ML", "Frag", "IDTP", "IDFP", "IDFN", "GT_dets",
              "Pred_dets", "GT_ids", "Pred_ids", "Frames"}


def labels_only_seq(root, name, length, gt_lines, width=640, height=480):
    """A sequence folder as TrackEval's gt folders hold it: seqinfo.ini and gt/gt.txt only."""
    folder = root / name
    (folder / "gt").mkdir(parents=True)
    write_seqinfo(folder, name, length, width, height)
    (folder / "gt" / "gt.txt").write_text("".join(f"{ln}\n" for ln in gt_lines))
    return folder


@pytest.fixture(scope="module")
def mot17_run(tmp_path_factory):
    """MOT17-mini's gt copied without frames (TrackEval's gt layout), a perturbed tracker,
    scored by TrackEval's own dataset class and by pstrack --benchmark mot17."""
    if not MOT17_MINI.is_dir():
        pytest.skip("../shared/data/MOT17-mini is absent")
    parity = _bench("mot17_parity")
    root = tmp_path_factory.mktemp("mot17")
    gt_folder, trk, seqs = parity.prepare(MOT17_MINI, root)
    ref = parity.trackeval_mot17(gt_folder, root / "trackers", seqs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours = evaluate(gt_folder, trk, benchmark="mot17")
        generic = evaluate(gt_folder, trk)
        with_frames = evaluate(MOT17_MINI, trk, benchmark="mot17")
    return {"ref": ref, "ours": ours, "generic": generic, "with_frames": with_frames, "seqs": seqs}


@needs_mot17
def test_mot17_mini_equals_trackeval_run_mot_challenge(mot17_run):
    ref, ours = mot17_run["ref"], mot17_run["ours"]
    for name in mot17_run["seqs"] + ["COMBINED"]:
        want = _bench("mot17_parity").trackeval_figures(ref["COMBINED_SEQ" if name == "COMBINED" else name])
        got = ours["combined"] if name == "COMBINED" else ours["sequences"][name]
        for key in PARITY_KEYS:
            if key in COUNT_KEYS:
                assert got[key] == want[key], (name, key)
            else:       # pstrack holds boxes as float32, TrackEval as float64: IoUs differ at 1e-8
                assert got[key] == pytest.approx(want[key], abs=1e-6), (name, key)


@needs_mot17
def test_mot17_preprocessing_changes_the_figures(mot17_run):
    """The generic path counts the tracker boxes on distractors as false positives; the
    MOT17 mode removes them (otherwise the parity test above would prove little)."""
    ours, generic = mot17_run["ours"]["combined"], mot17_run["generic"]["combined"]
    assert generic["FP"] > ours["FP"] and generic["Pred_dets"] > ours["Pred_dets"]
    assert generic["GT_dets"] == ours["GT_dets"]        # all MOT17 conf-1 rows are pedestrians
    assert generic["MOTA"] < ours["MOTA"]


@needs_mot17
def test_mot17_with_frames_scores_the_same(mot17_run):
    """The dataset with its frames and the labels-only copy give the same figures."""
    a, b = mot17_run["with_frames"], mot17_run["ours"]
    assert a["combined"] == b["combined"]


# -- labels-only gt folders ------------------------------------------------------------
def test_labels_only_gt_folder_is_scored(tmp_path, capsys):
    gt_root = tmp_path / "gt"
    gt_lines = [f"{f},1,{10 + f},20,30,60,1,1,1" for f in range(1, 6)]
    labels_only_seq(gt_root, "SEQ-01", 8, gt_lines)
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "SEQ-01.txt").write_text("".join(f"{f},7,{10 + f},20,30,60,1,-1,-1,-1\n" for f in range(1, 6)))
    (seq,) = find_sequences(gt_root, frames_required=False)
    assert seq.labels_only and seq.frame_numbers == [] and seq.length == 8
    with pytest.raises(PstrackError, match="no frames"):
        find_sequences(gt_root)                      # training still needs its frames
    assert main(["eval", "--data", str(gt_root), "--tracks", str(pred), "--benchmark", "mot17"]) == 0
    out = capsys.readouterr().out
    assert "SEQ-01" in out and "1.0000" in out
    res = evaluate(gt_root, pred, benchmark="mot17")
    assert res["combined"]["Frames"] == 8 and res["combined"]["HOTA"] == pytest.approx(1.0)


def test_labels_only_rows_past_seqlength_name_the_line(tmp_path):
    gt_root = tmp_path / "gt"
    labels_only_seq(gt_root, "S", 4, ["1,1,1,1,5,5,1,1,1", "5,1,1,1,5,5,1,1,1"])
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "S.txt").write_text("1,1,1,1,5,5,1,-1,-1,-1\n")
    with pytest.raises(PstrackError, match="frame 5, outside the sequence's frames 1..4") as err:
        evaluate(gt_root, pred)
    assert err.value.line == 2


# -- MOTChallenge preprocessing on hand-made rows ---------------------------------------
def test_mot17_rules_by_hand(tmp_path):
    gt_root = tmp_path / "gt"
    gt_lines = ["1,1,0,0,10,20,1,1,1",       # pedestrian, evaluated
                "1,2,100,0,10,20,0,7,1",     # static person (distractor): a box on it goes
                "1,3,200,0,10,20,0,1,1",     # pedestrian marked zero: not evaluated, box stays FP
                "1,4,300,0,10,20,0,3,1"]     # car (not a distractor): a box on it is a FP
    labels_only_seq(gt_root, "S", 1, gt_lines)
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "S.txt").write_text("1,1,0,0,10,20,1,-1,-1,-1\n1,2,101,0,10,20,1,-1,-1,-1\n"
                                "1,3,200,0,10,20,1,-1,-1,-1\n1,4,300,0,10,20,1,-1,-1,-1\n")
    mot = evaluate(gt_root, pred, benchmark="mot17")["combined"]
    assert (mot["TP"], mot["FP"], mot["FN"], mot["GT_dets"], mot["Pred_dets"]) == (1, 2, 0, 1, 3)
    gen = evaluate(gt_root, pred, benchmark="generic")["combined"]
    assert (gen["TP"], gen["FP"], gen["Pred_dets"]) == (1, 3, 4)
    # MOT20 also counts non_mot_vehicle (6) as a distractor
    (gt_root / "S" / "gt" / "gt.txt").write_text("1,1,0,0,10,20,1,1,1\n1,4,300,0,10,20,0,6,1\n")
    (pred / "S.txt").write_text("1,1,0,0,10,20,1,-1,-1,-1\n1,4,300,0,10,20,1,-1,-1,-1\n")
    assert evaluate(gt_root, pred, benchmark="mot17")["combined"]["FP"] == 1
    assert evaluate(gt_root, pred, benchmark="mot20")["combined"]["FP"] == 0


def test_a_distractor_match_needs_iou_half(tmp_path):
    gt = labels_only_seq(tmp_path / "gt", "S", 1, ["1,1,0,0,10,10,0,8,1"]) / "gt" / "gt.txt"
    pred_file = tmp_path / "p.txt"
    for dx, kept in ((3, 0), (4, 1)):          # IoU 7/13 = 0.54 -> removed; 6/14 = 0.43 -> kept
        pred_file.write_text(f"1,9,{dx},0,10,10,1,-1,-1,-1\n")
        g, p = preprocess("mot17", read_mot(gt), read_mot(pred_file))
        assert len(g) == 0 and len(p) == kept


def test_mot17_bad_classes_name_the_line(tmp_path):
    gt_root = tmp_path / "gt"
    labels_only_seq(gt_root, "S", 2, ["1,1,0,0,10,20,1,1,1", "2,1,0,0,10,20,1,14,1"])
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "S.txt").write_text("1,1,0,0,10,20,1,-1,-1,-1\n")
    with pytest.raises(PstrackError, match="class 14") as err:
        evaluate(gt_root, pred, benchmark="mot17")
    assert err.value.line == 2
    (gt_root / "S" / "gt" / "gt.txt").write_text("1,1,0,0,10,20,1\n")      # no class column
    with pytest.raises(PstrackError, match="no class"):
        evaluate(gt_root, pred, benchmark="mot17")
    (gt_root / "S" / "gt" / "gt.txt").write_text("1,1,0,0,10,20,1,1,1\n")
    (pred / "S.txt").write_text("1,1,0,0,10,20,1,-1,-1,-1\n2,1,0,0,10,20,1,3,-1,-1\n")
    with pytest.raises(PstrackError, match="class 3") as err:
        evaluate(gt_root, pred, benchmark="mot17")
    assert err.value.line == 2
    with pytest.raises(SystemExit):
        main(["eval", "--data", str(gt_root), "--tracks", str(pred), "--benchmark", "kitti"])


# -- JRDB --------------------------------------------------------------------------------
def jrdb_box(tid, x, occlusion="Fully_visible", no_eval=False, w=20, h=40):
    return {"label_id": f"pedestrian:{tid}", "box": [x, 5, w, h],
            "attributes": {"occlusion": occlusion, "truncated": "false", "no_eval": no_eval,
                           "interpolated": False, "area": w * h}}


def make_jrdb(root, frames=True, width=376, height=48):
    """A tiny JRDB-shaped download: one sequence, 4 frames, stitched and camera-0 labels.
    Track 1 is always visible, track 2 is Fully_occluded on frames 2-3, track 3 is no_eval."""
    seq = "bytes-cafe-2019-02-07_0"
    labels = {}
    for k in range(4):
        labels[f"{k:06d}.jpg"] = [jrdb_box(1, 10 + 5 * k),
                                  jrdb_box(2, 100, "Fully_occluded" if k in (1, 2) else "Mostly_visible"),
                                  jrdb_box(3, 200, "Severely_occluded", no_eval=True)]
    for sub, name in (("labels_2d_stitched", f"{seq}.json"), ("labels_2d", f"{seq}_image0.json")):
        (root / "labels" / sub).mkdir(parents=True, exist_ok=True)
        (root / "labels" / sub / name).write_text(json.dumps({"labels": labels}))
    if frames:
        import cv2

        for view, w in (("image_stitched", width), ("image_0", width // 5)):
            d = root / "images" / view / seq
            d.mkdir(parents=True)
            for k in range(4):
                cv2.imwrite(str(d / f"{k:06d}.jpg"), np.full((height, w, 3), 40 * k, np.uint8))
    return seq


def test_jrdb_labels_and_sequences(tmp_path):
    name = make_jrdb(tmp_path)
    (seq,) = find_sequences(tmp_path)
    assert (seq.name, seq.width, seq.height, seq.length, seq.fps) == (name, 376, 48, 4, 15.0)
    assert seq.frame_numbers == [1, 2, 3, 4]              # image 000000.jpg is frame 1
    assert int(seq.frame(1).mean()) == 0 and int(seq.frame(4).mean()) == 120
    gt = read_gt(seq, evaluated_only=False)
    assert len(gt) == 12 and sorted(set(gt.id.tolist())) == [1, 2, 3]
    assert gt.xywh[gt.frame == 3][0].tolist() == [20, 5, 20, 40]
    occ = gt.extra[:, 1]
    assert occ[(gt.id == 2) & (gt.frame == 2)][0] == 3 and occ[(gt.id == 2) & (gt.frame == 1)][0] == 1
    assert gt.extra[gt.id == 3, 2].tolist() == [1, 1, 1, 1]      # no_eval
    evaluated = read_gt(seq)                       # what points/box training may use
    assert len(evaluated) == 12 - 2 - 4
    (cam,) = find_sequences(tmp_path, split="image_0")
    assert cam.name == f"{name}_image0" and cam.width == 75 and read_gt(cam, False).frame.max() == 4


def test_jrdb_scores_as_the_toolkit(tmp_path):
    make_jrdb(tmp_path)
    (seq,) = find_sequences(tmp_path)
    gt = read_gt(seq, evaluated_only=False)
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / f"{seq.name}.txt").write_text("".join(
        f"{f},{i},{x},{y},{w},{h},1,-1,-1,-1\n" for f, i, (x, y, w, h) in zip(gt.frame, gt.id, gt.xywh)))
    tk = evaluate(tmp_path, pred, benchmark="jrdb")["combined"]
    # the toolkit drops the Fully_occluded gt and never removes tracker boxes: 2 FPs; no_eval is scored
    assert (tk["GT_dets"], tk["Pred_dets"], tk["TP"], tk["FP"], tk["FN"]) == (10, 12, 10, 2, 0)
    ig = evaluate(tmp_path, pred, benchmark="jrdb-ignore")["combined"]
    # no_eval and fully occluded boxes as ignore regions: neither misses nor false positives
    assert (ig["GT_dets"], ig["Pred_dets"], ig["TP"], ig["FP"], ig["FN"]) == (6, 6, 6, 0, 0)
    assert ig["HOTA"] == pytest.approx(1.0) and ig["OSPA"] == 0.0
    # the JRDB toolkit's OSPA fields (p = 1: OSPA = OSPA_CARD + OSPA_LOC)
    assert tk["OSPA"] == pytest.approx(tk["OSPA_CARD"] + tk["OSPA_LOC"])
    # pstrack's frame numbers are the toolkit's plus one; a row on frame 5 has no image
    (pred / f"{seq.name}.txt").write_text("5,1,0,0,5,5,1,-1,-1,-1\n")
    with pytest.raises(PstrackError, match="frame 5"):
        evaluate(tmp_path, pred, benchmark="jrdb")


def test_jrdb_labels_only_and_bad_labels(tmp_path):
    name = make_jrdb(tmp_path, frames=False)
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / f"{name}.txt").write_text("1,1,10,5,20,40,1,-1,-1,-1\n")
    res = evaluate(tmp_path, pred, benchmark="jrdb")
    assert res["combined"]["Frames"] == 4 and res["combined"]["TP"] == 1
    bad = tmp_path / "labels" / "labels_2d_stitched" / f"{name}.json"
    bad.write_text('{"labels": {"000000.jpg": [{"label_id": "pedestrian:1", "box": [1, 2, 3]}]}}')
    with pytest.raises(PstrackError, match="malformed JRDB box in 000000.jpg"):
        evaluate(tmp_path, pred, benchmark="jrdb")
    bad.write_text('{"labels": {"000000.jpg": [\n{"label_id": "pedestrian:1",\n "box": [1, 2, 3, 4],}]}}')
    with pytest.raises(PstrackError, match="malformed JRDB label file") as err:
        evaluate(tmp_path, pred, benchmark="jrdb")
    assert err.value.line == 3


def test_jrdb_ospa_pinned_by_hand(tmp_path):
    """OSPA, OSPA_CARD, OSPA_LOC as the JRDB toolkit's OSPA metric computes them (c = 1,
    p = 1, distance 1 - IoU, the mean over each pair's union of frames), worked out by hand:
    gt tracks A (frames 1-4) and B (frames 1-4, elsewhere), one predicted track equal to A on
    frames 1-2. d(A, P) = (0 + 0 + 1 + 1) / 4 = 0.5, d(B, P) = 1; P goes to A; m = 2, n = 1:
    OSPA_CARD = |m - n| / max(m, n) = 0.5, OSPA_LOC = 0.5 / 2 = 0.25, OSPA = 0.75."""
    gt_root = tmp_path / "gt"
    labels_only_seq(gt_root, "S", 4, [f"{f},{i},{x},0,10,10,1,1,1" for f in range(1, 5)
                                      for i, x in ((1, 0), (2, 100))])
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "S.txt").write_text("1,7,0,0,10,10,1,-1,-1,-1\n2,7,0,0,10,10,1,-1,-1,-1\n")
    figs = evaluate(gt_root, pred, benchmark="mot17")["combined"]
    assert (figs["OSPA"], figs["OSPA_CARD"], figs["OSPA_LOC"]) == pytest.approx((0.75, 0.5, 0.25))
    # a half-overlapping box on A's frames 1-2 (IoU 1/3): d(A, P) = (2/3 * 2 + 2) / 4
    (pred / "S.txt").write_text("1,7,5,0,10,10,1,-1,-1,-1\n2,7,5,0,10,10,1,-1,-1,-1\n")
    figs = evaluate(gt_root, pred)["combined"]
    loc = (2 * (2 / 3) + 2) / 4 / 2
    assert (figs["OSPA"], figs["OSPA_CARD"], figs["OSPA_LOC"]) == pytest.approx((0.5 + loc, 0.5, loc))
    # two sequences combine as the plain mean (the toolkit's _combine_average)
    labels_only_seq(gt_root, "T", 2, ["1,1,0,0,10,10,1,1,1"])
    (pred / "T.txt").write_text("1,3,0,0,10,10,1,-1,-1,-1\n")
    two = evaluate(gt_root, pred)
    assert two["sequences"]["T"]["OSPA"] == 0.0
    assert two["combined"]["OSPA"] == pytest.approx((0.5 + loc) / 2)


# -- DanceTrack, SportsMOT, EmboTrack layouts --------------------------------------------
def mot_seq(folder, name, frames=3, pad=8, width=64, height=32, gt=True):
    """A MOT-style sequence with frames (``pad``-digit names) and, optionally, gt."""
    import cv2

    seq = folder / name
    (seq / "img1").mkdir(parents=True)
    for k in range(1, frames + 1):
        cv2.imwrite(str(seq / "img1" / f"{k:0{pad}d}.jpg"), np.full((height, width, 3), 9 * k, np.uint8))
    write_seqinfo(seq, name, frames, width, height)
    if gt:
        (seq / "gt").mkdir()
        (seq / "gt" / "gt.txt").write_text("".join(f"{k},1,{2 + k},3,10,20,1,1,1\n" for k in range(1, frames + 1)))
    return seq


def perfect_pred(folder, names, frames=3):
    folder.mkdir(exist_ok=True)
    for n in names:
        (folder / f"{n}.txt").write_text("".join(f"{k},4,{2 + k},3,10,20,1,-1,-1,-1\n" for k in range(1, frames + 1)))
    return folder


def test_dancetrack_layout(tmp_path):
    """DanceTrack: <root>/{train,val,test}/dancetrackNNNN/ (8-digit frames, no gt in test)
    and <root>/{train,val,test}_seqmap.txt with a 'name' header."""
    for split, names in (("train", ["dancetrack0001", "dancetrack0002"]), ("val", ["dancetrack0004"]),
                         ("test", ["dancetrack0003"])):
        for n in names:
            mot_seq(tmp_path / split, n, gt=split != "test")
        (tmp_path / f"{split}_seqmap.txt").write_text("name\n" + "".join(f"{n}\n" for n in names))
    assert [s.name for s in find_sequences(tmp_path, split="train")] == ["dancetrack0001", "dancetrack0002"]
    assert len(find_sequences(tmp_path)) == 4
    pred = perfect_pred(tmp_path / "pred", ["dancetrack0004"])
    res = evaluate(tmp_path, pred, split="val", seqmap=tmp_path / "val_seqmap.txt", benchmark="dancetrack")
    assert list(res["sequences"]) == ["dancetrack0004"] and res["combined"]["HOTA"] == pytest.approx(1.0)
    with pytest.raises(PstrackError, match="no gt"):
        evaluate(tmp_path, perfect_pred(tmp_path / "p2", ["dancetrack0003"]), split="test",
                 benchmark="dancetrack")


def test_sportsmot_layout(tmp_path):
    """SportsMOT: <root>/dataset/{train,val,test}/v_<youtube id>_c<clip>/ (6-digit frames) and
    <root>/splits_txt/{train,val,test}.txt (one name a line, no header)."""
    data = tmp_path / "dataset"
    split_names = {"train": ["v_-6Os86HzwCs_c001", "v_2j7kLB-vEEk_c005"], "val": ["v_00HRwkvvjtQ_c001"],
                   "test": ["v_1UDUODIBSsc_c004"]}
    (tmp_path / "splits_txt").mkdir()
    for split, names in split_names.items():
        for n in names:
            mot_seq(data / split, n, pad=6, gt=split != "test")
        (tmp_path / "splits_txt" / f"{split}.txt").write_text("".join(f"{n}\n" for n in names))
    assert [s.name for s in find_sequences(data, split="train", seqmap=tmp_path / "splits_txt" / "train.txt")] \
        == sorted(split_names["train"])
    pred = perfect_pred(tmp_path / "pred", split_names["val"])
    res = evaluate(data, pred, split="val", seqmap=tmp_path / "splits_txt" / "val.txt", benchmark="sportsmot")
    assert res["combined"]["IDF1"] == pytest.approx(1.0) and res["settings"]["benchmark"] == "sportsmot"


def test_embotrack_layout(tmp_path):
    """EmboTrack / QuadTrack as pstrack reads them (docs: issue17 notes): MOT layout
    <root>/{train,test}/<seq>/ with panoramic frames (width several times the height) and
    <root>/seqmaps/<split>.txt; scored with the generic rules."""
    for split, names in (("train", ["quad-01", "quad-02"]), ("test", ["quad-03"])):
        for n in names:
            mot_seq(tmp_path / split, n, pad=6, width=256, height=32)
    (tmp_path / "seqmaps").mkdir()
    (tmp_path / "seqmaps" / "test.txt").write_text("name\nquad-03\n")
    (seq,) = find_sequences(tmp_path, split="test", seqmap="test")
    assert seq.width / seq.height == 8 and seq.num_frames == 3
    res = evaluate(tmp_path, perfect_pred(tmp_path / "pred", ["quad-03"]), split="test", seqmap="test")
    assert res["combined"]["MOTA"] == pytest.approx(1.0)


def test_trackeval_gt_layout(tmp_path):
    """TrackEval's own folders: data/gt/mot_challenge/MOT17-train/<seq>/ (labels only) with
    data/gt/mot_challenge/seqmaps/MOT17-train.txt, trackers under
    data/trackers/mot_challenge/MOT17-train/<tracker>/data/."""
    gt_root = tmp_path / "data" / "gt" / "mot_challenge"
    for name in ("MOT17-02-FRCNN", "MOT17-04-FRCNN"):
        labels_only_seq(gt_root / "MOT17-train", name, 3,
                        [f"{f},1,10,10,20,40,1,1,1.0" for f in (1, 2, 3)] + ["2,2,100,10,20,40,0,7,1.0"])
    (gt_root / "seqmaps").mkdir()
    (gt_root / "seqmaps" / "MOT17-train.txt").write_text("name\nMOT17-02-FRCNN\n")
    pred = tmp_path / "data" / "trackers" / "mot_challenge" / "MOT17-train" / "mine" / "data"
    perfect = "".join(f"{f},5,10,10,20,40,1,-1,-1,-1\n" for f in (1, 2, 3)) + "2,6,100,10,20,40,1,-1,-1,-1\n"
    pred.mkdir(parents=True)
    for name in ("MOT17-02-FRCNN", "MOT17-04-FRCNN"):
        (pred / f"{name}.txt").write_text(perfect)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # MOT17-04 has a file but is not in the seqmap
        res = evaluate(gt_root, pred, split="MOT17-train", seqmap="MOT17-train", benchmark="mot17")
    assert list(res["sequences"]) == ["MOT17-02-FRCNN"]
    assert res["combined"]["FP"] == 0 and res["combined"]["HOTA"] == pytest.approx(1.0)
