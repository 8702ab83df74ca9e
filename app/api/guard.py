"""The API's first gate: every request and websocket is checked on its headers, before a byte of
its body is read (docs/SECURITY.md).

- With an operator token, every mutating request and the websocket must carry it (401 / close
  1008) — checked first, so nothing of a refused request's body is read or validated.
- Without one (the default on loopback), what keeps another web page from driving the fleet: a
  ``Host`` that is not this server's own is refused (400: a DNS-rebinding page sends its own name);
  a mutating request with an ``Origin`` must come from the console's origin (403), and one with a
  body or a content type must say ``application/json`` (415), which a page of another origin can
  only send after a CORS preflight that this server never grants. curl sends no ``Origin``.
- The websocket always comes from the console's origin or from no browser at all; it is refused
  with close code 1008 after its handshake (a refusal before it reaches a browser as a bare 403).
- Every body is bounded (``http_body_limit_bytes``, 413): a ``Content-Length`` beyond it is refused
  unread, a chunked body is counted as it arrives and refused once past it; the bounded body is
  then handed to the routes whole, so parsing one costs the event loop a bounded time. A refused
  request's connection is closed after the answer, so the rest of its body is never read.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from starlette.datastructures import Headers
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.settings import WILDCARD_HOSTS, ServerSettings

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Websocket close code for a refused handshake (policy violation).
WS_POLICY_VIOLATION = 1008
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
JSON_MEDIA_TYPE = "application/json"


class Refused(Exception):
    """Why a request is turned away, with the HTTP status that says so."""

    def __init__(self, status_code: int, detail: str) -> None:
        super().__init__(detail)
        self.status_code = status_code
        self.detail = detail


def split_host(value: str) -> tuple[str, int | None]:
    """``Host`` as (lower-case name without brackets, port or None); ("", None) if malformed."""
    value = value.strip().lower()
    if value.startswith("["):
        name, bracket, rest = value[1:].partition("]")
        if not bracket or (rest and not rest.startswith(":")):
            return "", None
        port_text = rest[1:]
    else:
        name, _, port_text = value.partition(":") if value.count(":") <= 1 else ("", "", "")
    if port_text and not (port_text.isascii() and port_text.isdigit() and len(port_text) <= 5):
        return "", None
    return name.rstrip("."), int(port_text) if port_text else None


@dataclass(frozen=True)
class GuardPolicy:
    """What the gate lets through, from the server's settings."""

    token: str | None
    host_names: frozenset[str]
    #: The ports a ``Host`` may name; empty: any (the API's port is chosen at bind time).
    ports: frozenset[int]
    #: Origins (``scheme://host:port``, lower case) besides the request's own host.
    origins: frozenset[str]
    body_limit_bytes: int

    @classmethod
    def of(cls, settings: ServerSettings) -> GuardPolicy:
        bind = WILDCARD_HOSTS.get(settings.http_host, settings.http_host)
        names = {*LOOPBACK_NAMES, split_host(bind if ":" not in bind else f"[{bind}]")[0]}
        names.update(split_host(name)[0] for name in settings.allowed_hosts)
        ports = {settings.http_port} if settings.http_port else set()
        origins = set()
        if settings.console_url is not None:
            console = urlsplit(settings.console_url)
            names.add(split_host(console.netloc)[0])
            ports.update({console.port or (443 if console.scheme == "https" else 80)} if ports else ())
            origins.add(f"{console.scheme}://{console.netloc}".lower())
        names.discard("")
        return cls(settings.api_token, frozenset(names), frozenset(ports), frozenset(origins),
                   settings.http_body_limit_bytes)

    def check_host(self, headers: Headers) -> None:
        name, port = split_host(headers.get("host", ""))
        if name not in self.host_names or (port is not None and self.ports and port not in self.ports):
            raise Refused(400, "unknown Host: this server answers only its own address "
                               "(add a name with DUMBDRONE_ALLOWED_HOSTS)")

    def check_origin(self, headers: Headers) -> None:
        origin = headers.get("origin")
        if origin is None:
            return
        parts = urlsplit(origin.strip().lower())
        own = parts.scheme in ("http", "https") and parts.netloc == headers.get("host", "").lower()
        if not own and f"{parts.scheme}://{parts.netloc}" not in self.origins:
            raise Refused(403, "cross-origin request refused: use the console's own origin")

    def check_token(self, given: str | None) -> None:
        expected = self.token
        if expected is not None and not (
                given is not None and hmac.compare_digest(expected.encode("utf-8"), given.encode("utf-8"))):
            raise Refused(401, "a valid API token is required (Authorization: Bearer <token>)")

    def check_request(self, method: str, headers: Headers) -> None:
        """Every check a request's headers must pass before its body is read, in order."""
        if self.token is None:
            self.check_host(headers)
        if method not in SAFE_METHODS:
            if self.token is not None:
                self.check_token(bearer(headers))
            else:
                self.check_origin(headers)
                check_json(headers)
        self.check_length(headers)

    def check_length(self, headers: Headers) -> None:
        length = headers.get("content-length")
        if length is None:
            return
        if not (length.isascii() and length.isdigit()):
            raise Refused(400, "Content-Length must be a number")
        if int(length) > self.body_limit_bytes:
            raise Refused(413, f"request body over {self.body_limit_bytes} bytes")

    def check_websocket(self, scope: Scope) -> None:
        headers = Headers(scope=scope)
        if self.token is None:
            self.check_host(headers)
        self.check_origin(headers)
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        self.check_token(bearer(headers) or next(iter(query.get("token", [])), None))


def bearer(headers: Headers) -> str | None:
    scheme, _, credentials = headers.get("authorization", "").partition(" ")
    return credentials.strip() if scheme.lower() == "bearer" else None


def check_json(headers: Headers) -> None:
    """A mutating request with a body, or with a content type, must send JSON."""
    content_type = headers.get("content-type")
    has_body = headers.get("content-length", "0") != "0" or "transfer-encoding" in headers
    if content_type is None and not has_body:
        return
    media_type = (content_type or "").partition(";")[0].strip().lower()
    if media_type != JSON_MEDIA_TYPE:
        raise Refused(415, f"send the request body as {JSON_MEDIA_TYPE}")


class RequestGuard:
    """ASGI middleware applying a :class:`GuardPolicy` to every request and websocket."""

    def __init__(self, app: ASGIApp, policy: GuardPolicy) -> None:
        self.app = app
        self.policy = policy

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            await self._http(scope, receive, send)
        elif scope["type"] == "websocket":
            await self._websocket(scope, receive, send)
        else:
            await self.app(scope, receive, send)

    async def _http(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            self.policy.check_request(scope["method"], Headers(scope=scope))
            first = await read_body(receive, self.policy.body_limit_bytes)
        except Refused as refused:
            await refuse(refused, scope, receive, send)
            return
        pending = [first]

        async def replay() -> Message:
            return pending.pop() if pending else await receive()

        await self.app(scope, replay, send)

    async def _websocket(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            self.policy.check_websocket(scope)
        except Refused as refused:
            message = await receive()
            if message["type"] == "websocket.connect":
                await send({"type": "websocket.accept"})
                await send({"type": "websocket.close", "code": WS_POLICY_VIOLATION,
                            "reason": refused.detail[:120]})
            return
        await self.app(scope, receive, send)


async def read_body(receive: Receive, limit_bytes: int) -> Message:
    """The whole body as one ``http.request`` message, counted as it arrives (:class:`Refused`
    413 once past ``limit_bytes``); a disconnect before its end is handed on as it came."""
    chunks: list[bytes] = []
    size = 0
    while True:
        message = await receive()
        if message["type"] != "http.request":
            return message
        chunk: bytes = message.get("body", b"")
        size += len(chunk)
        if size > limit_bytes:
            raise Refused(413, f"request body over {limit_bytes} bytes")
        chunks.append(chunk)
        if not message.get("more_body", False):
            return {"type": "http.request", "body": b"".join(chunks), "more_body": False}


async def refuse(refused: Refused, scope: Scope, receive: Receive, send: Send) -> None:
    """The refusal, and the connection closed after it: the rest of a refused body is never read."""
    headers = {"Connection": "close"}
    if refused.status_code == 401:
        headers["WWW-Authenticate"] = "Bearer"
    response = JSONResponse({"detail": refused.detail}, status_code=refused.status_code, headers=headers)
    await response(scope, receive, send)
