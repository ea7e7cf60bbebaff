"""Click -> preview box latency of ``pstrack annotate`` on PETS09-S2L1 (issue 19; target p95 <= 300 ms).

A simulated annotator labels frames ``--start`` .. ``--start + --frames - 1`` (every
``--every``-th frame) of PETS09-S2L1 through the real server (uvicorn on 127.0.0.1, HTTP
keep-alive, one request at a time as the page sends them): on each frame it steps on
(``POST preplace``, as the right-arrow key does), then clicks every object of the frame at
its gt box centre plus ``--noise`` px of Gaussian noise per axis. One click's latency is what
the page waits for between the mouse press and the preview box on screen: ``POST point``
(written to disk) + ``GET frame`` (the points to draw) + ``GET preview`` (TFP pseudo boxes,
offline GrabCut backend with the sequence's median background), measured on the client
side. Prints the median, p95 and max over all clicks, and the same for the preview's own
compute time as the server reports it; then how well the preview shown when the annotator
left each frame agrees (IoU) with the box ``pstrack pseudo`` writes from the final points
file (later clicks on the next frames still move a frame's prior and smoothing).

Usage::

    .venv/bin/python bench/annotate_latency.py [--frames 40] [--start 1] [--every 1] [--noise 0]

Skips with a message (exit 0) when ../shared/data/PETS09-S2L1 is absent.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import platform
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "PETS09-S2L1"
TARGET_P95_MS = 300.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """One keep-alive HTTP connection, JSON in and out."""

    def __init__(self, port: int):
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)

    def call(self, method: str, path: str, body: dict | None = None) -> dict:
        data = None if body is None else json.dumps(body)
        headers = {} if body is None else {"Content-Type": "application/json"}
        self.conn.request(method, path, body=data, headers=headers)
        r = self.conn.getresponse()
        out = json.loads(r.read() or b"{}")
        if r.status != 200:
            raise RuntimeError(f"{method} {path}: {r.status} {out}")
        return out


def summary(ms: list[float]) -> dict:
    a = np.asarray(ms, float)
    return {"n": len(a), "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max()), "mean": float(a.mean())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="the PETS09-S2L1 sequence folder")
    ap.add_argument("--frames", type=int, default=40, help="frames to label (default 40)")
    ap.add_argument("--start", type=int, default=1, help="first frame (default 1)")
    ap.add_argument("--every", type=int, default=1, help="keyframe step K (default 1)")
    ap.add_argument("--noise", type=float, default=0.0, help="click noise std, pixels per axis (default 0)")
    ap.add_argument("--window", type=int, default=10, help="the preview's TFP window, frames each side")
    ap.add_argument("--prefill", action="store_true",
                    help="start with the clicks of the frames before --start already in the points file "
                         "(as late in a sequence: a larger file to rewrite on every change)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="also write the figures as JSON here")
    args = ap.parse_args(argv)

    if not Path(args.data).is_dir():
        print(f"skipped: {args.data} is absent (the PETS09-S2L1 frames live in ../shared/data)")
        return 0
    try:
        import uvicorn
    except ImportError:
        print("skipped: pstrack annotate needs the 'annotate' extra (pip install -e '.[annotate]')")
        return 0
    import cv2

    from pstrack.annotate.app import Session, create_app
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import open_sequence
    from pstrack.labels.points import synthesize_points

    cv2.setNumThreads(1)
    seq = open_sequence(args.data)
    gt = read_gt(seq)
    clicks = synthesize_points(gt, seq.width, seq.height, args.noise, np.random.default_rng(args.seed))
    frames = [k for k in range(args.start, args.start + args.frames, args.every) if seq.has_frame(k)]

    # removed when the script ends, whether it finishes or fails
    scratch = tempfile.TemporaryDirectory(prefix="annotate-latency-")
    work = Path(scratch.name)
    if args.prefill:
        from pstrack.labels.points import points_path, write_points

        write_points(points_path(work / "points", seq.name), clicks.select(clicks.frame < args.start))
    t0 = time.perf_counter()
    session = Session(args.data, work / "points", every=args.every, window=args.window)
    session.previews[seq.name].warm()
    setup_s = time.perf_counter() - t0
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(session), host="127.0.0.1", port=port,
                                           log_level="warning", lifespan="off"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline:
            raise SystemExit("uvicorn did not start within 20 s")
        time.sleep(0.05)

    c = Client(port)
    base = f"/api/seqs/{seq.name}"
    click_ms, compute_ms, segmented, first_on_frame, parts = [], [], [], [], []
    seen: dict[int, dict] = {}          # frame -> id -> the preview box shown when leaving the frame
    again: dict[int, dict] = {}         # the same, recomputed after the last click
    try:
        c.call("GET", f"{base}/preview/{frames[0]}")          # the page's first preview (nothing yet)
        for k in frames:
            c.call("POST", f"{base}/preplace", {"frame": k, "client": "bench"})
            c.call("GET", f"{base}/frame/{k}")
            c.call("GET", f"{base}/preview/{k}")
            here = clicks.in_frame(k)
            for n, (tid, (x, y)) in enumerate(zip(here.id, here.xy)):
                t = time.perf_counter()
                c.call("POST", f"{base}/point", {"frame": k, "id": int(tid), "x": float(x), "y": float(y),
                                                 "client": "bench"})
                t1 = time.perf_counter()
                c.call("GET", f"{base}/frame/{k}")
                t2 = time.perf_counter()
                p = c.call("GET", f"{base}/preview/{k}")
                t3 = time.perf_counter()
                ms = (t3 - t) * 1000
                parts.append(((t1 - t) * 1000, (t2 - t1) * 1000, (t3 - t2) * 1000))
                assert any(b["id"] == int(tid) for b in p["boxes"]), "the clicked object has no preview box"
                click_ms.append(ms)
                compute_ms.append(p["ms"])
                segmented.append(p["segmented"])
                if n == 0:
                    first_on_frame.append(ms)
            seen[k] = {b["id"]: b for b in p["boxes"]} if len(here) else {}
        # the previews again, once every frame is labelled (same points as the final run)
        for k in frames:
            p = c.call("GET", f"{base}/preview/{k}")
            again[k] = {b["id"]: b for b in p["boxes"]}
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        session.close()

    # what the preview showed against what `pstrack pseudo` writes from the final points file
    from pstrack.boxes import iou_pairs, xywh_to_xyxy
    from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label

    pseudo_label(PseudoConfig(data=args.data, points=str(work / "points"), out=str(work / "pseudo")),
                 progress=False)
    final = read_pseudo(pseudo_path(work / "pseudo", seq.name))

    def agreement(previews: dict) -> np.ndarray:
        a, b = [], []
        for f, i, xywh in zip(final.frame, final.id, final.xywh):
            shown = previews.get(int(f), {}).get(int(i))
            if shown is not None:
                a.append([shown["x"], shown["y"], shown["w"], shown["h"]])
                b.append(xywh)
        return iou_pairs(xywh_to_xyxy(np.asarray(a, np.float32)), xywh_to_xyxy(np.asarray(b, np.float32)))

    agree, agree_end = agreement(seen), agreement(again)

    s, comp = summary(click_ms), summary(compute_ms)
    machine = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()}
    n_file = session.stores[seq.name].stats()["points"]
    print(f"pstrack annotate latency on {seq.name}: frames {frames[0]}-{frames[-1]} every {args.every}"
          f"{f' (after {int(np.sum(clicks.frame < args.start))} prefilled clicks)' if args.prefill else ''}, "
          f"click noise {args.noise:g} px, preview window +-{args.window} frames; setup "
          f"(open, median background) {setup_s:.1f} s; {n_file} points in the file at the end; "
          f"{machine['cpus']} CPUs, {machine['platform']}")
    print(f"click -> preview box: {s['n']} clicks, median {s['median']:.0f} ms, p95 {s['p95']:.0f} ms, "
          f"max {s['max']:.0f} ms (target p95 <= {TARGET_P95_MS:.0f} ms: "
          f"{'met' if s['p95'] <= TARGET_P95_MS else 'NOT met'})")
    print(f"  first click on a frame: median {np.median(first_on_frame):.0f} ms, "
          f"p95 {np.percentile(first_on_frame, 95):.0f} ms")
    med = np.median(np.asarray(parts), axis=0)
    print(f"  medians of the three requests: POST point (saved) {med[0]:.0f} ms, GET frame {med[1]:.0f} ms, "
          f"GET preview {med[2]:.0f} ms")
    print(f"  preview compute on the server: median {comp['median']:.0f} ms, p95 {comp['p95']:.0f} ms; "
          f"prompts segmented per preview: median {np.median(segmented):.0f}, max {max(segmented)}")
    for what, v in (("shown on leaving each frame (later frames not yet clicked)", agree),
                    ("recomputed after the last click (same points)", agree_end)):
        print(f"  preview {what} vs pstrack pseudo on the final points: {len(v)} boxes, IoU median "
              f"{np.median(v):.3f}, mean {v.mean():.3f}, >= 0.9: {np.mean(v >= 0.9):.0%}")
    if args.out:
        from pstrack.fsutil import atomic_write_text

        atomic_write_text(args.out, json.dumps({"args": vars(args), "click_ms": s, "compute_ms": comp,
                                                "first_click_ms": summary(first_on_frame),
                                                "preview_vs_pseudo_iou": summary(agree.tolist()),
                                                "preview_end_vs_pseudo_iou": summary(agree_end.tolist()),
                                                "setup_s": setup_s, "machine": machine}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
