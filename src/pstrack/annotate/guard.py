"""Who may call the annotation server: this machine's browser, on the address it was given.

A page of another site cannot drive the server:

- **Host**: a request whose ``Host`` header is not one of the names the server was started
  for (``127.0.0.1``, ``localhost``, ``[::1]`` and the ``--host`` / ``--allow-host`` names,
  each with the server's port) is refused with 403. A site that rebinds its own domain to
  127.0.0.1 (DNS rebinding) sends its own name there, so it can neither read nor change labels;
- **Origin**: a request whose ``Origin`` header names another site (or ``null``) is refused;
- **token**: when the server has one (``pstrack annotate`` makes a random one and prints the
  address with ``?token=...``), every request must carry it, as that query parameter, the
  ``X-Pstrack-Token`` header or the cookie the server sets on the first page it serves
  (``HttpOnly``, ``SameSite=Strict``: a request sent by another site's page does not carry it);
- **size**: a request body over :data:`MAX_BODY_BYTES` is refused with 413.
"""

from __future__ import annotations

import hashlib
import hmac
from urllib.parse import urlsplit

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
MAX_BODY_BYTES = 64 * 1024
TOKEN_HEADER = "x-pstrack-token"


def _host_name(host: str) -> str:
    """``::1`` -> ``[::1]`` (the form a Host header spells an IPv6 address in), lower case."""
    host = host.strip().lower()
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def split_host(value: str) -> tuple[str, int | None]:
    """``name[:port]`` of a Host header -> ``(name, port)``; the port is ``None`` when absent
    and ``-1`` when it is not a number."""
    value = value.strip().lower()
    if value.startswith("["):
        end = value.find("]")
        name, rest = value[: end + 1], value[end + 1:]
    else:
        name, _, port = value.partition(":")
        rest = f":{port}" if _ else ""
    if not rest:
        return name, None
    port = rest[1:]
    return name, int(port) if rest.startswith(":") and port.isdigit() else -1


class Guard:
    """The ``http`` middleware of the annotation app (see the module docstring).

    Args:
        hosts: host names accepted besides the loopback ones (the address the server listens
            on, other names it is reached by).
        port: the port the server listens on; ``None`` accepts any port (an app served by
            someone else's server).
        token: the token every request must carry, or ``None`` for none.
    """

    def __init__(self, hosts=(), port: int | None = None, token: str | None = None):
        self.names = {_host_name(h) for h in (*LOOPBACK_NAMES, *hosts) if h}
        self.port = port
        self.token = token or None
        self.cookie = (f"pstrack_annotate_{hashlib.sha256(self.token.encode()).hexdigest()[:12]}"
                       if self.token else None)

    def host_ok(self, value: str | None) -> bool:
        """Whether a ``Host`` header (``name[:port]``) names this server."""
        if not value:
            return False
        name, port = split_host(value)
        if name not in self.names:
            return False
        if self.port is None:
            return port != -1
        return port == self.port or (port is None and self.port == 80)

    def origin_ok(self, origin: str | None) -> bool:
        """Whether an ``Origin`` header is absent or this server itself."""
        if origin is None:
            return True
        parts = urlsplit(origin)
        return parts.scheme in ("http", "https") and self.host_ok(parts.netloc)

    def token_ok(self, request) -> bool:
        if self.token is None:
            return True
        given = (request.query_params.get("token") or request.headers.get(TOKEN_HEADER)
                 or request.cookies.get(self.cookie) or "")
        return hmac.compare_digest(given.encode(), self.token.encode())

    async def __call__(self, request, call_next):
        from fastapi.responses import JSONResponse

        def refuse(status: int, message: str):
            return JSONResponse({"detail": message}, status_code=status)

        host = request.headers.get("host")
        if not self.host_ok(host):
            return refuse(403, f"Host {host!r} is not this server's name: open the address pstrack "
                               "annotate printed (other names: --allow-host)")
        if not self.origin_ok(request.headers.get("origin")):
            return refuse(403, f"requests from {request.headers.get('origin')!r} are not accepted "
                               "(only from the page this server serves)")
        length = request.headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY_BYTES):
            return refuse(413, f"request body over {MAX_BODY_BYTES} bytes")
        if not self.token_ok(request):
            return refuse(403, "missing or wrong token: open the address pstrack annotate printed "
                               "(it ends with ?token=...)")
        response = await call_next(request)
        if self.token is not None and request.query_params.get("token"):
            response.set_cookie(self.cookie, self.token, httponly=True, samesite="strict", path="/")
        return response
