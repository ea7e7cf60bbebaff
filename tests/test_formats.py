"""Labelling tools' formats: clicks in from CVAT / Label Studio / CSV, boxes out to CVAT,
Label Studio, COCO, YOLO and MOT, each export read back by an independent reader
(dagshub-annotation-converter for CVAT, Label Studio and MOT; pycocotools for COCO;
supervision for YOLO), and one-line errors for malformed files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError, PstrackWarning
from pstrack.labels.points import read_points
from pstrack.labels.pseudo_boxes import read_pseudo

W, H, FRAMES = 160, 128, 8


# -- files as the tools write them (written here by hand, not by pstrack) ----------------

def cvat_xml(name, tracks, size=(W, H), extra=""):
    """CVAT for video 1.1 XML; tracks: {id: [(cvat_frame, x, y, outside, occluded, keyframe)]}."""
    out = ['<?xml version="1.0" encoding="utf-8"?>', "<annotations>", "  <version>1.1</version>",
           "  <meta>", "    <task>", f"      <name>{name}</name>", f"      <size>{FRAMES}</size>",
           "      <mode>interpolation</mode>", "      <original_size>",
           f"        <width>{size[0]}</width>", f"        <height>{size[1]}</height>",
           "      </original_size>", "    </task>", "  </meta>"]
    for tid, rows in tracks.items():
        out.append(f'  <track id="{tid}" label="person" source="manual">')
        for f, x, y, outside, occ, key in rows:
            out.append(f'    <points frame="{f}" outside="{outside}" occluded="{occ}" keyframe="{key}" '
                       f'points="{x:.2f},{y:.2f}" z_order="0"/>')
        out.append("  </track>")
    out.append(extra + "</annotations>")
    return "\n".join(out) + "\n"


def ls_tasks(clicks, seq_name, per_region=True):
    """Label Studio keypoint export, one task per frame; clicks: [(frame, id, x, y)]."""
    tasks = []
    for k in sorted({c[0] for c in clicks}):
        result = []
        for f, tid, x, y in clicks:
            if f != k:
                continue
            rid = f"r{k}_{tid}"
            label = ["person"] if per_region else [f"person-{tid}"]
            result.append({"id": rid, "type": "keypointlabels", "from_name": "kp", "to_name": "image",
                           "original_width": W, "original_height": H,
                           "value": {"x": 100 * x / W, "y": 100 * y / H, "width": 0.6, "keypointlabels": label}})
            if per_region:
                result.append({"id": rid, "type": "number", "from_name": "track", "to_name": "image",
                               "value": {"number": tid}})
        tasks.append({"id": 100 + k, "data": {"image": f"/data/local-files/?d=mot/{seq_name}/img1/{k:06d}.jpg"},
                      "annotations": [{"id": k, "result": result, "was_cancelled": False}]})
    return tasks


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Two synthetic sequences, their gt-centre clicks, and TFP pseudo boxes of the clicks
    imported from a CVAT file (the round trip's first two steps)."""
    from pstrack.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("formats")
    generate_dataset(root / "data", num_seqs=2, num_frames=FRAMES, num_objects=3, seed=5, width=W, height=H)
    seqs = find_sequences(root / "data")
    clicks = {}
    for s in seqs:
        gt = read_gt(s)
        c = gt.xywh[:, :2] + gt.xywh[:, 2:] / 2
        clicks[s.name] = sorted((int(f), int(i), float(x), float(y)) for f, i, (x, y) in zip(gt.frame, gt.id, c))
    name = seqs[0].name
    tracks = {}
    for f, tid, x, y in clicks[name]:
        tracks.setdefault(tid, []).append((f - 1, x, y, 0, 0, 1))
    (root / "clicks.xml").write_text(cvat_xml(name, tracks))
    assert main(["import", "--from", "cvat-video", str(root / "clicks.xml"), "--data", str(root / "data"),
                 "--out", str(root / "points")]) == 0
    with pytest.warns(PstrackWarning, match="no points file"):      # the second sequence has no clicks
        assert main(["pseudo", "--data", str(root / "data"), "--points", str(root / "points"),
                     "--out", str(root / "pseudo"), "--quiet"]) == 0
    return {"root": root, "seqs": seqs, "clicks": clicks, "name": name,
            "pseudo": read_pseudo(root / "pseudo" / f"{name}.txt")}


def as_rows(pts):
    return sorted((int(f), int(i), round(float(x), 2), round(float(y), 2)) for f, i, (x, y) in
                  zip(pts.frame, pts.id, pts.xy))


def same_clicks(pts, clicks):
    got = as_rows(pts)
    assert [g[:2] for g in got] == [c[:2] for c in clicks]
    assert np.allclose([g[2:] for g in got], [c[2:] for c in clicks], atol=0.01)


# -- import ------------------------------------------------------------------------------

def test_cvat_import_keeps_every_click_and_the_class(world):
    root, name = world["root"], world["name"]
    pts = read_points(root / "points" / f"{name}.txt")
    same_clicks(pts, world["clicks"][name])
    assert np.all(pts.conf == 1)
    assert json.loads((root / "points" / "classes.json").read_text())[name] == {"1": "person", "2": "person",
                                                                               "3": "person"}


def test_cvat_outside_occluded_and_interpolated_rows(world, tmp_path):
    root, name = world["root"], world["name"]
    # track 1: keyframes at CVAT frames 0 and 4, CVAT's interpolation in 1-3, occluded at 4,
    # outside from 5 (a row there ends the segment), back at 7.
    rows = [(0, 10, 10, 0, 0, 1), (1, 12, 10, 0, 0, 0), (2, 14, 10, 0, 0, 0), (3, 16, 10, 0, 0, 0),
            (4, 18, 10, 0, 1, 1), (5, 18, 10, 1, 0, 1), (7, 30, 20, 0, 0, 1)]
    xml = cvat_xml(name, {1: rows})
    (tmp_path / "t.xml").write_text(xml)
    with zipfile.ZipFile(tmp_path / "task.zip", "w") as z:      # CVAT's export zip
        z.writestr("annotations.xml", xml)
    for f, extra in (("t.xml", []), ("task.zip", []), ("t.xml", ["--keyframes-only"])):
        out = tmp_path / f"p-{f}-{len(extra)}"
        assert main(["import", "--from", "cvat-video", str(tmp_path / f), "--data", str(root / "data"),
                     "--out", str(out), *extra]) == 0
        pts = read_points(out / f"{name}.txt")
        conf = dict(zip(pts.frame.tolist(), pts.conf.tolist()))
        if extra:
            assert sorted(conf) == [1, 5, 8]                        # the clicked frames only
        else:
            assert sorted(conf) == [1, 2, 3, 4, 5, 8]               # no point while outside (frames 6, 7)
            assert conf[2] < 1 and conf[3] < conf[2] and conf[4] == pytest.approx(conf[2])
        assert conf[1] == 1 and conf[8] == 1 and conf[5] == pytest.approx(0.5)   # occluded


def test_label_studio_import_two_ways_of_naming_the_track(world, tmp_path):
    root = world["root"]
    for per_region in (True, False):
        path = tmp_path / f"ls-{per_region}.json"        # both sequences in one export
        path.write_text(json.dumps([t for seq, clicks in world["clicks"].items()
                                    for t in ls_tasks(clicks, seq, per_region)]))
        out = tmp_path / f"p{per_region}"
        assert main(["import", "--from", "label-studio", str(path), "--data", str(root / "data"),
                     "--out", str(out)]) == 0
        for seq, clicks in world["clicks"].items():
            same_clicks(read_points(out / f"{seq}.txt"), clicks)
            assert set(json.loads((out / "classes.json").read_text())[seq].values()) == {"person"}


def test_csv_import_several_sequences_at_once(world, tmp_path):
    root = world["root"]
    lines = ["sequence,frame,id,x,y,label"]
    for seq, clicks in world["clicks"].items():
        lines += [f"{seq},{f},{i},{x:.2f},{y:.2f},{'car' if i == 2 else 'person'}" for f, i, x, y in clicks]
    (tmp_path / "c.csv").write_text("\n".join(lines) + "\n")
    assert main(["import", "--from", "csv", str(tmp_path / "c.csv"), "--data", str(root / "data"),
                 "--out", str(tmp_path / "p")]) == 0
    for seq, clicks in world["clicks"].items():
        same_clicks(read_points(tmp_path / "p" / f"{seq}.txt"), clicks)
    assert json.loads((tmp_path / "p" / "classes.json").read_text())[world["name"]]["2"] == "car"


# -- export, read back by independent readers ---------------------------------------------

def export(world, fmt, tmp_path, *extra):
    root = world["root"]
    out = tmp_path / fmt
    assert main(["export", "--pseudo", str(root / "pseudo"), "--data", str(root / "data"), "--to", fmt,
                 "--out", str(out), *extra]) == 0
    return out


def pseudo_by_key(world):
    p = world["pseudo"]
    ok = ~p.failed
    return {(int(f), int(i)): b for f, i, b in zip(p.frame[ok], p.id[ok], p.xywh[ok].astype(float))}


def test_cvat_video_export_reads_back(world, tmp_path):
    from dagshub_annotation_converter.converters.cvat import load_cvat_from_xml_file

    out = export(world, "cvat-video", tmp_path)
    xml = (out / f"{world['name']}.xml").read_text()
    assert '<attribute name="S_joint">' in xml and "<original_size>" in xml
    seq = load_cvat_from_xml_file(out / f"{world['name']}.xml")
    got = {}
    for track in seq.tracks:
        for a in track.annotations:
            a = a.denormalized() if hasattr(a, "denormalized") else a
            got[(a.frame_number + 1, int(track.object_id))] = np.array([a.left, a.top, a.width, a.height])
    want = pseudo_by_key(world)
    assert sorted(got) == sorted(want)
    assert all(np.allclose(got[k], want[k], atol=0.01) for k in want)


def test_cvat_outside_row_after_each_segment(world, tmp_path):
    from pstrack.formats.boxes import BoxSet
    from pstrack.formats.cvat import format_cvat_video

    seq = world["seqs"][0]
    b = BoxSet(np.array([1, 2, 5]), np.array([4, 4, 4]), np.tile([1.0, 2.0, 10.0, 10.0], (3, 1)),
               np.array([0.5, 0.6, 0.7]), "S_joint", {4: "car"})
    xml = format_cvat_video(seq, b)
    rows = [ln.strip() for ln in xml.splitlines() if ln.strip().startswith("<box")]
    frames = [(r.split('frame="')[1].split('"')[0], r.split('outside="')[1][0]) for r in rows]
    assert frames == [("0", "0"), ("1", "0"), ("2", "1"), ("4", "0"), ("5", "1")]


def test_label_studio_export_reads_back(world, tmp_path):
    from dagshub_annotation_converter.converters.label_studio_video import (
        ls_video_json_to_video_ir,
    )

    out = export(world, "label-studio", tmp_path, "--write-video")
    tasks = json.loads((out / f"{world['name']}.json").read_text())
    assert len(tasks) == 1 and (out / f"{world['name']}.mp4").is_file()
    assert "<VideoRectangle" in (out / "label_config.xml").read_text()
    seq = ls_video_json_to_video_ir(json.dumps(tasks[0]))
    got = {}
    for track in seq.tracks:
        tid = int(track.object_id.split("-")[1])
        for a in track.annotations:
            got[(a.frame_number + 1, tid)] = np.array([a.left * W, a.top * H, a.width * W, a.height * H])
    want = pseudo_by_key(world)
    assert sorted(got) == sorted(want)
    assert all(np.allclose(got[k], want[k], atol=0.01) for k in want)
    for r in tasks[0]["annotations"][0]["result"]:
        enabled = [s["enabled"] for s in r["value"]["sequence"]]
        assert enabled[-1] is False and all(enabled[:-1])        # one segment each: closed at its end


def test_coco_export_reads_back(world, tmp_path):
    from pycocotools.coco import COCO

    out = export(world, "coco", tmp_path)
    coco = COCO(str(out / "annotations" / "instances_default.json"))
    assert [v["name"] for v in coco.dataset["videos"]] == [world["name"]]
    got = {}
    for img in coco.loadImgs(coco.getImgIds()):
        assert (out / "images" / "default" / img["file_name"]).is_file() and img["video_id"] == 1
        for a in coco.loadAnns(coco.getAnnIds(imgIds=img["id"])):
            assert 0 <= a["score"] <= 1 and a["track_id"] == a["instance_id"]
            got[(img["frame_id"] + 1, a["mot_track_id"])] = np.array(a["bbox"])
    want = pseudo_by_key(world)
    assert sorted(got) == sorted(want)
    assert all(np.allclose(got[k], want[k], atol=0.01) for k in want)
    assert {c["name"] for c in coco.loadCats(coco.getCatIds())} == {"person"}


def test_yolo_export_reads_back(world, tmp_path):
    import supervision as sv

    out = export(world, "yolo", tmp_path)
    name = world["name"]
    ds = sv.DetectionDataset.from_yolo(images_directory_path=str(out / "images" / name),
                                       annotations_directory_path=str(out / "labels" / name),
                                       data_yaml_path=str(out / "data.yaml"))
    assert ds.classes == ["person"] and len(ds) == FRAMES
    want = pseudo_by_key(world)
    n = 0
    for path, _, det in ds:
        k = int(path.split("/")[-1].split(".")[0])
        boxes = sorted(map(tuple, np.round(det.xyxy, 1)))
        ref = sorted(tuple(np.round([x, y, x + w, y + h], 1)) for (f, _), (x, y, w, h) in want.items() if f == k)
        assert np.allclose(boxes, ref, atol=0.2)
        n += len(boxes)
    assert n == len(want)


def test_mot_export_reads_back(world, tmp_path):
    from dagshub_annotation_converter.converters.mot import load_mot_from_dir

    out = export(world, "mot", tmp_path)
    seq, _ = load_mot_from_dir(out / world["name"])
    got = {(a.frame_number + 1, int(t.object_id)): np.array([a.left, a.top, a.width, a.height])
           for t in seq.tracks for a in t.annotations}
    want = pseudo_by_key(world)
    assert sorted(got) == sorted(want)
    assert all(np.allclose(got[k], want[k], atol=0.01) for k in want)
    # it is a MOTChallenge sequence pstrack itself opens, frames included
    [s] = find_sequences(out)
    assert s.num_frames == FRAMES and len(read_gt(s)) == len(want)


def test_tracks_export_lists_every_frame(world, tmp_path):
    from pycocotools.coco import COCO

    root, name = world["root"], world["name"]
    tracks = tmp_path / "tracks"
    tracks.mkdir()
    (tracks / f"{name}.txt").write_text("2,7,10,10,20,30,0.9,-1,-1,-1\n3,7,11,10,20,30,0.8,-1,-1,-1\n")
    out = tmp_path / "coco"
    assert main(["export", "--tracks", str(tracks), "--data", str(root / "data"), "--to", "coco",
                 "--out", str(out), "--no-images"]) == 0
    coco = COCO(str(out / "annotations" / "instances_default.json"))
    assert len(coco.getImgIds()) == FRAMES and len(coco.getAnnIds()) == 2      # empty frames are listed


# -- malformed files ----------------------------------------------------------------------

def points_rows(f=0, x=10.0, y=10.0):
    return {1: [(f, x, y, 0, 0, 1)]}


MALFORMED = [
    # (format, file name, content, words the one-line error must hold)
    ("cvat-video", "a.xml", lambda n: cvat_xml(n, points_rows()).replace(' frame="0"', ""),
     ["a.xml:", "missing the attribute 'frame'"]),
    ("cvat-video", "b.xml", lambda n: cvat_xml(n, points_rows(x=500.0)), ["b.xml:", "outside the 160x128 frame"]),
    ("cvat-video", "c.xml", lambda n: cvat_xml(n, points_rows(f=40)), ["c.xml:", "unknown frame 40"]),
    ("cvat-video", "d.xml", lambda n: cvat_xml(n, points_rows())[:-60], ["d.xml:", "truncated XML"]),
    ("cvat-video", "e.xml", lambda n: cvat_xml(n, points_rows(), size=(320, 240)), ["e.xml:", "320x240 differs"]),
    ("label-studio", "f.json", lambda n: json.dumps(ls_tasks([(1, 1, 10.0, 10.0)], n))[:-40],
     ["f.json:1:", "truncated JSON"]),
    ("label-studio", "g.json", lambda n: json.dumps(ls_tasks([(1, 1, 10.0, 10.0)], n)).replace('"x": ', '"q": '),
     ["g.json", "task 101 result 'r1_1'", "missing 'x'"]),
    ("label-studio", "h.json", lambda n: json.dumps(ls_tasks([(1, 1, 10.0, 10.0), (1, 2, 170.0, 5.0)], n)),
     ["h.json", "task 101 result 'r1_2'", "outside the 160x128 frame"]),
    ("label-studio", "i.json", lambda n: json.dumps(ls_tasks([(99, 1, 10.0, 10.0)], n)),
     ["i.json", "task 199", "unknown frame 99"]),
    ("csv", "j.csv", lambda n: "frame,id,x\n1,1,3\n", ["j.csv:1:", "lacks the column(s) y"]),
    ("csv", "k.csv", lambda n: "frame,id,x,y\n1,1,3,4\n2,1,3\n", ["k.csv:3:", "row has 3 values"]),
    ("csv", "l.csv", lambda n: "frame,id,x,y\n1,1,3,4\n1,1,5,6\n", ["l.csv:3:", "second click"]),
    # issue 34: labels never merged or coerced
    ("cvat-video", "m.xml", lambda n: two_tracks_one_id(n), ["m.xml:", 'a second <track id="1">']),
    ("cvat-video", "n.xml", lambda n: cvat_xml(n, {10 ** 30: [(0, 10.0, 10.0, 0, 0, 1)]}),
     ["n.xml:", "id 1000000000000000000000000000000 is not an integer"]),
    ("label-studio", "o.json", lambda n: ls_edit(n, lambda r: r["value"].update(x=True)),
     ["o.json", "task 101 result 'r1_1'", "value 'x' True is not a finite number"]),
    ("label-studio", "p.json", lambda n: ls_edit(n, lambda r: r["value"].update(number=3.7), kind="number"),
     ["p.json", "per-region track id 3.7 is not an integer"]),
    ("label-studio", "q.json", lambda n: ls_edit(n, lambda r: r["value"].update(keypointlabels="person")),
     ["q.json", "keypointlabels 'person' is not a list"]),
    ("label-studio", "r.json", lambda n: ls_edit(n, lambda r: r.update(original_width=True)),
     ["r.json", "original_width True is not an integer"]),
    ("label-studio", "s.json", lambda n: json.dumps(ls_tasks([(1, 1, 10.0, 10.0)], n)).replace(
        '"annotations": [', '"annotations": [7, '), ["s.json", "'annotations' is not a list of objects"]),
    ("csv", "t.csv", lambda n: "frame,id,x,y,label\n1,1,3,4,person\n2,1,5,6,car\n",
     ["t.csv:3:", "track 1 is 'car' here but 'person'"]),
]


def two_tracks_one_id(name):
    """Two CVAT tracks both numbered 1 (another class on frames of their own)."""
    xml = cvat_xml(name, {1: [(0, 10.0, 10.0, 0, 0, 1)], 2: [(1, 20.0, 20.0, 0, 0, 1)]})
    return xml.replace('<track id="2" label="person"', '<track id="1" label="car"')


def ls_edit(name, change, kind="keypointlabels"):
    """A one-click Label Studio export with ``change(result)`` applied to its ``kind`` result."""
    tasks = ls_tasks([(1, 1, 10.0, 10.0)], name)
    for r in tasks[0]["annotations"][0]["result"]:
        if r["type"] == kind:
            change(r)
    return json.dumps(tasks)


@pytest.mark.parametrize("fmt,fname,content,words", MALFORMED, ids=[m[1] for m in MALFORMED])
def test_malformed_files_give_one_line_errors(world, tmp_path, capsys, fmt, fname, content, words):
    path = tmp_path / fname
    path.write_text(content(world["name"]))
    rc = main(["import", "--from", fmt, str(path), "--data", str(world["root"] / "data"),
               "--out", str(tmp_path / "p"), "--sequence", world["name"]])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err


def test_unknown_sequence_is_an_error(world, tmp_path):
    from pstrack.formats.importing import import_points

    path = tmp_path / "x.xml"
    path.write_text(cvat_xml("some task", points_rows()))
    with pytest.raises(PstrackError, match="cannot tell which sequence"):
        import_points("cvat-video", [path], world["root"] / "data", tmp_path / "p")


def test_classes_are_found_up_the_chain_of_configs(tmp_path):
    from pstrack.formats.boxes import _find_classes
    from pstrack.formats.clicks import write_classes

    imported, propagated, pseudo = tmp_path / "imported", tmp_path / "propagated", tmp_path / "pseudo"
    write_classes(imported, {"s": {3: "car"}})
    for folder, parent in ((propagated, imported), (pseudo, propagated)):
        folder.mkdir()
        (folder / "config.yaml").write_text(f"points: {parent}\n")
    assert _find_classes(pseudo, None) == {"s": {3: "car"}}
    (imported / "classes.json").unlink()
    assert _find_classes(pseudo, None) == {}
