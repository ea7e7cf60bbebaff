"""The report's clips play in a real browser: Debian's headless Chromium, driven by
Playwright, opens a freshly written report; every <video> must reach loadedmetadata with
the duration and size it was written with, and decode a frame. Skips, with the reason,
where Chromium or Playwright is missing (CI installs the 'chromium' Debian package)."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import make_sequence

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]

# Waits for one video's metadata and first decoded frame, or its error, or 10 s.
PROBE = """(v) => new Promise(resolve => {
  const done = (why) => resolve({why, duration: v.duration, width: v.videoWidth,
      height: v.videoHeight, ready: v.readyState, error: v.error ? v.error.code : null});
  if (v.error) return done('error');
  if (v.readyState >= 2) return done('loadeddata');
  v.addEventListener('loadeddata', () => done('loadeddata'));
  v.addEventListener('error', () => done('error'));
  setTimeout(() => done('timeout'), 10000);
  v.load();
})"""


# Seeks one video to ``t`` seconds and returns the grey level of its centre pixel (or the
# error). 'seeked' can fire before the new frame reaches the compositor (seen on a loaded CI
# machine: the first frame was read back after seeking to the last), so the pixel is read in
# the video-frame callback of the frame whose media time is the one sought. Reading pixels
# back needs the page and the clip to share an origin: file:// pages get that from
# --allow-file-access-from-files.
PIXEL_AT = """([v, t]) => new Promise(resolve => {
  const timer = setTimeout(() => resolve('timeout'), 10000);
  const read = () => {
    try {
      const c = document.createElement('canvas');
      c.width = v.videoWidth; c.height = v.videoHeight;
      const g = c.getContext('2d');
      g.drawImage(v, 0, 0);
      const px = g.getImageData(c.width >> 1, c.height >> 1, 1, 1).data;
      return (px[0] + px[1] + px[2]) / 3;
    } catch (e) { return String(e); }
  };
  const presented = (now, meta) => {
    if (Math.abs(meta.mediaTime - t) < 0.5 / 6 + 1e-3) { clearTimeout(timer); resolve(read()); }
    else v.requestVideoFrameCallback(presented);
  };
  v.requestVideoFrameCallback(presented);
  v.currentTime = t;
})"""


def _browser():
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install -e '.[test]')")
    return sync_playwright


def _report(tmp_path: Path) -> tuple[Path, dict[str, tuple[float, int, int]]]:
    """A report with three clips written by the project's own code; returns the page and
    the expected (duration s, width, height) per clip file name."""
    from pstrack.commands.show import show_pseudo
    from pstrack.labels.pseudo_boxes import PseudoTable, write_pseudo
    from pstrack.viz.report import write_report
    from pstrack.viz.tracks import render_tracks
    from pstrack.viz.video import FrameWriter

    out = tmp_path / "report"
    expected = {}
    # 1. FrameWriter straight, odd frame size (written one pixel larger per odd side).
    with FrameWriter(out / "plain.mp4", "mp4", fps=6) as w:
        for k in range(1, 13):
            w.write(k, np.full((47, 63, 3), 20 * k, np.uint8))
    expected["plain.mp4"] = (12 / 6, 64, 48)
    # 2. The tracker's renderer (pstrack track --render).
    root = tmp_path / "data"
    seq_dir = make_sequence(root, frames=8, width=96, height=64)
    from pstrack.data.sequence import open_sequence

    seq = open_sequence(seq_dir)
    frames = np.arange(1, 9)
    boxes = np.stack([5.0 + frames, np.full(8, 10.0), 15.0 + frames, np.full(8, 20.0)], 1)
    result = SimpleNamespace(frame=frames, ids=np.ones(8, np.int64), xyxy=boxes.astype(np.float32),
                             scores=np.ones(8, np.float32))
    render_tracks(seq, result, out / "tracks.mp4")
    expected["tracks.mp4"] = (8 / seq.fps, 96, 64)
    # 3. pstrack show pseudo --format mp4.
    pseudo = tmp_path / "pseudo"
    write_pseudo(pseudo / "seq01.txt", PseudoTable.make(frames, np.ones(8), np.c_[boxes[:, :2], np.full((8, 2), 10.0)],
                                                        np.full(8, 0.8), np.full(8, 0.9), np.full(8, 0.7)))
    [clip] = show_pseudo(root, pseudo, out / "show", fmt="mp4")
    expected[f"show/{clip.name}"] = (8 / seq.fps, 96, 64)
    page = write_report(out / "report.html", "browser test", {"points": dict.fromkeys(("HOTA", "DetA", "AssA", "MOTA", "IDF1"), 0.5)},
                        None, ["three clips"], [], [(name, out / name) for name in expected])
    return page, expected


def test_every_report_video_loads_in_chromium(tmp_path):
    sync_playwright = _browser()
    page_path, expected = _report(tmp_path)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=[*FLAGS, "--allow-file-access-from-files"])
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 900})
            page.goto(page_path.as_uri())
            videos = page.query_selector_all("video")
            assert len(videos) == len(expected)
            for handle in videos:
                src = handle.get_attribute("src")
                got = handle.evaluate(PROBE)
                duration, width, height = expected[src]
                assert got["why"] == "loadeddata" and got["error"] is None, (src, got)
                assert (got["width"], got["height"]) == (width, height), (src, got)
                assert got["duration"] == pytest.approx(duration, abs=0.02), (src, got)
            # the plain clip's frame k is grey 20 k: the first and the last frame decode right
            plain = page.query_selector("video[src='plain.mp4']")
            assert page.evaluate(PIXEL_AT, [plain, 0.5 / 6]) == pytest.approx(20, abs=6)
            assert page.evaluate(PIXEL_AT, [plain, 11.5 / 6]) == pytest.approx(240, abs=6)
            shot = tmp_path / "report.png"
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert shot.stat().st_size > 1000
