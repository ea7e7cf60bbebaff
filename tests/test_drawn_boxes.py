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


class BiasedMasks(Segmenter):
    """Masks centred on the click, 40 % wider and 25 % shorter than the person, whose
    true height grows by 1 px per frame from 60 px (width 0.4 of it)."""

    name = "biased"

    def segment(self, image, prompts):
        k = int(image[0, 0, 0])
        h = 60.0 + k
        out = []
        for p in prompts:
            x, y = p.point
            hw, hh = 0.4 * h * 1.4 / 2, h * 0.75 / 2
            out.append(SegResult(np.array([x - hw, y - hh, x + hw, y + hh], np.float32), 0.9))
        return out


def frames_by_number(k):
    img = np.zeros((H, W, 3), np.uint8)
    img[0, 0, 0] = k
    return img


def true_box(k, x):
    h = 60.0 + k
    return np.array([x - 0.2 * h, 100 - h / 2, x + 0.2 * h, 100 + h / 2])


def walk(n=30):
    """Two people clicked on every frame at their centres (pixels); ids 1 and 2."""
    rows = [(k, i, 40 + 3 * k + 100 * (i - 1), 100.0) for k in range(1, n + 1) for i in (1, 2)]
    r = np.array(rows, float)
    return PointTable.make(r[:, 0], r[:, 1], r[:, 2:])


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


def test_a_drawn_box_is_written_on_its_frame_with_score_one_and_its_size_carries():
    pts = walk()
    cfg = TFPConfig(width_scale=1.0, size_window=2)     # a short median: the masks' growth shows
    plain = TFP(BiasedMasks(), cfg).run(frames_by_number, pts, W, H)
    k0 = 5
    drawn = DrawnBoxes.make([k0], [1], [np.r_[true_box(k0, 40 + 3 * k0)[:2], 0.4 * (60 + k0), 60 + k0]])
    tab = DrawnBoxTFP(BiasedMasks(), cfg, drawn=drawn).run(frames_by_number, pts, W, H)
    r0 = np.flatnonzero((tab.frame == k0) & (tab.id == 1))[0]
    np.testing.assert_allclose(tab.xywh[r0], drawn.xywh[0], atol=1e-4)
    assert tab.score[r0] == 1.0 and tab.s_seg[r0] == 1.0 and tab.iou_prior[r0] == 1.0
    one = tab.id == 1
    truth = np.stack([true_box(k, x) for k, x in zip(tab.frame[one], pts.sorted().xy[pts.sorted().id == 1, 0])])
    iou_drawn = iou_pairs(tab.xyxy[one], truth.astype(np.float32))
    iou_plain = iou_pairs(plain.xyxy[plain.id == 1], truth.astype(np.float32))
    # the masks' bias, measured against the one drawn box, is removed on every frame;
    # their growth between frames is kept
    assert iou_drawn.min() > 0.95
    assert iou_plain.mean() < 0.85
    # the other person (no drawn box) is labelled exactly as without drawn boxes
    np.testing.assert_array_equal(tab.xywh[tab.id == 2], plain.xywh[plain.id == 2])
    np.testing.assert_array_equal(tab.score[tab.id == 2], plain.score[plain.id == 2])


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
