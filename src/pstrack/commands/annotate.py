"""``pstrack annotate``: label sequences with clicks in a local web page (issue 19).

Serves the page on ``http://127.0.0.1:PORT/?token=...`` (loopback only unless ``--host`` says
otherwise; a random token per start, see :mod:`pstrack.annotate.guard` for what is served to
whom) and writes ``<points>/<sequence>.txt`` (``frame,id,x,y[,conf]``, the points
format every pstrack command reads) on every change; see :mod:`pstrack.annotate.store`
for the files and the rules of several tabs. Needs ``pip install 'pstrack[annotate]'``.

Python: :func:`serve` (blocks), or :class:`pstrack.annotate.app.Session` plus
:func:`pstrack.annotate.app.create_app` for an ASGI app of one's own.
"""

from __future__ import annotations

import argparse
import ipaddress
import secrets
import socket

from pstrack.errors import PstrackError, warn
from pstrack.labels.propagate import METHODS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="one sequence (folder, video, image folder) or a dataset root")
    p.add_argument("--points", required=True,
                   help="points folder: <sequence>.txt are read if present and written on every change")
    p.add_argument("--every", type=int, default=1,
                   help="keyframe mode: step K frames; the frames between are filled by propagation (default 1)")
    p.add_argument("--method", choices=METHODS, default="linear",
                   help="propagation of the frames between keyframes (default linear, as pstrack propagate)")
    p.add_argument("--split", default=None, help="dataset split to use (e.g. train)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="a further host name the page may be opened by (e.g. this machine's name when "
                        "--host is not loopback); repeatable. Requests naming any other Host are refused")
    p.add_argument("--no-token", dest="token", action="store_false",
                   help="serve without the random token the printed address carries (any program on "
                        "this machine may then change the labels)")
    p.add_argument("--window", type=int, default=10,
                   help="frames on each side of the current one that the TFP preview sees (default 10; 20 agrees better with pstrack pseudo at about twice the compute)")
    p.add_argument("--no-preview", dest="preview", action="store_false", help="no live pseudo boxes")


def _check_port(host: str, port: int) -> None:
    if not 0 < port < 65536:
        raise PstrackError(f"--port must be in 1-65535 (got {port})")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise PstrackError(f"cannot listen on {host}:{port} ({exc.strerror}); pick another --port "
                               "or --host") from None


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve(data, points, every: int = 1, method: str = "linear", split: str | None = None,
          host: str = "127.0.0.1", port: int = 8000, window: int = 10, preview: bool = True,
          allow_hosts=(), token: bool | str = True) -> dict:
    """Serve the annotation page until interrupted; returns each sequence's counters
    (:meth:`~pstrack.annotate.store.SequenceStore.stats`).

    Only requests naming this server (``Host`` ``127.0.0.1``, ``localhost``, ``[::1]``,
    ``host`` or one of ``allow_hosts``, with ``port``) are served (:mod:`pstrack.annotate.guard`);
    ``token``: ``True`` makes a random one (the printed address carries it), a string is
    that token, ``False`` none."""
    from pstrack.annotate.app import Session, _require_extra, create_app

    _require_extra()
    import uvicorn

    if every < 1:
        raise PstrackError(f"--every must be >= 1 (got {every})")
    _check_port(host, port)
    if not _is_loopback(host):
        warn(f"listening on {host}: anyone who can reach this machine can read the frames and edit the labels")
    session = Session(data, points, every=every, method=method, split=split, preview=preview, window=window)
    try:
        if session.previews:          # the first sequence's motion cue now, the others' on first use
            next(iter(session.previews.values())).warm()
        shown = f"[{host}]" if ":" in host else host
        secret = secrets.token_urlsafe(16) if token is True else (token or None)
        query = f"?token={secret}" if secret else ""
        print(f"pstrack annotate: http://{shown}:{port}/{query}  ({len(session.seqs)} sequence(s); points -> "
              f"{session.points_dir}; Ctrl-C stops)", flush=True)
        app = create_app(session, hosts=(host, *allow_hosts), port=port, token=secret)
        uvicorn.run(app, host=host, port=port, log_level="warning")
    finally:
        session.close()
    return {name: s.stats() for name, s in session.stores.items()}


def run(args: argparse.Namespace) -> int:
    stats = serve(args.data, args.points, args.every, args.method, args.split, args.host, args.port,
                  args.window, args.preview, args.allow_host, args.token)
    for name, s in stats.items():
        c = s["cost"]
        print(f"{name}: {s['clicks']} clicks, {s['points']} points, {s['objects']} objects, "
              f"{s['frames_done']}/{s['frames']} frames, {s['seconds']:.0f} s spent; clicks at 0.7-0.9 s = "
              f"{c['point_hours_low'] * 60:.1f}-{c['point_hours_high'] * 60:.1f} min, versus "
              f"{c['boxes']} boxes x 7-10 s = {c['box_hours_low'] * 60:.1f}-{c['box_hours_high'] * 60:.1f} min")
    return 0
