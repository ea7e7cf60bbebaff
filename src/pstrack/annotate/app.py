"""The FastAPI app of ``pstrack annotate``: the page (``static/``) and its JSON API.

Every change is one ``POST`` naming a sequence, a frame and (mostly) a track id; the
reply comes after the change is on disk (:mod:`pstrack.annotate.store`). Routes (``{s}``
a sequence name, frames 1-based, coordinates pixels):

- ``GET /api/sequences``: names, sizes, frame ranges, keyframe step;
- ``GET /api/seqs/{s}/image/{k}``: frame ``k`` as JPEG;
- ``GET /api/seqs/{s}/frame/{k}``: its points (``kind`` click / motion / fill), not-visible
  ids, flags, trails of the last frames, ids, counters;
- ``GET /api/seqs/{s}/preview/{k}``: TFP pseudo boxes of frame ``k`` with ``S_joint``;
- ``GET /api/seqs/{s}/changes?since=REV``: frames changed since a revision (other tabs);
- ``POST /api/seqs/{s}/point`` ``{frame, id, x, y}``, ``/delete`` ``{frame, id}``,
  ``/hidden`` ``{frame, id, hidden}``, ``/preplace`` ``{frame}``, ``/accept`` ``{frame}``,
  ``/flag`` ``{frame, id, flagged, box, score, note}``, ``/undo`` ``{}``; each body may carry
  ``client`` (the tab's id, for its own undo history).

Bad input answers 400 with ``{"detail": message}``; a refused undo 409. (No ``from __future__ import annotations`` here: FastAPI reads the
routes' ``Annotated[..., Body()]`` parameters, whose names exist only inside :func:`create_app`.)
"""

from pathlib import Path
from typing import Annotated

from pstrack.errors import PstrackError

STATIC = Path(__file__).resolve().parent / "static"


def _require_extra():
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as exc:
        raise PstrackError(f"pstrack annotate needs the optional packages: pip install 'pstrack[annotate]' "
                           f"({exc})") from None


class Session:
    """The sequences one server annotates: a store and a preview per sequence.

    Args:
        data: dataset root or one sequence (any layout of
            :func:`~pstrack.data.sequence.find_sequences`).
        points_dir: the points folder (read and written).
        every: keyframe step K; method, tau, max_gap: the propagation of the fills.
        split: dataset split.
        preview: build the TFP preview (tests may turn it off).
        window: frames on each side of the current one that the preview's TFP sees.
    """

    def __init__(self, data, points_dir, every: int = 1, method: str = "linear", split: str | None = None,
                 preview: bool = True, window: int = 10, tau: float | None = None,
                 max_gap: int | None = None, clock=None):
        from pstrack.annotate.store import FolderLock, SequenceStore
        from pstrack.data.sequence import find_sequences
        from pstrack.motion.fill import DEFAULT_TAU

        self.points_dir = Path(points_dir)
        self.every = int(every)
        self.seqs = {s.name: s for s in find_sequences(data, split=split)}
        self._lock = FolderLock(self.points_dir)
        self.stores: dict[str, SequenceStore] = {}
        self.previews = {}
        try:
            for name, seq in self.seqs.items():
                kw = {} if clock is None else {"clock": clock}
                self.stores[name] = SequenceStore(
                    name, seq.width, seq.height, seq.frame_numbers, self.points_dir, every=self.every,
                    method=method, tau=DEFAULT_TAU if tau is None else tau, max_gap=max_gap,
                    frames_fn=seq.frame, **kw)
                if preview:
                    from pstrack.annotate.preview import FramePreview

                    self.previews[name] = FramePreview(seq, window=window)
        except BaseException:
            self._lock.release()
            raise

    def close(self) -> None:
        """Release the points folder (another server may open it)."""
        self._lock.release()

    def store(self, name: str):
        if name not in self.stores:
            raise PstrackError(f"no sequence '{name}' (known: {', '.join(self.stores)})")
        return self.stores[name]


def create_app(session: Session):
    """The FastAPI app serving ``session`` (see the module docstring)."""
    _require_extra()
    from fastapi import Body, FastAPI, HTTPException, Request
    from fastapi.responses import FileResponse, JSONResponse, Response
    from fastapi.staticfiles import StaticFiles

    from pstrack.annotate.store import ConflictError

    app = FastAPI(title="pstrack annotate", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.session = session
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.exception_handler(ConflictError)
    async def _conflict(request: Request, exc: ConflictError):
        return JSONResponse({"detail": str(exc)}, status_code=409)

    @app.exception_handler(PstrackError)
    async def _bad(request: Request, exc: PstrackError):
        return JSONResponse({"detail": str(exc)}, status_code=400)

    def need(body: dict, *keys):
        missing = [k for k in keys if k not in body]
        if missing:
            raise PstrackError(f"request body lacks {', '.join(missing)}")
        return [body[k] for k in keys]

    def as_int(v, what: str) -> int:
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise PstrackError(f"{what} must be an integer (got {v!r})") from None
        if f != int(f):
            raise PstrackError(f"{what} must be an integer (got {v!r})")
        return int(f)

    @app.get("/")
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/api/sequences")
    def sequences():
        out = []
        for name, seq in session.seqs.items():
            frames = seq.frame_numbers
            out.append({"name": name, "width": seq.width, "height": seq.height,
                        "first": frames[0] if frames else 0, "last": frames[-1] if frames else 0,
                        "frames": len(frames), "every": session.every,
                        "preview": name in session.previews,
                        "points_file": str(session.stores[name].points_file)})
        return {"sequences": out}

    @app.get("/api/seqs/{name}/image/{k}")
    def image(name: str, k: int):
        import cv2

        store = session.store(name)
        store.check_frame(k)
        rgb = session.seqs[name].frame(k)
        ok, buf = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
        if not ok:
            raise HTTPException(500, "JPEG encoding failed")
        return Response(buf.tobytes(), media_type="image/jpeg", headers={"Cache-Control": "max-age=3600"})

    @app.get("/api/seqs/{name}/frame/{k}")
    def frame(name: str, k: int, trail: int = 5):
        return session.store(name).frame_state(k, max(0, min(trail, 50)))

    @app.get("/api/seqs/{name}/preview/{k}")
    def preview(name: str, k: int):
        store = session.store(name)
        store.check_frame(k)
        if name not in session.previews:
            return {"frame": k, "boxes": [], "ms": 0.0, "segmented": 0, "off": True}
        out = session.previews[name].boxes(store.table(), k)
        flagged = {i for f, i in store.flags if f == k}
        for b in out["boxes"]:
            b["flagged"] = b["id"] in flagged
        return out

    @app.get("/api/seqs/{name}/changes")
    def changes(name: str, since: int = 0):
        store = session.store(name)
        return {"rev": store.rev, "frames": store.changed_since(since)}

    @app.get("/api/seqs/{name}/stats")
    def stats(name: str):
        return session.store(name).stats()

    @app.post("/api/seqs/{name}/point")
    def point(name: str, body: Annotated[dict, Body()]):
        f, i, x, y = need(body, "frame", "id", "x", "y")
        return session.store(name).set_point(as_int(f, "frame"), as_int(i, "id"), x, y, str(body.get("client", "")))

    @app.post("/api/seqs/{name}/delete")
    def delete(name: str, body: Annotated[dict, Body()]):
        f, i = need(body, "frame", "id")
        return session.store(name).delete_point(as_int(f, "frame"), as_int(i, "id"), str(body.get("client", "")))

    @app.post("/api/seqs/{name}/hidden")
    def hidden(name: str, body: Annotated[dict, Body()]):
        f, i = need(body, "frame", "id")
        return session.store(name).set_hidden(as_int(f, "frame"), as_int(i, "id"), bool(body.get("hidden", True)),
                                              str(body.get("client", "")))

    @app.post("/api/seqs/{name}/preplace")
    def preplace(name: str, body: Annotated[dict, Body()]):
        (f,) = need(body, "frame")
        return session.store(name).preplace(as_int(f, "frame"), str(body.get("client", "")))

    @app.post("/api/seqs/{name}/accept")
    def accept(name: str, body: Annotated[dict, Body()]):
        (f,) = need(body, "frame")
        return session.store(name).accept(as_int(f, "frame"), str(body.get("client", "")))

    @app.post("/api/seqs/{name}/flag")
    def flag(name: str, body: Annotated[dict, Body()]):
        f, i = need(body, "frame", "id")
        return session.store(name).set_flag(as_int(f, "frame"), as_int(i, "id"), bool(body.get("flagged", True)),
                                            body.get("box"), body.get("score"), str(body.get("note", "")),
                                            str(body.get("client", "")))

    @app.post("/api/seqs/{name}/undo")
    def undo(name: str, body: Annotated[dict | None, Body()] = None):
        return session.store(name).undo(str((body or {}).get("client", "")))

    return app
