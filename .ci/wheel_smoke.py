"""Smoke of an installed (non-editable) pstrack wheel, run by .ci/run in a clean venv.

Usage: ``VENV/bin/python .ci/wheel_smoke.py WORKDIR``, where VENV holds the wheel installed with
the ``annotate`` extra and WORKDIR is an empty scratch folder. It checks what an editable
install hides: every subcommand's help, ``synth``, ``points`` and ``pseudo`` on a tiny
sequence, and the annotation page served with its script and style sheet (the files shipped as
package data). Exit 0 when everything answered as expected; otherwise the first failure.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import urljoin, urlsplit

BIN = Path(sys.executable).parent
PSTRACK = str(BIN / "pstrack")


def run(*args: str) -> str:
    """Run ``pstrack ARGS``; its stdout, or exit with what it printed."""
    done = subprocess.run([PSTRACK, *args], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"wheel smoke: pstrack {' '.join(args)} exited {done.returncode}:\n{done.stdout}\n{done.stderr}")
    return done.stdout


def subcommands() -> list[str]:
    """The subcommand names ``pstrack --help`` lists."""
    text = run("--help")
    block = text.split("COMMAND", 2)[-1]
    return re.findall(r"^\s{4}([a-z][a-z-]+)", block, flags=re.M)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fetch(url: str) -> tuple[int, str, str]:
    """GET ``url``: (status, content type, body)."""
    with urllib.request.urlopen(url, timeout=30) as reply:
        return reply.status, reply.headers.get("content-type", ""), reply.read().decode("utf-8", "replace")


def fetch_when_up(url: str, server: subprocess.Popen, wait_s: float = 60.0) -> tuple[int, str, str]:
    """``fetch(url)`` once the server listens (it prints its address a moment before)."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return fetch(url)
        except urllib.error.URLError:
            if server.poll() is not None or time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def check_annotate(data: Path, clicks: Path) -> None:
    """Serve the annotation page, fetch it and every script and style sheet it links."""
    port = free_port()
    server = subprocess.Popen([PSTRACK, "annotate", "--data", str(data), "--points", str(clicks),
                               "--port", str(port), "--no-preview"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        deadline = time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = server.stdout.readline()
            if not line and server.poll() is not None:
                sys.exit(f"wheel smoke: pstrack annotate stopped (exit {server.returncode})")
            found = re.search(r"http://\S+", line)
            url = found.group(0).rstrip(").,") if found else None
        if url is None:
            sys.exit("wheel smoke: pstrack annotate printed no URL in 120 s")
        status, kind, page = fetch_when_up(url, server)
        assets = re.findall(r'(?:src|href)="([^"]+\.(?:js|css))"', page)
        if status != 200 or "html" not in kind or not any(a.endswith(".js") for a in assets):
            sys.exit(f"wheel smoke: the annotation page at {url} is not the page with its script ({status}, {kind})")
        query = urlsplit(url).query
        for asset in assets:
            target = urljoin(url, asset)
            if query and "?" not in target:
                target = f"{target}?{query}"
            status, kind, body = fetch(target)
            if status != 200 or not body.strip():
                sys.exit(f"wheel smoke: {target} answered {status} with {len(body)} characters")
        print(f"wheel smoke: annotation page and {len(assets)} linked files served")
    finally:
        server.terminate()
        server.wait(timeout=30)


def main() -> int:
    work = Path(sys.argv[1]).resolve()
    work.mkdir(parents=True, exist_ok=True)
    os.chdir(work)                        # nothing of the source tree is on the path here
    import pstrack

    if "site-packages" not in pstrack.__file__:
        sys.exit(f"wheel smoke: pstrack is imported from {pstrack.__file__}, not an installed wheel")
    names = subcommands()
    if len(names) < 10:
        sys.exit(f"wheel smoke: pstrack --help lists only {names}")
    for name in names:
        run(name, "--help")
    print(f"wheel smoke: --help of {len(names)} subcommands")
    data, clicks, pseudo = work / "data", work / "points", work / "pseudo"
    run("synth", "--out", str(data), "--seqs", "1", "--frames", "12", "--objects", "3")
    run("points", "--data", str(data), "--out", str(clicks))
    run("pseudo", "--data", str(data), "--points", str(clicks), "--out", str(pseudo))
    written = sorted(p.name for p in pseudo.glob("*.txt"))
    if not written:
        sys.exit("wheel smoke: pstrack pseudo wrote no pseudo-box file")
    print(f"wheel smoke: synth, points, pseudo -> {written}")
    check_annotate(data, work / "clicks")
    print("wheel smoke: passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
