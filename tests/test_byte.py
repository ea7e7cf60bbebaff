"""BYTE association on hand-made detections: occlusions, the low-score pass, the lost
buffer, ids, crossings, duplicates, embeddings; and the thresholded assignment."""

import numpy as np
import pytest

from pstrack.errors import PstrackError
from pstrack.track import ByteTracker, Detections, Tracker, Tracks
from pstrack.track.matching import linear_assignment

W, H = 40.0, 100.0


def box(cx, cy, w=W, h=H):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def dets(*objects):
    """``dets((cx, cy, score), ...)`` -> Detections of W x H boxes."""
    if not objects:
        return Detections.empty()
    return Detections([box(cx, cy) for cx, cy, _ in objects], [s for _, _, s in objects])


def run(tracker, frames):
    """Feed a list of Detections; return the per-frame Tracks."""
    return [tracker.update(d) for d in frames]


def ids_at(out, k):
    """Ids output at 1-based frame k."""
    return set(out[k - 1].ids.tolist())


def test_interface_and_output_types():
    tracker = ByteTracker()
    assert isinstance(tracker, Tracker)
    out = tracker.update(dets((100, 200, 0.9)))
    assert isinstance(out, Tracks)
    assert out.xyxy.dtype == np.float32 and out.xyxy.shape == (1, 4)
    assert out.ids.dtype == np.int64 and out.ids.tolist() == [1]
    assert out.scores.dtype == np.float32 and out.scores[0] == pytest.approx(0.9)
    np.testing.assert_allclose(out.xyxy[0], box(100, 200), atol=1e-3)


def test_first_frame_tracks_confirmed_at_once_later_ones_on_second_hit():
    frames = [dets((100, 200, 0.9))] * 4 + [dets((100, 200, 0.9), (500, 200, 0.9))] * 3
    out = run(ByteTracker(), frames)
    assert ids_at(out, 1) == {1}
    assert ids_at(out, 5) == {1}            # the new object is not confirmed yet
    assert ids_at(out, 6) == {1, 2}
    assert ids_at(out, 7) == {1, 2}


def test_id_kept_through_short_occlusion():
    # moves right 5 px/frame; missing frames 21-25, back on its predicted path at 26
    frames = [dets((100 + 5 * k, 200, 0.9)) if not 21 <= k <= 25 else dets() for k in range(1, 41)]
    out = run(ByteTracker(), frames)
    for k in range(1, 41):
        assert ids_at(out, k) == (set() if 21 <= k <= 25 else {1}), k


def test_low_score_box_rescued_by_second_pass():
    frames = [dets((100 + 4 * k, 200, 0.3 if k == 10 else 0.9)) for k in range(1, 21)]
    out = run(ByteTracker(), frames)
    assert all(ids_at(out, k) == {1} for k in range(1, 21))
    assert out[9].scores[0] == pytest.approx(0.3)
    # without the second pass (nothing is "low") the track is lost in frame 10
    no_second = run(ByteTracker(high_score_threshold=0.5, low_score_threshold=0.5), frames)
    assert ids_at(no_second, 10) == set()
    assert ids_at(no_second, 11) == {1}


def test_low_and_medium_scores_do_not_start_tracks():
    # 0.3 is a low box; 0.55 is high (>= 0.5) but below new_track_threshold 0.6
    out = run(ByteTracker(), [dets((100, 200, 0.3), (400, 200, 0.55))] * 5)
    assert all(len(o) == 0 for o in out)
    # ... yet a 0.55 box continues an existing track through the first pass
    frames = [dets((100, 200, 0.9))] * 3 + [dets((100, 200, 0.55))] * 3
    out = run(ByteTracker(), frames)
    assert all(ids_at(out, k) == {1} for k in range(1, 7))


@pytest.mark.parametrize("frame_rate, buffer, kept_gap", [(30.0, 10, 10), (15.0, 10, 5)])
def test_track_dropped_after_buffer(frame_rate, buffer, kept_gap):
    """A lost track survives ``int(buffer * frame_rate / 30)`` missing frames, no more."""
    def sequence(gap):
        return [dets((300, 200, 0.9))] * 10 + [dets()] * gap + [dets((300, 200, 0.9))] * 3

    out = run(ByteTracker(lost_track_buffer=buffer, frame_rate=frame_rate), sequence(kept_gap))
    assert ids_at(out, 10 + kept_gap + 1) == {1}
    out = run(ByteTracker(lost_track_buffer=buffer, frame_rate=frame_rate), sequence(kept_gap + 1))
    back = 10 + kept_gap + 2
    assert ids_at(out, back) == set()          # a new track, unconfirmed on its first frame
    assert ids_at(out, back + 1) == {2}
    assert ids_at(out, back + 2) == {2}


def test_no_id_reused_and_ids_contiguous():
    tracker = ByteTracker(lost_track_buffer=3)
    frames = []
    for k in range(1, 61):
        objs = []
        obj = (k - 1) // 10                    # object `obj` lives 8 of every 10 frames
        if (k - 1) % 10 < 8:
            objs.append((100 + 150 * obj, 200, 0.9))
        if k % 7 == 0:                          # one-frame false positives, never confirmed
            objs.append((900, 600, 0.8))
        if k >= 45:                             # the first object's place again, long after
            objs.append((100, 200, 0.9))
        frames.append(dets(*objs))
    out = run(tracker, frames)
    first_frame = {}
    for k, o in enumerate(out, start=1):
        assert len(set(o.ids.tolist())) == len(o)       # unique within a frame
        for i in o.ids.tolist():
            first_frame.setdefault(i, k)
    seen = sorted(first_frame)
    assert seen == list(range(1, len(seen) + 1))        # 1, 2, 3, ... no gaps
    # each id appears in one contiguous block of frames: never handed to a later object
    for i in seen:
        frames_with = [k for k, o in enumerate(out, start=1) if i in o.ids]
        assert frames_with == list(range(frames_with[0], frames_with[-1] + 1))
    assert len(seen) == 7                   # six sequential objects + the returning one
    # ids increase with first appearance
    assert [first_frame[i] for i in seen] == sorted(first_frame[i] for i in seen)


def _crossing(occlude):
    frames = []
    for k in range(1, 51):
        a = (100 + 6 * k, 200, 0.9)             # rightwards
        b = (400 - 6 * k, 230, 0.8)             # leftwards, 30 px lower (IoU <= 0.54)
        hidden = occlude and 24 <= k <= 27      # b behind a around the crossing (k = 25)
        frames.append(dets(a) if hidden else dets(a, b))
    return frames


@pytest.mark.parametrize("occlude", [False, True])
def test_crossing_objects_keep_ids(occlude):
    out = run(ByteTracker(), _crossing(occlude))
    for k, o in enumerate(out, start=1):
        by_id = {int(i): b for i, b in zip(o.ids, o.xyxy)}
        assert set(by_id) == ({1} if occlude and 24 <= k <= 27 else {1, 2}), k
        cx1 = (by_id[1][0] + by_id[1][2]) / 2
        assert cx1 == pytest.approx(100 + 6 * k, abs=2.0)          # id 1 stays on a
        if 2 in by_id:
            assert (by_id[2][0] + by_id[2][2]) / 2 == pytest.approx(400 - 6 * k, abs=2.0)


def test_reset_restarts_ids():
    frames = _crossing(False)[:10]
    tracker = ByteTracker()
    first = run(tracker, frames)
    run(tracker, [dets((700, 500, 0.9))] * 3)           # more ids handed out
    tracker.reset()
    assert len(tracker) == 0 and tracker.frame == 0
    again = run(tracker, frames)
    for a, b in zip(first, again):
        assert a.ids.tolist() == b.ids.tolist()
        np.testing.assert_array_equal(a.xyxy, b.xyxy)
    assert ids_at(again, 1) == {1, 2}


def test_empty_detections():
    tracker = ByteTracker()
    out = tracker.update(Detections.empty())
    assert out.xyxy.shape == (0, 4) and out.ids.shape == (0,) and out.scores.shape == (0,)
    out = tracker.update(Detections(np.zeros((0, 4)), np.zeros(0)))
    assert len(out) == 0
    # an object appearing after empty frames needs its second hit (frame 3 is not frame 1)
    out = run(tracker, [dets((100, 200, 0.9))] * 2 + [Detections.empty()] + [dets((100, 200, 0.9))])
    assert [o.ids.tolist() for o in out] == [[], [1], [], [1]]


def test_small_boxes_tracked_but_not_output():
    tiny = Detections([[10, 10, 12, 14]] * 1, [0.9])       # area 8 <= min_box_area 10
    tracker = ByteTracker()
    assert len(tracker.update(tiny)) == 0
    assert len(tracker) == 1
    assert len(ByteTracker(min_box_area=0).update(tiny)) == 1


def test_duplicate_lost_track_removed():
    """A lost track whose prediction runs onto an older tracked one is a duplicate: it is
    dropped, so its object coming back later gets a new id."""
    def frames():
        for k in range(1, 46):
            objs = [(250, 200, 0.9)]                          # b: static, tracked throughout
            if k <= 20 or k >= 40:
                objs.insert(0, (100 + 5 * (k - 1), 200, 0.9))  # a: passes over b's place
            yield dets(*objs)

    out = run(ByteTracker(), list(frames()))
    assert ids_at(out, 20) == {1, 2}
    assert ids_at(out, 42) == {2, 3}           # a came back under a new id
    kept = run(ByteTracker(duplicate_iou=1.0), list(frames()))   # IoU is never above 1
    assert ids_at(kept, 42) == {1, 2}          # a re-found


def test_embeddings_refind_lost_track_away_from_its_prediction():
    rng = np.random.default_rng(0)
    e_a, e_b = rng.normal(size=(2, 16)).astype(np.float32)

    def frames():
        for k in range(1, 26):
            boxes, scores, emb = [box(700, 300)], [0.9], [e_b + 0.05 * rng.normal(size=16)]
            if k <= 10 or k >= 16:                         # a jumps from x 100 to x 400
                boxes.append(box(100 if k <= 10 else 400, 200))
                scores.append(0.9)
                emb.append(e_a + 0.05 * rng.normal(size=16))
            yield Detections(boxes, scores, np.array(emb))

    out = run(ByteTracker(embedding_weight=0.5), list(frames()))
    assert ids_at(out, 10) == {1, 2}
    assert ids_at(out, 16) == {1, 2}                       # re-found by appearance
    assert ids_at(out, 25) == {1, 2}
    motion_only = run(ByteTracker(), list(frames()))
    assert ids_at(motion_only, 17) == {1, 3}               # a new id without appearance


def test_embedding_weight_needs_embeddings():
    with pytest.raises(PstrackError, match="embeddings"):
        ByteTracker(embedding_weight=0.3).update(dets((100, 200, 0.9)))
    # empty frames may come with (0, D) or (0,) embeddings
    tracker = ByteTracker(embedding_weight=0.3)
    e = np.ones((1, 8), np.float32)
    frames = [Detections(np.zeros((0, 4)), np.zeros(0), np.zeros(0)), Detections.empty(8),
              Detections([box(100, 200)], [0.9], e), Detections.empty(8),
              Detections([box(100, 200)], [0.9], e), Detections([box(100, 200)], [0.9], e)]
    # frame 3 starts a track that frame 4 does not confirm; frame 5 starts another
    assert [o.ids.tolist() for o in run(tracker, frames)] == [[], [], [], [], [], [1]]
    with pytest.raises(PstrackError, match="size changed"):
        tracker.update(Detections([box(100, 200)], [0.9], np.ones((1, 4))))


def test_bad_input_raises():
    with pytest.raises(PstrackError):
        Detections(np.zeros((3, 5)), np.zeros(3))
    with pytest.raises(PstrackError):
        Detections(np.zeros((3, 4)), np.zeros(2))
    with pytest.raises(PstrackError):
        Detections([[0, 0, np.nan, 1]], [0.5])
    with pytest.raises(PstrackError):
        Detections(np.zeros((2, 4)), np.zeros(2), np.zeros((3, 8)))
    with pytest.raises(PstrackError):
        ByteTracker(low_score_threshold=0.7, high_score_threshold=0.5)


def test_linear_assignment_same_optimum_as_lapjv():
    lap = pytest.importorskip("lap")
    rng = np.random.default_rng(1)
    for trial in range(30):
        n, m = rng.integers(1, 9, size=2)
        cost = rng.uniform(0, 1.2, (n, m))
        rows, cols, free_r, free_c = linear_assignment(cost, 0.8)
        _, x, _ = lap.lapjv(cost, extend_cost=True, cost_limit=0.8)
        ref = sorted((i, int(j)) for i, j in enumerate(x) if j >= 0)
        assert sorted(zip(rows.tolist(), cols.tolist())) == ref
        assert np.all(cost[rows, cols] < 0.8)
        assert sorted(free_r.tolist() + rows.tolist()) == list(range(n))
        assert sorted(free_c.tolist() + cols.tolist()) == list(range(m))
    r, c, fr, fc = linear_assignment(np.zeros((0, 3)), 0.8)
    assert len(r) == 0 and fc.tolist() == [0, 1, 2]


def test_pairs_above_iou_equals_brute_force():
    from pstrack.boxes import iou_matrix
    from pstrack.track.matching import pairs_above_iou

    rng = np.random.default_rng(2)
    for trial in range(40):
        n, m = rng.integers(0, 10, size=2)
        a = rng.uniform(0, 100, (n, 4))
        a[:, 2:] = a[:, :2] + rng.uniform(1, 40, (n, 2))
        k = min(n, m)                        # near-copies of a, so that some pairs qualify
        b = np.concatenate([a[:k] + rng.normal(0, 1.5, (k, 4)), rng.uniform(0, 100, (m - k, 4))])
        b[:, 2:] = np.maximum(b[:, 2:], b[:, :2] + 1)
        for t in (0.0, 0.5, 0.85):
            p, q = pairs_above_iou(a, b, t)
            ref = np.argwhere(iou_matrix(a, b) > t) if n and m else np.zeros((0, 2), int)
            assert sorted(zip(p.tolist(), q.tolist())) == sorted(map(tuple, ref.tolist()))
    assert len(pairs_above_iou(np.array([[0, 0, 10, 10.0]]), np.array([[0, 0, 10, 10.0]]), 1.0)[0]) == 0


def test_same_ids_frame_by_frame_as_roboflow_trackers_bytetrack():
    """On a clean stream (confident boxes, well apart, one gap and one late arrival) our BYTE
    and roboflow ``trackers``' ByteTrackTracker with matched settings link the same boxes.

    Documented difference: ours confirms the tracks of the first frame at once (as the
    original ByteTrack does); theirs waits for a second hit (``minimum_consecutive_frames=2``)
    everywhere, so frame 1 is compared only for ours, and theirs' ids are mapped onto ours."""
    trackers = pytest.importorskip("trackers")
    sv = pytest.importorskip("supervision")
    rng = np.random.default_rng(0)
    starts = {1: (100, 200), 2: (400, 220), 3: (700, 180)}
    frames = []
    for k in range(1, 41):
        objs = []
        for i, (x, y) in starts.items():
            if i == 2 and 15 <= k <= 17:          # missed for three frames
                continue
            objs.append(box(x + 3 * k + rng.normal(0, 0.5), y + 0.5 * k))
        if k >= 10:                               # a late arrival
            objs.append(box(1000 - 2 * k, 400))
        frames.append(np.array(objs, np.float32))
    ours = ByteTracker(high_score_threshold=0.5, new_track_threshold=0.6, lost_track_buffer=30,
                       frame_rate=30.0)
    theirs = trackers.ByteTrackTracker(lost_track_buffer=30, frame_rate=30.0, track_activation_threshold=0.6,
                                       minimum_consecutive_frames=2, minimum_iou_threshold=0.2,
                                       high_conf_det_threshold=0.5)
    mapping: dict[int, int] = {}
    compared = 0
    for k, b in enumerate(frames, start=1):
        scores = np.full(len(b), 0.9, np.float32)
        a = ours.update(Detections(b, scores))
        t = theirs.update(sv.Detections(xyxy=b, confidence=scores, class_id=np.zeros(len(b), int)))
        if k == 1:
            assert len(a) == 3
            continue
        theirs_by_box = {tuple(np.round(xy, 1)): int(i) for xy, i in zip(t.xyxy, t.tracker_id) if i >= 0}
        for xy, i in zip(a.xyxy, a.ids):
            # our box is the Kalman estimate; find the detection it tracks by IoU
            j = int(np.argmax([_iou(xy, d) for d in b]))
            key = tuple(np.round(b[j], 1))
            if key not in theirs_by_box:          # theirs not confirmed yet (second hit rule)
                continue
            assert mapping.setdefault(int(i), theirs_by_box[key]) == theirs_by_box[key], (k, int(i))
            compared += 1
    assert compared > 100 and len(set(mapping.values())) == len(mapping) == 4


def _iou(a, b) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)
