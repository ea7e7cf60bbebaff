"""pstrack annotate: the API through FastAPI's test client, and the store under it (issue 19)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="pstrack annotate needs the 'annotate' extra (pip install -e '.[test]')")
from fastapi.testclient import TestClient

from pstrack.annotate.app import Session, create_app
from pstrack.annotate.store import SequenceStore
from pstrack.data.synthetic import generate_dataset
from pstrack.errors import PstrackError, PstrackWarning
from pstrack.labels.points import PointTable, points_path, read_points, write_points
from pstrack.labels.propagate import propagate_dataset
from pstrack.motion.fill import propagated_confidence

SEQ = "synth-001"
N_FRAMES = 30      # enough frames for the median background of GrabCut's motion cue


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    """One synthetic sequence: 30 frames of 320x256, 3 figures."""
    root = tmp_path_factory.mktemp("annotate-data")
    generate_dataset(root, num_seqs=1, num_frames=N_FRAMES, num_objects=3, seed=3)
    return root


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


LOCAL = "http://127.0.0.1:8000"


def open_client(data, points, **kw):
    session = Session(data, points, **kw)
    return session, TestClient(create_app(session), base_url=LOCAL)


def post(c, path, client="tab-a", **body):
    return c.post(f"/api/seqs/{SEQ}/{path}", json={**body, "client": client})


def rows(points_dir) -> list[tuple]:
    """(frame, id, x, y, conf) of the points file, read with pstrack's own reader."""
    p = read_points(points_path(points_dir, SEQ), 320, 256)
    return [(int(f), int(i), round(float(x), 2), round(float(y), 2), round(float(c), 4))
            for f, i, (x, y), c in zip(p.frame, p.id, p.xy, p.conf)]


def gt_centres(data) -> dict[tuple[int, int], tuple[float, float]]:
    out = {}
    for line in (data / SEQ / "gt" / "gt.txt").read_text().splitlines():
        f, i, x, y, w, h = (float(v) for v in line.split(",")[:6])
        out[(int(f), int(i))] = (x + w / 2, y + h / 2)
    return out


# ----------------------------------------------------------------------------------------
def test_add_move_delete_undo(data, tmp_path):
    session, c = open_client(data, tmp_path / "pts", preview=False)
    try:
        assert post(c, "point", frame=1, id=1, x=100, y=50).status_code == 200
        assert rows(tmp_path / "pts") == [(1, 1, 100.0, 50.0, 1.0)]
        post(c, "point", frame=1, id=1, x=110, y=55)                    # move
        post(c, "point", frame=1, id=2, x=200, y=60)
        assert rows(tmp_path / "pts") == [(1, 1, 110.0, 55.0, 1.0), (1, 2, 200.0, 60.0, 1.0)]
        post(c, "delete", frame=1, id=2)
        assert rows(tmp_path / "pts") == [(1, 1, 110.0, 55.0, 1.0)]
        assert post(c, "undo").json()["undone"] is True                 # the delete
        assert (1, 2, 200.0, 60.0, 1.0) in rows(tmp_path / "pts")
        post(c, "undo")                                                  # adding id 2
        post(c, "undo")                                                  # the move
        assert rows(tmp_path / "pts") == [(1, 1, 100.0, 50.0, 1.0)]
        post(c, "undo")
        assert rows(tmp_path / "pts") == []
        assert post(c, "undo").json()["undone"] is False
        state = c.get(f"/api/seqs/{SEQ}/frame/1").json()
        assert state["points"] == [] and state["stats"]["clicks"] == 0   # undone clicks do not count
        r = post(c, "delete", frame=1, id=5)
        assert r.status_code == 400 and "no point" in r.json()["detail"]
    finally:
        session.close()


def test_bad_requests_name_the_problem(data, tmp_path):
    session, c = open_client(data, tmp_path / "pts", preview=False)
    try:
        cases = [({"frame": 1, "id": 1, "x": 999, "y": 5}, 400, "outside the 320x256 image"),
                 ({"frame": 99, "id": 1, "x": 5, "y": 5}, 400, "frame 99 has no image"),
                 ({"frame": 1, "id": 0, "x": 5, "y": 5}, 422, "id: Input should be greater than or equal to 1"),
                 ({"frame": 1.5, "id": 1, "x": 5, "y": 5}, 422, "frame: Input should be a valid integer"),
                 ({"frame": 1, "id": 1, "x": 5}, 422, "y: Field required")]
        for body, status, msg in cases:
            r = post(c, "point", **body)
            assert r.status_code == status and msg in r.json()["detail"], (body, r.json())
        assert c.get("/api/seqs/nope/frame/1").status_code == 400
        assert not points_path(tmp_path / "pts", SEQ).exists() or rows(tmp_path / "pts") == []
    finally:
        session.close()


def test_not_visible_cuts_fills_and_preplacement(data, tmp_path):
    session, c = open_client(data, tmp_path / "pts", preview=False, every=2)
    try:
        post(c, "point", frame=1, id=1, x=10, y=10)
        post(c, "point", frame=5, id=1, x=50, y=10)
        assert [r[0] for r in rows(tmp_path / "pts")] == [1, 2, 3, 4, 5]          # filled
        post(c, "hidden", frame=3, id=1, hidden=True)
        assert [r[0] for r in rows(tmp_path / "pts")] == [1, 5]                   # the mark cuts the gap
        st = c.get(f"/api/seqs/{SEQ}/frame/3").json()
        assert st["hidden"] == [1] and st["points"] == []
        post(c, "hidden", frame=7, id=1, hidden=True)
        assert post(c, "preplace", frame=8).json()["placed"] == []                # not across a mark
        post(c, "hidden", frame=3, id=1, hidden=False)
        assert [r[0] for r in rows(tmp_path / "pts")] == [1, 2, 3, 4, 5]
        post(c, "point", frame=5, id=2, x=30, y=30)
        post(c, "hidden", frame=5, id=2, hidden=True)                             # removes the point
        assert all(r[1] != 2 for r in rows(tmp_path / "pts"))
    finally:
        session.close()


def test_keyframe_fills_are_pstrack_propagate_and_a_correction_becomes_a_click(data, tmp_path):
    pts = tmp_path / "pts"
    session, c = open_client(data, pts, preview=False, every=3)
    try:
        clicks = {(1, 1): (20.0, 30.0), (4, 1): (50.0, 36.0), (7, 1): (59.0, 30.0),
                  (1, 2): (200.0, 100.0), (4, 2): (180.0, 110.0)}
        for (f, i), (x, y) in clicks.items():
            post(c, "point", frame=f, id=i, x=x, y=y)
        got = rows(pts)
        # the same as `pstrack propagate` run on a file holding only the clicks
        keys = tmp_path / "keys"
        write_points(points_path(keys, SEQ), PointTable.make([f for f, _ in clicks], [i for _, i in clicks],
                                                             list(clicks.values())))
        propagate_dataset(data / SEQ, keys, tmp_path / "prop", every=3)
        assert got == rows(tmp_path / "prop")
        assert {(f, i) for f, i, *_ in got} == {(f, 1) for f in range(1, 8)} | {(f, 2) for f in range(1, 5)}
        st = c.get(f"/api/seqs/{SEQ}/frame/2").json()
        assert [p["kind"] for p in st["points"]] == ["fill", "fill"]
        assert st["points"][0]["conf"] == pytest.approx(propagated_confidence(1), abs=1e-4)
        # correct the filled point of id 1 on frame 2: it becomes a click, frame 3 is refilled
        post(c, "point", frame=2, id=1, x=40, y=40)
        by = {(f, i): (x, y, cf) for f, i, x, y, cf in rows(pts)}
        assert by[(2, 1)] == (40.0, 40.0, 1.0)
        assert by[(3, 1)][:2] == (45.0, 38.0)                      # halfway between (40,40) and (50,36)
        assert c.get(f"/api/seqs/{SEQ}/frame/2").json()["points"][0]["kind"] == "click"
        # deleting a filled point marks the object not visible there (else it would come back)
        post(c, "delete", frame=3, id=2)
        assert (3, 2) not in {(f, i) for f, i, *_ in rows(pts)}
        assert c.get(f"/api/seqs/{SEQ}/frame/3").json()["hidden"] == [2]
    finally:
        session.close()


def test_preplace_moves_each_identity_by_its_motion(data, tmp_path):
    session, c = open_client(data, tmp_path / "pts", preview=False, every=2)
    try:
        post(c, "point", frame=1, id=1, x=10, y=20)
        post(c, "point", frame=3, id=1, x=14, y=24)          # 2 px / frame
        post(c, "point", frame=3, id=2, x=100, y=100)        # one click: stays put
        r = post(c, "preplace", frame=5).json()
        assert r["placed"] == [1, 2]
        st = c.get(f"/api/seqs/{SEQ}/frame/5").json()
        (p1, p2) = st["points"]
        assert (p1["x"], p1["y"], p1["kind"]) == (18.0, 28.0, "motion")
        assert (p2["x"], p2["y"]) == (100.0, 100.0)
        assert p1["conf"] == round(math.exp(-2 / 10), 4)             # kept at the file's precision
        assert post(c, "preplace", frame=5).json()["placed"] == []      # idempotent
        # accepting makes them clicks; a pre-placed point moved by the user is a click too
        post(c, "point", frame=5, id=2, x=104, y=100)
        post(c, "accept", frame=5)
        kinds = [p["kind"] for p in c.get(f"/api/seqs/{SEQ}/frame/5").json()["points"]]
        assert kinds == ["click", "click"]
        assert {r[4] for r in rows(tmp_path / "pts") if r[0] == 5} == {1.0}
        post(c, "undo")                                      # un-accept: back to pre-placed
        assert [p["kind"] for p in c.get(f"/api/seqs/{SEQ}/frame/5").json()["points"]] == ["motion", "click"]
    finally:
        session.close()


def test_two_tabs_merge_per_point_and_undo_refuses_over_another_tab(data, tmp_path):
    session, c = open_client(data, tmp_path / "pts", preview=False)
    try:
        post(c, "point", client="A", frame=2, id=1, x=10, y=10)
        post(c, "point", client="B", frame=2, id=2, x=20, y=20)     # B never saw A's point
        assert [r[1] for r in rows(tmp_path / "pts")] == [1, 2]      # nothing overwritten
        rev = c.get(f"/api/seqs/{SEQ}/changes?since=0").json()["rev"]
        post(c, "point", client="B", frame=2, id=1, x=12, y=12)     # same point: last write wins
        assert rows(tmp_path / "pts")[0][2:4] == (12.0, 12.0)
        assert c.get(f"/api/seqs/{SEQ}/changes?since={rev}").json()["frames"] == [2]
        r = post(c, "undo", client="A")                              # A's point was changed by B since
        assert r.status_code == 409 and "another tab" in r.json()["detail"]
        assert rows(tmp_path / "pts")[0][2:4] == (12.0, 12.0)
        post(c, "undo", client="B")
        post(c, "undo", client="B")
        assert rows(tmp_path / "pts") == [(2, 1, 10.0, 10.0, 1.0)]
        assert post(c, "undo", client="A").json()["undone"] is True
        assert rows(tmp_path / "pts") == []
    finally:
        session.close()


def test_preview_boxes_are_pstrack_pseudos_and_cached(data, tmp_path):
    from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label

    pts = tmp_path / "pts"
    session, c = open_client(data, pts, window=N_FRAMES)
    try:
        gt = gt_centres(data)
        for (f, i), (x, y) in sorted(gt.items()):
            post(c, "point", frame=f, id=i, x=round(x, 2), y=round(y, 2))
        r = c.get(f"/api/seqs/{SEQ}/preview/4").json()
        assert [b["id"] for b in r["boxes"]] == sorted(i for f, i in gt if f == 4)
        assert r["segmented"] > 0
        again = c.get(f"/api/seqs/{SEQ}/preview/4").json()
        assert again["segmented"] == 0 and again["boxes"] == r["boxes"]     # all from the cache
        # the whole sequence lies in the preview's window: the boxes are what pstrack pseudo writes
        pseudo_label(PseudoConfig(data=str(data / SEQ), points=str(pts), out=str(tmp_path / "pseudo")),
                     progress=False)
        table = read_pseudo(pseudo_path(tmp_path / "pseudo", SEQ))
        want = {int(i): (xywh, s) for f, i, xywh, s in zip(table.frame, table.id, table.xywh, table.score) if f == 4}
        for b in r["boxes"]:
            xywh, s = want[b["id"]]
            assert [b["x"], b["y"], b["w"], b["h"]] == pytest.approx(list(xywh), abs=0.02)
            assert b["score"] == pytest.approx(float(s), abs=1e-3)
        # the boxes are real: they hold the objects' centres and have a person's proportions
        for b in r["boxes"]:
            cx, cy = gt[(4, b["id"])]
            assert b["x"] < cx < b["x"] + b["w"] and b["y"] < cy < b["y"] + b["h"]
            assert 0 < b["score"] <= 1 and b["h"] > b["w"]
        # a click moves only what it changes: one more click re-segments a few prompts, not all
        x, y = gt[(4, 1)]
        post(c, "point", frame=4, id=1, x=x + 2, y=y)
        moved = c.get(f"/api/seqs/{SEQ}/preview/4").json()
        assert 0 < moved["segmented"] < r["segmented"]
        # flags are shown on the preview and saved beside the points
        b = moved["boxes"][0]
        post(c, "flag", frame=4, id=b["id"], flagged=True, box=[b["x"], b["y"], b["w"], b["h"]], score=b["score"])
        assert c.get(f"/api/seqs/{SEQ}/preview/4").json()["boxes"][0]["flagged"] is True
        flags = (pts / "annotate" / f"{SEQ}.flags.txt").read_text().splitlines()
        assert len(flags) == 1 and flags[0].startswith(f"4,{b['id']},{b['x']:.2f},")
        post(c, "flag", frame=4, id=b["id"], flagged=False)
        assert (pts / "annotate" / f"{SEQ}.flags.txt").read_text() == ""
        assert c.get(f"/api/seqs/{SEQ}/preview/8").json()["frame"] == 8
    finally:
        session.close()


@pytest.mark.parametrize("every", [1, 3])
def test_preview_smooths_noisy_clicks_as_the_whole_sequence_run_does(data, tmp_path, every):
    from pstrack.annotate.preview import sequence_click_noise
    from pstrack.data.sequence import open_sequence
    from pstrack.pseudo.labelling import PseudoConfig, make_segmenter, tfp_config
    from pstrack.pseudo.tfp import TFP

    seq = open_sequence(data / SEQ)
    gt = gt_centres(data)
    rng = np.random.default_rng(1)
    last = 15 if every == 1 else N_FRAMES                     # enough runs of clicks to estimate from
    keys = sorted(k for k in gt if (k[0] - 1) % every == 0 and k[0] <= last)
    xy = np.array([gt[k] for k in keys]) + rng.normal(0, 4.0, (len(keys), 2))
    pts = PointTable.make([f for f, _ in keys], [i for _, i in keys], np.clip(xy, 0, [319, 255]))
    cfg = tfp_config(PseudoConfig())
    tfp = TFP(make_segmenter(PseudoConfig()), cfg)
    tfp.run(seq.frame, pts, seq.width, seq.height)
    assert tfp.click_noise == pytest.approx(sequence_click_noise(pts, cfg))      # TFP's own estimate
    assert tfp.click_noise > 2


def test_counters_and_cost(data, tmp_path):
    clock = Clock()
    session, c = open_client(data, tmp_path / "pts", preview=False, clock=clock)
    try:
        for t, (f, i) in zip([0, 10, 200], [(1, 1), (1, 2), (2, 1)]):
            clock.t = t
            post(c, "point", frame=f, id=i, x=5, y=5)
        s = c.get(f"/api/seqs/{SEQ}/stats").json()
        assert (s["clicks"], s["objects"], s["frames_done"], s["points"]) == (3, 2, 2, 3)
        assert s["seconds"] == 10 + 60                       # a pause over 60 s counts 60 s
        assert s["cost"]["point_hours_low"] == pytest.approx(3 * 0.7 / 3600)
        assert s["cost"]["box_hours_high"] == pytest.approx(3 * 10 / 3600)
    finally:
        session.close()


def test_restart_loses_nothing_acknowledged(data, tmp_path):
    pts = tmp_path / "pts"
    clock = Clock()
    session, c = open_client(data, pts, preview=False, every=2, clock=clock)
    post(c, "point", frame=1, id=1, x=10, y=10)
    clock.t = 5
    post(c, "point", frame=3, id=1, x=30, y=10)
    post(c, "preplace", frame=5)
    post(c, "hidden", frame=3, id=2)
    post(c, "flag", frame=1, id=1, box=[1, 2, 3, 4], score=0.5)
    before = {k: c.get(f"/api/seqs/{SEQ}/frame/{k}").json() for k in range(1, 9)}
    file_before = points_path(pts, SEQ).read_text()
    with pytest.raises(PstrackError, match="another pstrack annotate"):
        Session(data, pts, preview=False)                   # one server per points folder
    session.close()                                          # the server is gone (its memory with it)

    session, c = open_client(data, pts, preview=False, every=2)
    try:
        after = {k: c.get(f"/api/seqs/{SEQ}/frame/{k}").json() for k in range(1, 9)}
        assert after == before
        assert points_path(pts, SEQ).read_text() == file_before
        assert after[5]["points"][0]["kind"] == "motion" and after[2]["points"][0]["kind"] == "fill"
        assert post(c, "undo").json()["undone"] is False   # undo history is per server run
        kept = rows(pts)
        post(c, "point", frame=2, id=1, x=21, y=11)          # and work goes on
        assert rows(pts) == [(2, 1, 21.0, 11.0, 1.0) if r[:2] == (2, 1) else r for r in kept]
    finally:
        session.close()


def test_writes_are_atomic_and_a_crash_between_files_loses_nothing(data, tmp_path, monkeypatch):
    from pstrack import fsutil

    pts = tmp_path / "pts"
    st = SequenceStore(SEQ, 320, 256, range(1, 9), pts, every=2)
    st.set_point(1, 1, 10, 10)
    st.set_point(3, 1, 30, 10)                                # frame 2 filled
    good = points_path(pts, SEQ).read_text()
    real_replace = fsutil.os.replace

    def dies_at(name):
        def replace(src, dst):
            if Path(dst).name == name:
                raise KeyboardInterrupt("killed")
            return real_replace(src, dst)
        return replace

    # 1. the process dies inside the write of the points file: the old file stays whole,
    #    and a restart is at the last acknowledged change
    monkeypatch.setattr(fsutil.os, "replace", dies_at(f"{SEQ}.txt"))
    with pytest.raises(KeyboardInterrupt):
        st.set_point(1, 2, 20, 20)                            # never acknowledged
    monkeypatch.setattr(fsutil.os, "replace", real_replace)
    assert points_path(pts, SEQ).read_text() == good
    assert not list(pts.rglob("*.tmp"))                       # no half files left behind
    st2 = SequenceStore(SEQ, 320, 256, range(1, 9), pts, every=2)
    assert points_path(pts, SEQ).read_text() == good
    assert [p["kind"] for p in st2.frame_points(2)] == ["fill"] and st2.stats()["clicks"] == 2

    # 2. it dies between the points file and the state file: every row of the new points
    #    file is kept (the fill becomes a pre-placed point), with a warning
    monkeypatch.setattr(fsutil.os, "replace", dies_at(f"{SEQ}.json"))
    with pytest.raises(KeyboardInterrupt):
        st2.set_point(1, 2, 20, 20)
    monkeypatch.setattr(fsutil.os, "replace", real_replace)
    with pytest.warns(PstrackWarning, match="differs from the annotation state"):
        st3 = SequenceStore(SEQ, 320, 256, range(1, 9), pts, every=2)
    assert [(f, i) for f, i, *_ in rows(pts)] == [(1, 1), (1, 2), (2, 1), (3, 1)]
    assert [p["kind"] for p in st3.frame_points(2)] == ["motion"]

    # 3. a points file edited by someone else is imported the same way, every row kept
    text = points_path(pts, SEQ).read_text() + "4,3,40.00,40.00,0.5000\n"
    points_path(pts, SEQ).write_text(text)
    with pytest.warns(PstrackWarning, match="changed outside pstrack annotate"):
        st4 = SequenceStore(SEQ, 320, 256, range(1, 9), pts, every=2)
    assert (4, 3, 40.0, 40.0, 0.5) in rows(pts)
    assert [p["kind"] for p in st4.frame_points(4)] == ["motion"]

    # 4. a bad points file is a one-line error naming file and line
    points_path(pts, SEQ).write_text("1,1,10,10\n1,1,11,11\n")
    with pytest.raises(PstrackError, match=r"synth-001.txt:2: duplicate point"), \
            pytest.warns(PstrackWarning):
        SequenceStore(SEQ, 320, 256, range(1, 9), pts)


def test_points_file_is_the_library_writers_text_after_every_change(data, tmp_path):
    from pstrack.labels.points import format_points

    rng = np.random.default_rng(0)
    st = SequenceStore(SEQ, 320, 256, range(1, N_FRAMES + 1), tmp_path / "pts", every=3)
    for n in range(60):
        f, i = int(rng.integers(1, 13)), int(rng.integers(1, 4))
        op = rng.choice(["point", "point", "point", "hide", "delete", "undo", "preplace"])
        try:
            if op == "point":
                st.set_point(f, i, float(rng.uniform(0, 320)), float(rng.uniform(0, 256)))
            elif op == "hide":
                st.set_hidden(f, i, bool(rng.integers(2)))
            elif op == "delete":
                st.delete_point(f, i)
            elif op == "undo":
                st.undo()
            else:
                st.preplace(f)
        except PstrackError:
            pass                                              # deleting a point that is not there
        assert points_path(tmp_path / "pts", SEQ).read_text() == format_points(st.table()), (n, op)
    st2 = SequenceStore(SEQ, 320, 256, range(1, N_FRAMES + 1), tmp_path / "pts", every=3)
    assert format_points(st2.table()) == format_points(st.table())
    # reopened with another keyframe step, the fills are those of the new step, and written
    st3 = SequenceStore(SEQ, 320, 256, range(1, N_FRAMES + 1), tmp_path / "pts", every=1)
    assert points_path(tmp_path / "pts", SEQ).read_text() == format_points(st3.table())


def test_starts_from_a_pstrack_points_file(data, tmp_path):
    from pstrack.commands.points import make_points

    make_points(data / SEQ, tmp_path / "pts", every=2)
    want = rows(tmp_path / "pts")
    st = SequenceStore(SEQ, 320, 256, range(1, N_FRAMES + 1), tmp_path / "pts", every=2)
    assert st.stats()["points"] >= len(want)
    got = {(f, i): (x, y) for f, i, x, y, c in rows(tmp_path / "pts") if c == 1.0}
    assert got == {(f, i): (x, y) for f, i, x, y, _ in want}          # every click kept as it was
    state = json.loads((tmp_path / "pts" / "annotate" / f"{SEQ}.json").read_text())
    assert state["motion"] == [] and st.stats()["clicks"] == 0           # imported rows are not the user's clicks


def test_command_without_the_extra_is_one_line(data, tmp_path, monkeypatch, capsys):
    import sys

    from pstrack.cli import main

    monkeypatch.setitem(sys.modules, "uvicorn", None)
    rc = main(["annotate", "--data", str(data), "--points", str(tmp_path / "pts"), "--port", "0"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "pip install 'pstrack[annotate]'" in err


def test_page_and_image_are_served(data, tmp_path):
    session, c = open_client(data, tmp_path / "pts", preview=False)
    try:
        page = c.get("/")
        assert page.status_code == 200 and "annotate.js" in page.text
        assert c.get("/static/annotate.js").status_code == 200
        img = c.get(f"/api/seqs/{SEQ}/image/1")
        assert img.headers["content-type"] == "image/jpeg"
        import cv2

        dec = cv2.imdecode(np.frombuffer(img.content, np.uint8), cv2.IMREAD_COLOR)
        assert dec.shape == (256, 320, 3)
        seqs = c.get("/api/sequences").json()["sequences"]
        assert [s["name"] for s in seqs] == [SEQ] and seqs[0]["last"] == N_FRAMES
    finally:
        session.close()


def test_a_killed_server_loses_nothing_it_acknowledged(data, tmp_path):
    """`pstrack annotate` as a process, killed with SIGKILL after acknowledging changes."""
    import select
    import signal
    import socket
    import subprocess
    import sys
    import time
    import urllib.error
    import urllib.request

    def start():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        proc = subprocess.Popen([sys.executable, "-m", "pstrack.cli", "annotate", "--data", str(data),
                                 "--points", str(tmp_path / "pts"), "--port", str(port), "--no-preview"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        ready, _, _ = select.select([proc.stdout], [], [], 60)   # bounded wait for the address line
        if not ready:
            proc.kill()
            raise AssertionError("pstrack annotate printed no address within 60 s")
        line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/?token=" in line, line
        token = line.split("?token=", 1)[1].split()[0]
        return proc, f"http://127.0.0.1:{port}/api/seqs/{SEQ}", token

    def call(url, body=None, token=None):
        headers = {"Content-Type": "application/json"}
        if token:
            headers["X-Pstrack-Token"] = token
        req = urllib.request.Request(url, None if body is None else json.dumps(body).encode(), headers)
        for _ in range(50):                                 # uvicorn binds just after the line
            try:
                with urllib.request.urlopen(req, timeout=10) as r:
                    return json.loads(r.read())
            except urllib.error.HTTPError:                  # an answer, not a server still starting
                raise
            except urllib.error.URLError:
                time.sleep(0.1)
        raise AssertionError(f"no answer from {url}")

    proc, base, token = start()
    try:
        call(f"{base}/point", {"frame": 1, "id": 1, "x": 10.5, "y": 20}, token)
        call(f"{base}/point", {"frame": 3, "id": 1, "x": 30.5, "y": 20}, token)
        call(f"{base}/hidden", {"frame": 4, "id": 1}, token)
        before = [call(f"{base}/frame/{k}", token=token) for k in (1, 2, 3, 4)]
        with pytest.raises(urllib.error.HTTPError) as refused:      # the token is required
            call(f"{base}/point", {"frame": 2, "id": 1, "x": 10.5, "y": 20})
        assert refused.value.code == 403
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    proc, base, token2 = start()
    assert token2 != token                                        # a fresh token per start
    try:
        after = [call(f"{base}/frame/{k}", token=token2) for k in (1, 2, 3, 4)]
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
    for b, a in zip(before, after):
        assert (a["points"], a["hidden"]) == (b["points"], b["hidden"])
    assert after[1]["points"][0]["kind"] == "fill" and after[3]["hidden"] == [1]
    assert f"{SEQ}: 2 clicks" in out                         # the counters printed on Ctrl-C


# -- who may call the server, and with what (issue 34) ----------------------------------------

def test_a_host_the_server_was_not_started_for_is_refused(data, tmp_path):
    """DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1 sends
    ``Host: evil.example``; it can neither read the labels nor change them."""
    session = Session(data, tmp_path / "pts", preview=False)
    try:
        app = create_app(session, hosts=("127.0.0.1",), port=8000)
        for base in ("http://evil.example:8000", "http://127.0.0.1:9999", "http://127.0.0.1.evil.example:8000"):
            c = TestClient(app, base_url=base)
            assert c.get("/api/sequences").status_code == 403, base
            r = c.post(f"/api/seqs/{SEQ}/point", json={"frame": 1, "id": 1, "x": 5, "y": 5})
            assert r.status_code == 403 and "Host" in r.json()["detail"], base
        assert not points_path(tmp_path / "pts", SEQ).exists()
        for base in ("http://127.0.0.1:8000", "http://localhost:8000", "http://[::1]:8000"):
            assert TestClient(app, base_url=base).get("/api/sequences").status_code == 200, base
        c = TestClient(app, base_url=LOCAL)
        r = c.post(f"/api/seqs/{SEQ}/point", json={"frame": 1, "id": 1, "x": 5, "y": 5},
                   headers={"Origin": "http://evil.example"})
        assert r.status_code == 403 and "evil.example" in r.json()["detail"]
        assert not points_path(tmp_path / "pts", SEQ).exists()
        r = c.post(f"/api/seqs/{SEQ}/point", json={"frame": 1, "id": 1, "x": 5, "y": 5},
                   headers={"Origin": LOCAL})
        assert r.status_code == 200 and rows(tmp_path / "pts") == [(1, 1, 5.0, 5.0, 1.0)]
    finally:
        session.close()


def test_with_a_token_every_request_carries_it(data, tmp_path):
    session = Session(data, tmp_path / "pts", preview=False)
    try:
        c = TestClient(create_app(session, port=8000, token="s3cret-token"), base_url=LOCAL)
        assert c.get("/").status_code == 403
        assert c.get("/api/sequences").status_code == 403
        assert c.get("/api/sequences?token=wrong").status_code == 403
        assert c.post(f"/api/seqs/{SEQ}/point", json={"frame": 1, "id": 1, "x": 5, "y": 5}).status_code == 403
        assert not points_path(tmp_path / "pts", SEQ).exists()
        assert c.get("/?token=s3cret-token").status_code == 200        # the printed address: sets the cookie
        assert c.get("/static/annotate.js").status_code == 200
        assert post(c, "point", frame=1, id=1, x=5, y=5).status_code == 200
        bare = TestClient(c.app, base_url=LOCAL)
        assert bare.get("/api/sequences", headers={"X-Pstrack-Token": "s3cret-token"}).status_code == 200
        assert rows(tmp_path / "pts") == [(1, 1, 5.0, 5.0, 1.0)]
    finally:
        session.close()


BAD_BODIES = [
    ("point", '{"frame": 1, "id": 1, "x": true, "y": 5}', "x"),
    ("point", '{"frame": 1, "id": 1e23, "x": 5, "y": 5}', "id"),
    ("point", '{"frame": 1, "id": 9007199254740993, "x": 5, "y": 5}', "id"),
    ("point", '{"frame": "1e400", "id": 1, "x": 5, "y": 5}', "frame"),
    ("point", '{"frame": 1e400, "id": 1, "x": 5, "y": 5}', "frame"),
    ("point", '{"frame": NaN, "id": 1, "x": 5, "y": 5}', "frame"),
    ("point", '{"frame": 1, "id": 1, "x": NaN, "y": 5}', "x"),
    ("point", '{"frame": 1, "id": 1, "x": 5, "y": Infinity}', "y"),
    ("point", '{"frame": 1.5, "id": 1, "x": 5, "y": 5}', "frame"),
    ("point", '{"frame": 1, "id": "2", "x": 5, "y": 5}', "id"),
    ("point", '{"frame": 1, "id": 1, "x": 5}', "y"),
    ("point", '{"frame": 1, "id": 1, "x": 5, "y": 5, "z": 1}', "z"),
    ("point", '[1, 1, 5, 5]', "body"),
    ("hidden", '{"frame": 1, "id": 1, "hidden": 1}', "hidden"),
    ("delete", '{"frame": true, "id": 1}', "frame"),
    ("accept", '{"frame": 1e23}', "frame"),
    ("flag", '{"frame": 1, "id": 1, "box": [1, 2, NaN, 4]}', "box"),
    ("flag", '{"frame": 1, "id": 1, "box": [1, 2, 3, 4], "score": 7}', "score"),
    ("flag", '{"frame": 1, "id": 1, "flagged": "yes"}', "flagged"),
]


@pytest.mark.parametrize("route,body,field", BAD_BODIES)
def test_request_bodies_are_typed_and_bounded(data, tmp_path, route, body, field):
    """A wrong type or a value out of the readers' range is 422 with a one-line message
    naming the field, never a 500 nor a stored wrong value."""
    session, c = open_client(data, tmp_path / "pts", preview=False)
    try:
        r = c.post(f"/api/seqs/{SEQ}/{route}", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 422, (body, r.status_code, r.text)
        detail = r.json()["detail"]
        assert isinstance(detail, str) and "\n" not in detail and field in detail, detail
        assert not points_path(tmp_path / "pts", SEQ).exists()
        assert session.stores[SEQ].flags == {} and session.stores[SEQ].hidden == set()
        assert post(c, "point", frame=1, id=1, x=5, y=5).status_code == 200    # the store still works
    finally:
        session.close()


@pytest.mark.parametrize("path", ["frame/1e400", "frame/nan", "image/-1", "preview/1.5", "frame/1?trail=1e9",
                                  "changes?since=abc"])
def test_path_and_query_numbers_are_checked(data, tmp_path, path):
    session, c = open_client(data, tmp_path / "pts", preview=False)
    try:
        r = c.get(f"/api/seqs/{SEQ}/{path}")
        assert r.status_code == 422 and isinstance(r.json()["detail"], str), (path, r.status_code, r.text)
    finally:
        session.close()


def test_a_dragged_box_is_a_drawn_box_the_preview_writes_and_undo_removes(data, tmp_path):
    from pstrack.labels.drawn_boxes import read_drawn_boxes

    pts = tmp_path / "pts"
    session, c = open_client(data, pts, window=N_FRAMES)
    try:
        gt = gt_centres(data)
        for (f, i), (x, y) in sorted(gt.items()):
            if f <= 6:
                post(c, "point", frame=f, id=i, x=round(x, 2), y=round(y, 2))
        cx, cy = gt[(4, 1)]
        box = [round(cx - 10, 2), round(cy - 25, 2), 20.0, 50.0]
        assert post(c, "box", frame=4, id=1, box=box).status_code == 200
        drawn = read_drawn_boxes(pts / "drawn" / f"{SEQ}.txt", 320, 256)       # pstrack's own reader
        assert drawn.frame.tolist() == [4] and drawn.id.tolist() == [1]
        np.testing.assert_allclose(drawn.xywh[0], box, atol=0.01)
        assert (4, 1, round(cx, 2), round(cy, 2), 1.0) in rows(pts)                # its point: the centre
        state = c.get(f"/api/seqs/{SEQ}/frame/4").json()
        assert state["boxes"] == [{"id": 1, "x": box[0], "y": box[1], "w": 20.0, "h": 50.0}]
        shown = {b["id"]: b for b in c.get(f"/api/seqs/{SEQ}/preview/4").json()["boxes"]}
        assert [shown[1]["x"], shown[1]["y"], shown[1]["w"], shown[1]["h"]] == pytest.approx(box, abs=0.01)
        assert shown[1]["score"] == 1.0
        # a restart reads it back; undo takes box and point away together
        session.close()
        session, c = open_client(data, pts, window=N_FRAMES)
        assert c.get(f"/api/seqs/{SEQ}/frame/4").json()["boxes"][0]["w"] == 20.0
        session.close()
        session, c = open_client(data, pts, window=N_FRAMES)
        assert post(c, "box", frame=5, id=1, box=[10, 10, 20, 40]).status_code == 200
        assert post(c, "undo").json()["undone"] is True
        assert read_drawn_boxes(pts / "drawn" / f"{SEQ}.txt").frame.tolist() == [4]
        post(c, "delete", frame=4, id=1)
        assert not (pts / "drawn" / f"{SEQ}.txt").exists()
        assert post(c, "box", frame=4, id=1, box=[10, 10, 0, 40]).status_code == 422
    finally:
        session.close()
