"""Who may talk to the server from a browser: Host allow-list, same-origin check, browser session.

A server on 127.0.0.1 is reachable by every web page the user's browser opens. Three checks,
as Jupyter Server makes them, keep those pages out (docs/server.md, "Access"):

1. **Host allow-list** (DNS rebinding): a page on ``rebind.attacker.example`` that re-points its
   name at 127.0.0.1 is same-origin with itself, so the browser lets it read and write; but its
   requests carry ``Host: rebind.attacker.example``. Only IP addresses (no name to re-point),
   ``localhost``, the bind host, this machine's name and ``FLEXARM_ALLOWED_HOSTS`` pass.
2. **Origin**: a request that carries ``Origin`` (browsers send it on every cross-origin request,
   on every non-GET request and on every websocket handshake) must come from the server's own
   origin (``http://`` + its Host header) or from ``FLEXARM_ALLOWED_ORIGINS``. ``Origin: null``
   (sandboxed frames, file: pages) never passes. Requests without Origin (curl, scripts) pass.
3. **Browser session**: a state-changing request that a browser sent (it has ``Origin`` or the
   ``Sec-Fetch-*`` headers every current browser adds) needs the session cookie, which only the
   URL printed at start (``/?token=...``, a new secret at every start) sets: HttpOnly, so no
   script reads it, and SameSite=Strict, so no other site's request carries it.

:class:`AccessPolicy` decides (pure; also used for the dashboard's port, see
``server/dashboard.py``); :class:`AccessCheck` applies it to every HTTP and websocket scope
of the API (pure ASGI, so a websocket is refused before it is accepted).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import secrets
import socket
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from urllib.parse import parse_qsl, urlencode, urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

#: Methods that never change state (RFC 9110 "safe"); everything else does.
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Headers only browsers send (fetch metadata: Chrome 76+, Firefox 90+, Safari 16.4+).
BROWSER_HEADERS = ("origin", "sec-fetch-site", "sec-fetch-mode", "sec-fetch-dest")
TOKEN_PARAM = "token"
#: a seat's page (``/seat/{id}?token=``): its ``token`` is the seat's secret, which the page checks, not the
#: server's session token
SEAT_PAGE_PREFIX = "/seat/"
#: the routes a seat's page posts to with the seat's secret as its Bearer credential, which the route checks
#: (a seat's alone): they need no session, as a page of another site can send them no Authorization header
#: (its Origin is refused, and a cross-origin request with that header needs a preflight never granted)
SEAT_PAGE_POSTS = frozenset({"/api/lab/answers", "/api/rig/queue", "/api/rig/run", "/api/rig/estop"})
_WILDCARD_BINDS = {"0.0.0.0", "::", ""}


@dataclass(frozen=True)
class Refusal:
    """What to answer instead of the request: ``status`` (403, or 303 to set the session),
    a message for the body, and extra response headers."""

    status: int
    message: str
    headers: tuple[tuple[str, str], ...] = ()


def split_host(host_header: str) -> tuple[str, int | None]:
    """``"[::1]:8000"`` -> ``("::1", 8000)``; ``"Example.org."`` -> ``("example.org", None)``."""
    text = host_header.strip().lower()
    port: int | None = None
    if text.startswith("["):
        name, _, rest = text[1:].partition("]")
        if rest.startswith(":") and rest[1:].isdigit():
            port = int(rest[1:])
    elif text.count(":") == 1:
        name, _, port_text = text.partition(":")
        port = int(port_text) if port_text.isdigit() else -1
    else:
        name = text
    return name.rstrip("."), port


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def _origin_key(origin: str) -> str | None:
    """``scheme://host:port`` with the default port spelled out; None if it is not an origin."""
    try:
        parts = urlsplit(origin.strip().lower())
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in ("http", "https") or not parts.hostname or parts.path not in ("", "/"):
        return None
    host = f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname
    return f"{parts.scheme}://{host}:{port or (443 if parts.scheme == 'https' else 80)}"


class AccessPolicy:
    """The three checks of the module docstring, for one server start.

    Parameters
    ----------
    bind_host : the address the server binds (its name passes the Host check).
    allowed_hosts : further names for the Host header; ``"*"`` turns the Host check off.
    allowed_origins : further origins (``scheme://host[:port]``); ``"*"`` allows every origin
        (a browser's state changes still need the session, which no other site's request carries).
    session_token : the secret of the printed URLs; a new random one if None.
    """

    def __init__(self, *, bind_host: str, allowed_hosts: Iterable[str] = (), allowed_origins: Iterable[str] = (),
                 session_token: str | None = None) -> None:
        names = {split_host(h)[0] for h in allowed_hosts}
        self.any_host = "*" in names
        self.host_names = (names - {"*"}) | {"localhost", split_host(bind_host)[0]}
        if bind_host.strip("[]") in _WILDCARD_BINDS or not _is_loopback_name(bind_host):
            self.host_names.add(socket.gethostname().lower())  # reached over the LAN by its name
        origins = set(allowed_origins)
        self.any_origin = "*" in origins
        keys = {_origin_key(o) for o in origins - {"*"}}
        if None in keys:
            raise ValueError(f"not an origin in {sorted(origins)}: write scheme://host[:port]")
        self.origins = {k for k in keys if k is not None}
        self.session_token = session_token or secrets.token_urlsafe(32)
        # the cookie holds a value derived from the token, so the cookie jar never holds the URL secret
        self._cookie_value = hmac.new(self.session_token.encode(), b"flexarm browser session",
                                      hashlib.sha256).hexdigest()

    def __repr__(self) -> str:
        return f"AccessPolicy(hosts={sorted(self.host_names)}, origins={sorted(self.origins)}, token=<hidden>)"

    # -- the pieces ------------------------------------------------------------------
    def host_allowed(self, host_header: str) -> bool:
        """A name only if listed (a page's own name can be re-pointed at us); any IP address."""
        name, port = split_host(host_header)
        if port == -1 or not name:
            return False
        return self.any_host or _is_ip(name) or name in self.host_names

    def origin_allowed(self, origin: str, host_header: str) -> bool:
        """Same origin as the request (``http(s)://`` + Host), or configured."""
        key = _origin_key(origin)
        if key is None:  # "null", garbage
            return False
        if self.any_origin or key in self.origins:
            return True
        own = {_origin_key(f"{scheme}://{host_header}") for scheme in ("http", "https")}
        return key in own

    def cookie_name(self, host_header: str) -> str:
        """One cookie per port: cookies ignore ports, and two servers on one machine must not
        overwrite each other's session."""
        return f"flexarm-session-{split_host(host_header)[1] or 80}"

    def url_with_token(self, base_url: str) -> str:
        """``base_url`` (``http://host:port/``) with the session secret, as printed at start."""
        return f"{base_url.rstrip('/')}/?{TOKEN_PARAM}={self.session_token}"

    def token_matches(self, candidate: str) -> bool:
        return hmac.compare_digest(candidate.encode("utf-8", "surrogateescape"), self.session_token.encode())

    def has_session(self, headers: Mapping[str, Sequence[str]]) -> bool:
        """The request carries this start's session cookie (for its port)."""
        hosts = headers.get("host", [])
        if len(hosts) != 1:
            return False
        name = self.cookie_name(hosts[0])
        for header in headers.get("cookie", []):
            for pair in header.split(";"):
                key, _, value = pair.strip().partition("=")
                if key == name and hmac.compare_digest(value.encode("utf-8", "surrogateescape"),
                                                       self._cookie_value.encode()):
                    return True
        return False

    # -- the decision ----------------------------------------------------------------
    def check(self, *, method: str, path: str, query: str, headers: Mapping[str, Sequence[str]],
              websocket: bool, needs_session: bool) -> Refusal | None:
        """None to let the request through, else what to answer instead.

        ``headers`` maps lower-case names to every value sent. ``needs_session``: the request
        changes state (or opens a page that does), so a browser must have the session.
        """
        hosts = headers.get("host", [])
        if len(hosts) != 1:
            return Refusal(403, "a request needs exactly one Host header")
        host = hosts[0]
        if not self.host_allowed(host):
            return Refusal(403, f"Host {host!r} is not one of this server's names (a guard against DNS "
                                "rebinding); if the server is meant to be reached under it, add it to "
                                "FLEXARM_ALLOWED_HOSTS")
        origins = headers.get("origin", [])
        if len(origins) > 1:
            return Refusal(403, "a request may carry at most one Origin header")
        if origins and not self.origin_allowed(origins[0], host):
            return Refusal(403, f"Origin {origins[0]!r} is not this server's (http://{host}): pages of other "
                                "sites may not use it; to allow that origin, add it to FLEXARM_ALLOWED_ORIGINS")
        params = parse_qsl(query, keep_blank_values=True)
        tokens = [v for k, v in params if k == TOKEN_PARAM] if not path.startswith(SEAT_PAGE_PREFIX) else []
        if tokens:
            if len(tokens) != 1 or not self.token_matches(tokens[0]):
                return Refusal(403, "the token in the URL is not this server's: it changes at every start; "
                                    "open the URL flexarm serve printed")
            if method == "GET" and not websocket:  # the printed URL: set the session, drop the secret
                rest = urlencode([(k, v) for k, v in params if k != TOKEN_PARAM])
                cookie = (f"{self.cookie_name(host)}={self._cookie_value}; Path=/; HttpOnly; SameSite=Strict")
                return Refusal(303, "session started", (("location", path + (f"?{rest}" if rest else "")),
                                                        ("set-cookie", cookie), ("cache-control", "no-store")))
            return None
        browser = any(headers.get(name) for name in BROWSER_HEADERS)
        seat_post = path in SEAT_PAGE_POSTS and any(v.lower().startswith("bearer ") for v in headers.get(
            "authorization", []))
        if needs_session and browser and not seat_post and not self.has_session(headers):
            return Refusal(403, "a browser may change the lab's state only in a session opened through the "
                                "URL flexarm serve printed at start (http://<host>:<port>/?token=...)")
        return None


def _is_loopback_name(host: str) -> bool:
    name = split_host(host)[0]
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def scope_headers(scope: Scope) -> dict[str, list[str]]:
    """An ASGI scope's headers as lower-case name -> every value (latin-1, as HTTP defines them)."""
    headers: dict[str, list[str]] = {}
    for raw_name, raw_value in scope.get("headers", []):
        headers.setdefault(raw_name.decode("latin-1").lower(), []).append(raw_value.decode("latin-1"))
    return headers


class AccessCheck:
    """Pure ASGI middleware: :meth:`AccessPolicy.check` on every HTTP request and websocket
    handshake of the API. A refused websocket gets a 403 before it is accepted."""

    def __init__(self, app: ASGIApp, *, policy: AccessPolicy) -> None:
        self.app = app
        self.policy = policy

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        websocket = scope["type"] == "websocket"
        method = "GET" if websocket else str(scope.get("method", "GET")).upper()
        refusal = self.policy.check(
            method=method, path=scope.get("path", "/"), query=scope.get("query_string", b"").decode("latin-1"),
            headers=scope_headers(scope), websocket=websocket, needs_session=method not in SAFE_METHODS)
        if refusal is None:
            await self.app(scope, receive, send)
            return
        body = json.dumps({"detail": refusal.message}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                   *((k.encode("latin-1"), v.encode("latin-1")) for k, v in refusal.headers)]
        if websocket:
            message = await receive()  # websocket.connect: the handshake, not yet answered
            if message["type"] != "websocket.connect":
                return
            if "websocket.http.response" in scope.get("extensions", {}):  # uvicorn: a real 403 with the reason
                await send({"type": "websocket.http.response.start", "status": refusal.status, "headers": headers})
                await send({"type": "websocket.http.response.body", "body": body})
            else:  # close before accept: the server answers the handshake with 403
                await send({"type": "websocket.close", "code": 1008, "reason": refusal.message[:120]})
            return
        await send({"type": "http.response.start", "status": refusal.status, "headers": headers})
        await send({"type": "http.response.body", "body": body})
