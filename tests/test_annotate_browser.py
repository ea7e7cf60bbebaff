"""pstrack annotate end to end in a real headless Chromium (Debian's ``chromium``, driven by
Playwright): three objects clicked over five frames with the page's keys, then the rows of
the points file are checked. A screenshot goes to the test's folder, and to
``docs/annotate.png`` when ``PSTRACK_DOCS_SCREENSHOT`` is set (the README's picture)."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).is_file():
    pytest.skip("no Debian chromium to drive (apt-get install -y chromium)", allow_module_level=True)
pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
pytest.importorskip("uvicorn", reason="pstrack annotate needs the 'annotate' extra")

from playwright.sync_api import sync_playwright

from pstrack.data.synthetic import generate_dataset
from pstrack.labels.points import points_path, read_points

SEQ = "synth-001"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """uvicorn serving a Session on 127.0.0.1 in a thread, with a token as ``pstrack annotate``
    has (the page's own requests carry it by the cookie); stopped (bounded) on exit."""

    def __init__(self, session):
        import uvicorn

        from pstrack.annotate.app import create_app

        self.port = _free_port()
        app = create_app(session, hosts=("127.0.0.1",), port=self.port, token="browser-test-token")
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port,
                                                    log_level="warning", lifespan="off"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        deadline = time.monotonic() + 15
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start within 15 s")
            time.sleep(0.05)
        return f"http://127.0.0.1:{self.port}/?token=browser-test-token"   # as pstrack annotate prints it

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(timeout=10)
        assert not self.thread.is_alive(), "uvicorn did not stop within 10 s"


@contextlib.contextmanager
def browser_page(session):
    """``(page, page errors)``: Chromium on the page a :class:`Server` of ``session`` serves."""
    with Server(session) as url, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, timeout=30_000)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 760})
            page.set_default_timeout(15_000)
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            yield page, errors
        finally:
            browser.close()


def test_click_three_objects_over_five_frames(tmp_path):
    from pstrack.annotate.app import Session

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=30, num_objects=3, seed=3)
    gt = {}
    for line in (tmp_path / "data" / SEQ / "gt" / "gt.txt").read_text().splitlines():
        f, i, x, y, w, h = (float(v) for v in line.split(",")[:6])
        gt[(int(f), int(i))] = (x + w / 2, y + h / 2)
    pts = tmp_path / "points"
    session = Session(tmp_path / "data", pts)
    session.previews[SEQ].warm()
    shot = tmp_path / "annotate.png"
    try:
        with browser_page(session) as (page, errors):
            def idle():
                page.wait_for_function("window.annotator && window.annotator.idle()")

            def click(k, tid):
                q = page.evaluate("([x, y]) => window.annotator.toPage(x, y)", list(gt[(k, tid)]))
                page.mouse.click(q["x"], q["y"])
                idle()

            idle()
            for tid in (1, 2, 3):                       # frame 1: three new identities
                page.keyboard.press("n")
                click(1, tid)
            for k in (2, 3, 4, 5):
                page.keyboard.press("ArrowRight")       # steps on, pre-placing from motion
                idle()
                assert page.evaluate("window.annotator.frame") == k
                kinds = {p["id"]: p["kind"] for p in page.evaluate("window.annotator.state.points")}
                if k in (2, 3):
                    assert kinds == {1: "motion", 2: "motion", 3: "motion"}
                for tid in (1, 2, 3):
                    page.keyboard.press(str(tid))
                    if k == 4 and tid == 3:
                        page.keyboard.press("o")        # not visible on frame 4
                        idle()
                        continue
                    if k == 3 and tid == 2:             # a wrong click, undone
                        q = page.evaluate("() => window.annotator.toPage(20, 20)")
                        page.mouse.click(q["x"], q["y"])
                        idle()
                        page.keyboard.press("u")
                        idle()
                    click(k, tid)
                    if k == 2 and tid == 1:             # delete the point under the cursor, click again
                        page.keyboard.press("d")
                        idle()
                        assert 1 not in {p["id"] for p in page.evaluate("window.annotator.state.points")}
                        click(k, tid)
            page.wait_for_function("window.annotator.boxes.length === 3")
            boxes = page.evaluate("window.annotator.boxes")
            side = page.inner_text("#side")
            page.screenshot(path=str(shot))
            assert not errors, errors
    finally:
        session.close()

    table = read_points(points_path(pts, SEQ), 320, 256)
    got = {(int(f), int(i)): (float(x), float(y), float(c)) for f, i, (x, y), c in
           zip(table.frame, table.id, table.xy, table.conf)}
    want = {(k, i) for k in range(1, 6) for i in (1, 2, 3)} - {(4, 3)}
    assert set(got) == want                                 # no pre-placed id 3 on frame 4, nothing else
    for key, (x, y, c) in got.items():
        assert c == 1.0
        assert abs(x - gt[key][0]) < 0.6 and abs(y - gt[key][1]) < 0.6, (key, (x, y), gt[key])
    assert sorted(b["id"] for b in boxes) == [1, 2, 3] and all(0 <= b["score"] <= 1 for b in boxes)
    assert "clicks" in side and "frames done" in side
    assert shot.stat().st_size > 10_000
    if os.environ.get("PSTRACK_DOCS_SCREENSHOT"):
        (REPO / "docs").mkdir(exist_ok=True)
        shutil.copyfile(shot, REPO / "docs" / "annotate.png")


def test_drag_draws_a_box_the_preview_writes(tmp_path):
    from pstrack.annotate.app import Session
    from pstrack.labels.drawn_boxes import drawn_boxes_path, read_drawn_boxes

    generate_dataset(tmp_path / "data", num_seqs=1, num_frames=30, num_objects=3, seed=3)
    gt = {}
    for line in (tmp_path / "data" / SEQ / "gt" / "gt.txt").read_text().splitlines():
        f, i, x, y, w, h = (float(v) for v in line.split(",")[:6])
        gt[(int(f), int(i))] = (x, y, w, h)
    pts = tmp_path / "points"
    session = Session(tmp_path / "data", pts)
    session.previews[SEQ].warm()
    try:
        with browser_page(session) as (page, errors):
            page.wait_for_function("window.annotator && window.annotator.idle()")
            page.keyboard.press("n")
            x, y, w, h = gt[(1, 1)]
            a = page.evaluate("([x, y]) => window.annotator.toPage(x, y)", [x, y])
            b = page.evaluate("([x, y]) => window.annotator.toPage(x, y)", [x + w, y + h])
            page.mouse.move(a["x"], a["y"])
            page.mouse.down()
            page.mouse.move((a["x"] + b["x"]) / 2, (a["y"] + b["y"]) / 2, steps=4)
            page.mouse.move(b["x"], b["y"], steps=4)
            page.mouse.up()
            page.wait_for_function("window.annotator.idle() && window.annotator.state.boxes.length === 1")
            page.wait_for_function("window.annotator.boxes.length === 1 && window.annotator.boxes[0].score === 1")
            shown = page.evaluate("window.annotator.boxes[0]")
            assert not errors, errors
    finally:
        session.close()
    drawn = read_drawn_boxes(drawn_boxes_path(pts, SEQ), 320, 256)
    assert drawn.frame.tolist() == [1] and drawn.id.tolist() == [1]
    assert abs(drawn.xywh[0] - [x, y, w, h]).max() < 1.0             # within a screen pixel
    assert abs(shown["w"] - drawn.xywh[0, 2]) < 0.01 and abs(shown["h"] - drawn.xywh[0, 3]) < 0.01
    table = read_points(points_path(pts, SEQ), 320, 256)
    assert table.frame.tolist() == [1] and abs(table.xy[0, 0] - (x + w / 2)) < 1.0
