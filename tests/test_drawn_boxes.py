"""Drawn boxes beside clicks: the file format, TFP taking a drawn box as a measurement, and
``pstrack pseudo`` unchanged (byte for byte) without drawn boxes."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.boxes import iou_pairs
from pstrack.errors import PstrackError
from pstrack.labels.drawn_boxes import DrawnBoxes, drawn_boxes_path, read_drawn_boxes, write_drawn_boxes
from pstrack.labels.points import PointTable
from pstrack.pseudo.drawn_boxes import DrawnBoxTFP, with_box_points
from pstrack.pseudo.segmenters.base import Segmenter, SegResult
from pstrack.pseudo.tfp import TFP, TFPConfig

W, H = 300, 200


def true_height(k):
    """The person's height (pixels) on frame ``k``: it grows faster and faster."""
    return 60.0 + 0.08 * (k - 1) ** 2


class BiasedMasks(Segmenter):
    """Masks centred on the click, 40 % wider and 25 % shorter than the person
    (:func:`true_height`, width 0.4 of it); ``junk``: sizes at random instead."""

    name = "biased"

    def __init__(self, junk: bool = False):
        self.junk = junk

    def segment(self, image, prompts):
        k = int(image[0, 0, 0])
        rng = np.random.default_rng(k)
        out = []
        for p in prompts:
            h = rng.uniform(30, 150) if self.junk else true_height(k)
            x, y = p.point
            hw, hh = 0.4 * h * 1.4 / 2, h * 0.75 / 2
            out.append(SegResult(np.array([x - hw, y - hh, x + hw, y + hh], np.float32), 0.9))
        return out


def frames_by_number(k):
    img = np.zeros((H, W, 3), np.uint8)
    img[0, 0, 0] = k
    return img


def true_box(k, x):
    h = true_height(k)
    return np.array([x - 0.2 * h, 100 - h / 2, x + 0.2 * h, 100 + h / 2])


def walk(n=30):
    """Two people clicked on every frame at their centres (pixels); ids 1 and 2."""
    rows = [(k, i, 40 + 3 * k + 100 * (i - 1), 100.0) for k in range(1, n + 1) for i in (1, 2)]
    r = np.array(rows, float)
    return PointTable.make(r[:, 0], r[:, 1], r[:, 2:])


def drawn_of(frames):
    return DrawnBoxes.make(frames, [1] * len(frames),
                           [np.r_[true_box(k, 40 + 3 * k)[:2], 0.4 * true_height(k), true_height(k)] for k in frames])


def test_file_round_trip_and_bad_lines(tmp_path):
    path = tmp_path / "drawn" / "seq.txt"
    path.parent.mkdir()
    path.write_text("3,7,10.5,20,30,60\n1,7,12,22,28,58\n")          # written by hand
    b = read_drawn_boxes(path, W, H)
    assert b.frame.tolist() == [3, 1] and b.id.tolist() == [7, 7]
    np.testing.assert_allclose(b.xyxy[0], [10.5, 20, 40.5, 80])
    write_drawn_boxes(tmp_path / "again.txt", b)
    assert (tmp_path / "again.txt").read_text() == "1,7,12.00,22.00,28.00,58.00\n3,7,10.50,20.00,30.00,60.00\n"
    assert drawn_boxes_path(tmp_path, "seq") == path
    for text, words in [("1,7,10,20,0,60\n", "width and height"), ("0,7,10,20,5,6\n", "integer >= 1"),
                        ("1,7,10,20,5,6\n1,7,11,20,5,6\n", "duplicate drawn box"),
                        ("1,7,400,20,5,6\n", "outside the 300x200 image"), ("1,7,10,20,5\n", "at least 6")]:
        path.write_text(text)
        with pytest.raises(PstrackError, match=words) as e:
            read_drawn_boxes(path, W, H)
        assert "seq.txt" in str(e.value) and ":" in str(e.value)


def test_a_drawn_box_is_written_on_its_frame_with_score_one_and_the_masks_fill_between():
    pts = walk()
    cfg = TFPConfig(width_scale=1.0, size_window=2)     # a short median: the masks' growth shows
    plain = TFP(BiasedMasks(), cfg).run(frames_by_number, pts, W, H)
    drawn = drawn_of([1, 10, 30])
    tfp = DrawnBoxTFP(BiasedMasks(), cfg, drawn=drawn)
    tab = tfp.run(frames_by_number, pts, W, H)
    for k, b in zip(drawn.frame, drawn.xywh):
        r = np.flatnonzero((tab.frame == k) & (tab.id == 1))[0]
        np.testing.assert_allclose(tab.xywh[r], b, atol=1e-3)
        assert tab.score[r] == 1.0 and tab.s_seg[r] == 1.0 and tab.iou_prior[r] == 1.0
    one = tab.id == 1
    truth = np.stack([true_box(k, 40 + 3 * k) for k in tab.frame[one]]).astype(np.float32)
    # the masks predict the middle drawn box from the outer two better than interpolation:
    # their bias, measured against the drawn boxes, is removed and their growth kept
    assert tfp.size_from_masks, tfp.size_why
    assert iou_pairs(tab.xyxy[one], truth).min() > 0.95
    assert iou_pairs(plain.xyxy[plain.id == 1], truth).mean() < 0.85
    interp = np.interp(tab.frame[one], drawn.frame, drawn.xywh[:, 3])
    assert np.abs(tab.xywh[one, 3] - interp).max() > 5          # not the interpolation's sizes
    # the other person (no drawn box) is labelled exactly as without drawn boxes
    np.testing.assert_array_equal(tab.xywh[tab.id == 2], plain.xywh[plain.id == 2])
    np.testing.assert_array_equal(tab.score[tab.id == 2], plain.score[plain.id == 2])


def test_masks_that_do_not_predict_the_drawn_boxes_leave_cvats_interpolation():
    pts = walk()
    drawn = drawn_of([1, 10, 30])
    tfp = DrawnBoxTFP(BiasedMasks(junk=True), TFPConfig(width_scale=1.0, size_window=2), drawn=drawn)
    tab = tfp.run(frames_by_number, pts, W, H)
    assert not tfp.size_from_masks, tfp.size_why
    one = tab.id == 1
    for col in (2, 3):
        np.testing.assert_allclose(tab.xywh[one, col], np.interp(tab.frame[one], drawn.frame, drawn.xywh[:, col]),
                                   atol=1e-3)
    # a size drawn once carries through the track
    tfp = DrawnBoxTFP(BiasedMasks(junk=True), TFPConfig(width_scale=1.0), drawn=drawn_of([5]))
    tab = tfp.run(frames_by_number, pts, W, H)
    np.testing.assert_allclose(tab.xywh[tab.id == 1, 3], true_height(5), atol=1e-3)


def test_a_drawn_box_without_a_click_adds_a_point_at_its_centre():
    pts = walk(10)
    drawn = DrawnBoxes.make([12], [2], [[200, 60, 30, 80]])
    more = with_box_points(pts, drawn)
    assert len(more) == len(pts) + 1
    np.testing.assert_allclose(more.xy[-1], [215, 100])
    assert with_box_points(pts, DrawnBoxes.make([3], [2], [[1, 1, 5, 5]])) is pts


def test_drawn_boxes_need_the_offline_prior():
    with pytest.raises(PstrackError, match="offline mode"):
        DrawnBoxTFP(BiasedMasks(), TFPConfig(mode="causal"), drawn=DrawnBoxes.make([1], [1], [[1, 1, 5, 5]]))


def test_pseudo_without_drawn_boxes_takes_todays_path_and_with_them_reruns(tmp_path, monkeypatch):
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.fingerprint import read_record
    from pstrack.labels.points import synthesize_points, write_points
    from pstrack.pseudo import labelling
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label, record_path

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=8, num_objects=2, seed=5, width=160, height=128)
    seq = find_sequences(tmp_path / "data")[0]
    pts = synthesize_points(read_gt(seq), seq.width, seq.height)
    write_points(tmp_path / "points" / f"{seq.name}.txt", pts)
    cfg = PseudoConfig(data=str(tmp_path / "data"), points=str(tmp_path / "points"), out=str(tmp_path / "out"),
                       segmenter="grabcut")

    def refuse(*a, **k):
        raise AssertionError("DrawnBoxTFP used without drawn boxes")

    with monkeypatch.context() as m:
        m.setattr(labelling, "DrawnBoxTFP", refuse)
        out = pseudo_label(cfg, progress=False)[seq.name]
    # the record of a run without drawn boxes is today's (earlier runs stay valid)
    assert sorted(read_record(record_path(cfg.out, seq.name))["inputs"]) == [
        f"frames of {seq.name}", f"points file {seq.name}.txt"]
    before = out.read_bytes()
    # a drawn box: the record differs, the rerun is refused; with overwrite the drawn frame
    # holds the drawn box with scores 1
    tid, k = int(pts.id[0]), int(pts.frame[0])
    write_drawn_boxes(drawn_boxes_path(tmp_path / "points", seq.name), DrawnBoxes.make([k], [tid], [[20, 30, 16, 40]]))
    with pytest.raises(PstrackError, match="drawn boxes"):
        pseudo_label(cfg, progress=False)
    out = pseudo_label(cfg, progress=False, overwrite=True)[seq.name]
    line = [ln for ln in out.read_text().splitlines() if ln.startswith(f"{k},{tid},")][0]
    assert line == f"{k},{tid},20.00,30.00,16.00,40.00,1.0000,1.0000,1.0000"
    assert out.read_bytes() != before


# -- CVAT: box tracks and point tracks of one object become one identity -----------------

CVAT_MIXED = """<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta><task><name>{name}</name><size>8</size><mode>interpolation</mode>
    <original_size><width>160</width><height>128</height></original_size></task></meta>
  <track id="3" label="person" group_id="1" source="manual">
    <points frame="0" outside="0" occluded="0" keyframe="1" points="40.00,50.00" z_order="0"/>
    <points frame="2" outside="0" occluded="0" keyframe="0" points="44.00,50.00" z_order="0"/>
    <points frame="4" outside="0" occluded="0" keyframe="1" points="48.00,50.00" z_order="0"/>
    <points frame="5" outside="1" occluded="0" keyframe="1" points="48.00,50.00" z_order="0"/>
  </track>
  <track id="5" label="person" group_id="1" source="manual">
    <box frame="0" outside="0" occluded="0" keyframe="1" xtl="30.00" ytl="20.00" xbr="50.00" ybr="80.00" z_order="0"/>
    <box frame="2" outside="0" occluded="0" keyframe="0" xtl="34.00" ytl="20.00" xbr="54.00" ybr="80.00" z_order="0"/>
    <box frame="6" outside="0" occluded="0" keyframe="1" xtl="42.00" ytl="22.00" xbr="62.00" ybr="84.00" z_order="0"/>
  </track>
  <track id="9" label="person" source="manual">
    <points frame="1" outside="0" occluded="0" keyframe="1" points="120.00,60.00" z_order="0">
      <attribute name="track_id">77</attribute></points>
  </track>
  <track id="8" label="person" source="manual">
    <box frame="3" outside="0" occluded="0" keyframe="1" xtl="110.00" ytl="30.00" xbr="126.00" ybr="90.00" z_order="0">
      <attribute name="track_id">77</attribute></box>
  </track>
  <track id="11" label="car" group_id="1" source="manual">
    <box frame="7" outside="0" occluded="0" keyframe="1" xtl="0.00" ytl="100.00" xbr="30.00" ybr="120.00" z_order="0"/>
  </track>
</annotations>
"""


@pytest.fixture()
def synth(tmp_path):
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=8, num_objects=2, seed=5, width=160, height=128)
    return tmp_path, find_sequences(tmp_path / "data")[0]


def test_cvat_box_and_point_tracks_of_one_object_import_as_one_identity(synth):
    from pstrack.cli import main
    from pstrack.labels.points import read_points

    root, seq = synth
    (root / "task.xml").write_text(CVAT_MIXED.format(name=seq.name))
    assert main(["import", "--from", "cvat-video", str(root / "task.xml"), "--data", str(root / "data"),
                 "--out", str(root / "points")]) == 0
    pts = read_points(root / "points" / f"{seq.name}.txt")
    got = {(int(f), int(i)): (round(float(x), 2), round(float(y), 2), float(c))
           for f, i, (x, y), c in zip(pts.frame, pts.id, pts.xy, pts.conf)}
    # group 1 (label person): the click wins on frame 1, the interpolated click on frame 3,
    # the drawn box's centre on frame 7; track_id 77 joins tracks 9 and 8 as object 8; the car
    # (another label) stays alone
    assert sorted(got) == [(1, 3), (2, 8), (3, 3), (4, 8), (5, 3), (7, 3), (8, 11)]
    assert got[(1, 3)] == (40.0, 50.0, 1.0) and got[(7, 3)] == (52.0, 53.0, 1.0) and got[(4, 8)] == (118.0, 60.0, 1.0)
    assert got[(3, 3)][:2] == (44.0, 50.0) and got[(3, 3)][2] < 1
    assert (root / "points" / "drawn" / f"{seq.name}.txt").read_text() == (
        "1,3,30.00,20.00,20.00,60.00\n4,8,110.00,30.00,16.00,60.00\n7,3,42.00,22.00,20.00,62.00\n"
        "8,11,0.00,100.00,30.00,20.00\n")
    assert json_classes(root / "points")[seq.name] == {"3": "person", "8": "person", "11": "car"}


def json_classes(points):
    import json

    return json.loads((points / "classes.json").read_text())


def test_cvat_two_point_tracks_of_one_group_are_refused(synth):
    from pstrack.formats.importing import import_points

    root, seq = synth
    xml = CVAT_MIXED.format(name=seq.name).replace('<track id="5" label="person" group_id="1" source="manual">\n'
                                                   '    <box frame="0"', '<track id="5" label="person" group_id="1">\n'
                                                   '    <points frame="0" points="1,1"')
    xml = xml.replace('<box frame="2" outside="0" occluded="0" keyframe="0" xtl="34.00" ytl="20.00" xbr="54.00" '
                      'ybr="80.00" z_order="0"/>\n    <box frame="6" outside="0" occluded="0" keyframe="1" xtl="42.00" '
                      'ytl="22.00" xbr="62.00" ybr="84.00" z_order="0"/>', "")
    (root / "bad.xml").write_text(xml.replace(' xtl="30.00" ytl="20.00" xbr="50.00" ybr="80.00" z_order="0"', ""))
    with pytest.raises(PstrackError, match="second points track") as e:
        import_points("cvat-video", [root / "bad.xml"], root / "data", root / "p")
    assert "bad.xml:" in str(e.value)


def test_drawn_boxes_round_trip_import_pseudo_export(synth):
    from dagshub_annotation_converter.converters.cvat import load_cvat_from_xml_file

    from pstrack.cli import main

    root, seq = synth
    (root / "task.xml").write_text(CVAT_MIXED.format(name=seq.name))
    assert main(["import", "--from", "cvat-video", str(root / "task.xml"), "--data", str(root / "data"),
                 "--out", str(root / "points")]) == 0
    assert main(["pseudo", "--data", str(root / "data"), "--points", str(root / "points"), "--out",
                 str(root / "pseudo"), "--segmenter", "grabcut", "--quiet"]) == 0
    assert main(["export", "--pseudo", str(root / "pseudo"), "--data", str(root / "data"), "--to", "cvat-video",
                 "--out", str(root / "cvat")]) == 0
    back = load_cvat_from_xml_file(root / "cvat" / f"{seq.name}.xml")     # an independent reader
    got = {}
    for track in back.tracks:
        for a in track.annotations:
            a = a.denormalized() if hasattr(a, "denormalized") else a
            got[(a.frame_number + 1, int(track.object_id))] = [a.left, a.top, a.width, a.height]
    for key, box in {(1, 3): [30, 20, 20, 60], (7, 3): [42, 22, 20, 62], (4, 8): [110, 30, 16, 60],
                     (8, 11): [0, 100, 30, 20]}.items():
        np.testing.assert_allclose(got[key], box, atol=0.01)


def test_keyframes_only_import_then_propagate_keeps_the_drawn_boxes(synth):
    from pstrack.cli import main
    from pstrack.labels.points import read_points

    root, seq = synth
    (root / "task.xml").write_text(CVAT_MIXED.format(name=seq.name))
    assert main(["import", "--from", "cvat-video", str(root / "task.xml"), "--data", str(root / "data"),
                 "--out", str(root / "keys"), "--keyframes-only"]) == 0
    keys = read_points(root / "keys" / f"{seq.name}.txt")
    assert (3, 3) not in set(zip(keys.frame.tolist(), keys.id.tolist()))      # CVAT's interpolation dropped
    assert main(["propagate", "--data", str(root / "data"), "--points", str(root / "keys"),
                 "--out", str(root / "filled")]) == 0
    assert (root / "filled" / "drawn" / f"{seq.name}.txt").read_text() == (
        root / "keys" / "drawn" / f"{seq.name}.txt").read_text()
    filled = read_points(root / "filled" / f"{seq.name}.txt")
    assert {(2, 3), (3, 3), (6, 3)} <= set(zip(filled.frame.tolist(), filled.id.tolist()))


def test_label_studio_rectangles_and_keypoints_of_one_track_id_import_as_one_identity(synth):
    import json

    from pstrack.cli import main
    from pstrack.labels.points import read_points

    root, seq = synth

    def region(rid, kind, value, tid):
        return [{"id": rid, "type": kind, "from_name": "x", "to_name": "image", "original_width": 160,
                 "original_height": 128, "value": value},
                {"id": rid, "type": "number", "from_name": "track", "to_name": "image", "value": {"number": tid}}]

    tasks = []
    for k in (1, 2, 3):
        result = []
        if k != 2:                                      # keypoints of track 4 on frames 1 and 3
            result += region(f"k{k}", "keypointlabels", {"x": 25.0, "y": 50.0, "keypointlabels": ["person"]}, 4)
        if k in (1, 2):                                 # its drawn box on frames 1 and 2
            result += region(f"b{k}", "rectanglelabels", {"x": 20.0, "y": 25.0, "width": 10.0, "height": 50.0,
                                                          "rotation": 0, "rectanglelabels": ["person"]}, 4)
        tasks.append({"id": k, "data": {"image": f"/data/local-files/?d=mot/{seq.name}/img1/{k:06d}.jpg"},
                      "annotations": [{"id": k, "result": result}]})
    (root / "ls.json").write_text(json.dumps(tasks))
    assert main(["import", "--from", "label-studio", str(root / "ls.json"), "--data", str(root / "data"),
                 "--out", str(root / "points")]) == 0
    pts = read_points(root / "points" / f"{seq.name}.txt")
    assert [(int(f), int(i), round(float(x), 2), round(float(y), 2)) for f, i, (x, y) in
            zip(pts.frame, pts.id, pts.xy)] == [(1, 4, 40.0, 64.0), (2, 4, 40.0, 64.0), (3, 4, 40.0, 64.0)]
    assert (root / "points" / "drawn" / f"{seq.name}.txt").read_text() == (
        "1,4,32.00,32.00,16.00,64.00\n2,4,32.00,32.00,16.00,64.00\n")
    tasks[0]["annotations"][0]["result"][2]["value"]["rotation"] = 30
    (root / "bad.json").write_text(json.dumps(tasks))
    with pytest.raises(PstrackError, match="rotated rectangle"):
        from pstrack.formats.importing import import_points

        import_points("label-studio", [root / "bad.json"], root / "data", root / "p2")


def test_a_pipeline_run_notices_a_change_of_its_drawn_boxes(synth):
    from pstrack.data.groundtruth import read_gt
    from pstrack.labels.points import synthesize_points, write_points
    from pstrack.pipeline.config import PipelineConfig
    from pstrack.pipeline.rundata import RunData

    root, seq = synth
    write_points(root / "points" / f"{seq.name}.txt", synthesize_points(read_gt(seq), seq.width, seq.height))

    def digest():
        return RunData(PipelineConfig(work=str(root / "w"), data=str(root / "data"),
                                      points_dir=str(root / "points"))).data_digest()

    plain = digest()
    write_drawn_boxes(drawn_boxes_path(root / "points", seq.name), DrawnBoxes.make([1], [1], [[10, 10, 20, 40]]))
    boxed = digest()
    write_drawn_boxes(drawn_boxes_path(root / "points", seq.name), DrawnBoxes.make([1], [1], [[10, 10, 20, 41]]))
    assert len({plain, boxed, digest()}) == 3
