"""The console's guards: who may drive the robot, and what a request may carry.

:class:`Guard` (ASGI middleware, in front of every request):

* **Host** (no token): the ``Host`` header must be a loopback name, so a page that rebinds its DNS
  name to 127.0.0.1 gets nothing (403).
* **Token** (with one): ``Authorization: Bearer T`` or the cookie :data:`TOKEN_COOKIE`, compared in
  constant time (401 otherwise). A token in the query string (``/?token=T``, the address printed
  for the operator) is never used to authorise the request that carries it: a GET with the right
  one is answered with a redirect (303) to the same address without it, setting the cookie
  (HttpOnly, SameSite=Strict, Secure over TLS), so the token does not stay in the address bar,
  the history or a log line.
* **Body**: at most :data:`MAX_BODY` bytes (413); a JSON body must parse, without ``NaN``,
  ``Infinity``, numbers that overflow a double or digits without end, and not nested without end
  (422), before FastAPI sees it.
* **Internal errors**: an exception no handler answered is logged and becomes one JSON answer
  (``500``) instead of a dropped connection; none is expected (the API tests look for them).
* Every answer carries ``X-Content-Type-Options: nosniff``, ``X-Frame-Options: DENY``,
  ``Referrer-Policy: no-referrer`` and ``Cache-Control: no-store`` (unless it has its own).

:func:`require_write` (a dependency of every state-changing route but STOP): a request whose
``Origin`` is present and not the console's own (``null`` included: sandboxed frames, ``file://``
pages) is refused (403), and the request must carry :data:`WRITE_HEADER` ``: 1``, which no page of
another origin can send without a CORS preflight that the console never grants (so form posts and
``no-cors`` fetches cannot forge a write). STOP stays open to any client that passes the Guard: a
foot pedal sends no Origin, and stopping is always safe.

:class:`RedactToken` keeps the token out of uvicorn's access log.
"""

from __future__ import annotations

import hmac
import json
import logging
import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from fastapi import HTTPException, Request

TOKEN_COOKIE = "knitcap_token"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]", "::1")
MAX_BODY = 1 << 20
"""The largest request body, 1 MiB (a head file with its fit record is a few kB)."""
MAX_DIGITS = 400
"""The longest run of digits a JSON number may have (a double has 17 significant ones)."""
WRITE_HEADER = "X-Knitcap-Request"
"""The header every write but STOP carries (value ``1``); the page sends it."""
WRITE_HEADER_PARAMETER = {
    "name": WRITE_HEADER,
    "in": "header",
    "required": True,
    "description": "must be 1: a write of the console's page or of a client that is not a web page "
    "(no cross-origin page can send it)",
    "schema": {"type": "string", "enum": ["1"]},
}
"""The OpenAPI parameter of :data:`WRITE_HEADER` (documented on every write but STOP)."""
SECURITY_HEADERS = (
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
)

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
log = logging.getLogger("knitcap.console")


def host_only(host: str) -> str:
    """The host name of a ``Host`` header (without the port; IPv6 in brackets)."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[: host.find("]") + 1]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def _origin_of(scheme: str, host: str) -> tuple[str, str, int] | None:
    """(scheme, host name, port) of the console as the request's Host header names it."""
    try:
        parts = urlsplit(f"{scheme}://{host}")
        port = parts.port
    except ValueError:
        return None
    return (scheme, (parts.hostname or "").lower(), port or (443 if scheme == "https" else 80))


def same_origin(origin: str, scheme: str, host: str) -> bool:
    """Whether the ``Origin`` header names the console itself (``scheme://Host``)."""
    try:
        parts = urlsplit(origin.strip())
        port = parts.port
    except ValueError:
        return False
    if parts.scheme not in ("http", "https") or parts.path not in ("", "/"):
        return False
    given = (parts.scheme, (parts.hostname or "").lower(), port or (443 if parts.scheme == "https" else 80))
    return given == _origin_of(scheme, host)


def require_write(request: Request) -> None:
    """FastAPI dependency of every write but STOP (module docstring): 403 unless the Origin is
    absent or the console's own and :data:`WRITE_HEADER` is ``1``."""
    origin = request.headers.get("origin")
    host = request.headers.get("host", "")
    if origin is not None and not same_origin(origin, request.url.scheme, host):
        raise HTTPException(
            403, f"cross-origin request from {origin!r} refused: only STOP is open to other origins"
        )
    if request.headers.get(WRITE_HEADER) != "1":
        raise HTTPException(
            403,
            f"a write needs the header {WRITE_HEADER}: 1 (the console's page sends it; "
            f"curl: -H '{WRITE_HEADER}: 1'); STOP needs nothing",
        )


class _BadBody(ValueError):
    pass


def _parse_constant(name: str) -> Any:
    raise _BadBody(f"{name} is not a JSON number (NaN and Infinity are refused)")


def _parse_float(text: str) -> float:
    if len(text) > MAX_DIGITS:
        raise _BadBody(f"a number of {len(text)} characters is refused")
    value = float(text)
    if value in (float("inf"), float("-inf")):
        raise _BadBody(f"{text} overflows a double")
    return value


def _parse_int(text: str) -> int:
    if len(text) > MAX_DIGITS:
        raise _BadBody(f"an integer of {len(text)} digits is refused")
    return int(text)


def check_json_body(body: bytes) -> str | None:
    """Why a JSON body is refused (None: it parses, with finite numbers only)."""
    try:
        json.loads(body, parse_constant=_parse_constant, parse_float=_parse_float, parse_int=_parse_int)
    except _BadBody as exc:
        return str(exc)
    except RecursionError:
        return "the body is nested too deeply"
    except (ValueError, UnicodeDecodeError) as exc:
        return f"the body is not valid JSON ({' '.join(str(exc).split())[:120]})"
    return None


class RedactToken(logging.Filter):
    """Replaces the value of any ``token=`` query parameter in a log record by ``***``."""

    PATTERN = re.compile(r"(token=)[^&\s\"]*", re.IGNORECASE)

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(
                self.PATTERN.sub(r"\1***", a) if isinstance(a, str) else a for a in record.args
            )
        if isinstance(record.msg, str):
            record.msg = self.PATTERN.sub(r"\1***", record.msg)
        return True


async def _answer(
    send: Send, status: int, detail: Any, headers: list[tuple[bytes, bytes]] | None = None
) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"cache-control", b"no-store"),
                *SECURITY_HEADERS,
                *(headers or []),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class Guard:
    """ASGI middleware: the Host, the token, the body, internal errors (module docstring)."""

    def __init__(self, app: Any, token: str | None = None) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        method = scope["method"]
        refused = await self._admit(scope, headers, method, send)
        if refused:
            return
        receive = await self._body(headers, method, receive, send)
        if receive is None:
            return
        started = False

        async def send_with_headers(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                hs = list(message.get("headers", []))
                names = {k.lower() for k, _ in hs}
                hs += [h for h in SECURITY_HEADERS if h[0] not in names]
                if b"cache-control" not in names:
                    hs.append((b"cache-control", b"no-store"))
                message = {**message, "headers": hs}
            await send(message)

        try:
            await self.app(scope, receive, send_with_headers)
        except Exception as exc:  # the last resort: one answer, the connection kept
            log.exception("knitcap console: internal error on %s %s", method, scope.get("path"))
            if not started:
                await _answer(send, 500, f"internal error of the console: {type(exc).__name__}: {exc}")

    async def _admit(self, scope: Scope, headers: dict[str, str], method: str, send: Send) -> bool:
        """Host and token checks; True when the request was answered (refused or redirected)."""
        host = headers.get("host", "")
        if self.token is None:
            if host_only(host) not in LOOPBACK_NAMES:
                await _answer(send, 403, f"host {host!r} refused: this console listens on loopback only")
                return True
            return False
        query = parse_qsl(scope.get("query_string", b"").decode("latin-1"), keep_blank_values=True)
        given_query = [v for k, v in query if k == "token"]
        if given_query:
            if method in ("GET", "HEAD") and hmac.compare_digest(
                given_query[-1].encode(), self.token.encode()
            ):
                rest = urlencode([(k, v) for k, v in query if k != "token"])
                location = scope.get("path", "/") + (f"?{rest}" if rest else "")
                secure = "; Secure" if scope.get("scheme") == "https" else ""
                cookie = f"{TOKEN_COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/{secure}"
                await _answer(
                    send,
                    303,
                    "the token was traded for a cookie: go on at the same address without it",
                    [(b"location", location.encode("latin-1")), (b"set-cookie", cookie.encode("latin-1"))],
                )
                return True
            await _answer(send, 401, "a valid token is needed (open the page once as /?token=...)")
            return True
        given = headers.get("authorization", "")
        given = given[7:] if given.lower().startswith("bearer ") else ""
        if not given:
            given = _cookie(headers.get("cookie", ""), TOKEN_COOKIE)
        if not hmac.compare_digest(given.encode(), self.token.encode()):
            await _answer(send, 401, "a valid token is needed (open the page once as /?token=...)")
            return True
        return False

    async def _body(
        self, headers: dict[str, str], method: str, receive: Receive, send: Send
    ) -> Receive | None:
        """The body read (at most :data:`MAX_BODY`) and checked; a receive that replays it, or
        None when the request was refused."""
        if method in ("GET", "HEAD", "OPTIONS"):
            return receive
        length = headers.get("content-length", "")
        if length.isdigit() and int(length) > MAX_BODY:
            await _answer(send, 413, f"the request body is over {MAX_BODY} bytes (1 MiB)")
            return None
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return receive  # disconnected: nothing to answer
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > MAX_BODY:
                await _answer(send, 413, f"the request body is over {MAX_BODY} bytes (1 MiB)")
                return None
            chunks.append(chunk)
            more = message.get("more_body", False)
        body = b"".join(chunks)
        ctype = headers.get("content-type", "").lower()
        if body and (not ctype or "json" in ctype):
            why = check_json_body(body)
            if why is not None:
                await _answer(
                    send, 422, [{"type": "json_invalid", "loc": ["body"], "msg": why, "input": None}]
                )
                return None
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return replay


def _cookie(header: str, name: str) -> str:
    for part in header.split(";"):
        key, _, value = part.strip().partition("=")
        if key == name:
            return value
    return ""
