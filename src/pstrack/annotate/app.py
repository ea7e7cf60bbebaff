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

A body or parameter of the wrong type or out of range (:mod:`pstrack.annotate.bodies`)
answers 422, a frame without image, a point outside it or an unknown sequence 400, each with
``{"detail": one line}``; a refused undo 409; a request from elsewhere 403
(:mod:`pstrack.annotate.guard`). (No ``from __future__ import annotations`` here: FastAPI
reads the routes' annotations.)
"""

from pathlib import Path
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
        from pstrack.folder_kind import check_folder_kind, mark_folder
        from pstrack.motion.fill import DEFAULT_TAU

        self.points_dir = Path(points_dir)
        self.every = int(every)
        self.seqs = {s.name: s for s in find_sequences(data, split=split)}
        check_folder_kind(self.points_dir, "points", "--points")
        self._lock = FolderLock(self.points_dir)
        mark_folder(self.points_dir, "points")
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


def create_app(session: Session, hosts=(), port: int | None = None, token: str | None = None):
    """The FastAPI app serving ``session`` (see the module docstring).

    Who may call it (:mod:`pstrack.annotate.guard`): a request whose ``Host`` header is not
    ``127.0.0.1``, ``localhost``, ``[::1]`` or one of ``hosts`` (with ``port``, when given)
    gets 403, as does one whose ``Origin`` is another site; with a ``token`` every request
    must carry it (``?token=`` once, then the cookie the page gets). Request bodies are
    typed (:mod:`pstrack.annotate.bodies`): a wrong type or a value out of range is 422 with
    a one-line ``detail``."""
    _require_extra()
    from fastapi import FastAPI, HTTPException, Request
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import FileResponse, JSONResponse, Response
    from fastapi.staticfiles import StaticFiles

    from pstrack.annotate import bodies
    from pstrack.annotate.guard import Guard
    from pstrack.annotate.store import ConflictError

    app = FastAPI(title="pstrack annotate", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.session = session
    guard = Guard(hosts, port, token)
    app.middleware("http")(guard)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.exception_handler(ConflictError)
    async def _conflict(request: Request, exc: ConflictError):
        return JSONResponse({"detail": str(exc)}, status_code=409)

    @app.exception_handler(PstrackError)
    async def _bad(request: Request, exc: PstrackError):
        return JSONResponse({"detail": str(exc)}, status_code=400)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": bodies.describe(exc.errors())}, status_code=422)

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
    def image(name: str, k: bodies.Frame):
        import cv2

        store = session.store(name)
        store.check_frame(k)
        rgb = session.seqs[name].frame(k)
        ok, buf = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
        if not ok:
            raise HTTPException(500, "JPEG encoding failed")
        return Response(buf.tobytes(), media_type="image/jpeg", headers={"Cache-Control": "max-age=3600"})

    @app.get("/api/seqs/{name}/frame/{k}")
    def frame(name: str, k: bodies.Frame, trail: bodies.Trail = 5):
        return session.store(name).frame_state(k, trail)

    @app.get("/api/seqs/{name}/preview/{k}")
    def preview(name: str, k: bodies.Frame):
        store = session.store(name)
        store.check_frame(k)
        if name not in session.previews:
            return {"frame": k, "boxes": [], "ms": 0.0, "segmented": 0, "off": True}
        out = session.previews[name].boxes(store.table(), k, store.drawn())
        flagged = {i for f, i in store.flags if f == k}
        for b in out["boxes"]:
            b["flagged"] = b["id"] in flagged
        return out

    @app.get("/api/seqs/{name}/changes")
    def changes(name: str, since: bodies.Rev = 0):
        store = session.store(name)
        return {"rev": store.rev, "frames": store.changed_since(since)}

    @app.get("/api/seqs/{name}/stats")
    def stats(name: str):
        return session.store(name).stats()

    @app.post("/api/seqs/{name}/point")
    def point(name: str, body: bodies.PointBody):
        return session.store(name).set_point(body.frame, body.id, body.x, body.y, body.client)

    @app.post("/api/seqs/{name}/box")
    def box(name: str, body: bodies.BoxBody):
        return session.store(name).set_box(body.frame, body.id, body.box, body.client)

    @app.post("/api/seqs/{name}/delete")
    def delete(name: str, body: bodies.TrackBody):
        return session.store(name).delete_point(body.frame, body.id, body.client)

    @app.post("/api/seqs/{name}/hidden")
    def hidden(name: str, body: bodies.HiddenBody):
        return session.store(name).set_hidden(body.frame, body.id, body.hidden, body.client)

    @app.post("/api/seqs/{name}/preplace")
    def preplace(name: str, body: bodies.FrameBody):
        return session.store(name).preplace(body.frame, body.client)

    @app.post("/api/seqs/{name}/accept")
    def accept(name: str, body: bodies.FrameBody):
        return session.store(name).accept(body.frame, body.client)

    @app.post("/api/seqs/{name}/flag")
    def flag(name: str, body: bodies.FlagBody):
        return session.store(name).set_flag(body.frame, body.id, body.flagged, body.box, body.score,
                                            body.note, body.client)

    @app.post("/api/seqs/{name}/undo")
    def undo(name: str, body: bodies.UndoBody | None = None):
        return session.store(name).undo(body.client if body is not None else "")

    return app
