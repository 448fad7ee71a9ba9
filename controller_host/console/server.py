"""The console's web server: one page, a JSON API and one WebSocket of coalesced deltas.

Starlette routes on uvicorn (docs/decisions.md says why). The page uses only the API documented
in docs/console.md, so ``curl`` can do everything it does. Security: on a loopback address the
console is open to local users unless ``--token`` is given; on any other address a token is
required (generated when not given) and every HTTP and WebSocket request must carry it (header
``Authorization: Bearer <token>``, the ``swarm_console`` cookie the page gets when opened with
``?token=``, or ``?token=`` itself). Requests whose ``Origin`` is another site, and requests
whose ``Host`` is not the console's (DNS rebinding), are refused.

Training and library operations are blocking Zenoh queries (:class:`TrainerClient`); they run
in worker threads. Errors from the host are passed to the caller verbatim.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from controller_host.console.link import FleetLink
from controller_host.console.model import FleetModel

__all__ = ["COOKIE", "LESSON_OPS", "ApiError", "ConsoleApp", "ServerConfig", "build_app"]

log = logging.getLogger(__name__)

STATIC = Path(__file__).with_name("static")
COOKIE = "swarm_console"
LESSON_OPS = ("switch", "keep", "undo", "fit", "save", "release", "take_over", "stop")
_ID = re.compile(r"[A-Za-z0-9_.-]{1,64}")
_CID = re.compile(r"[A-Za-z][A-Za-z0-9_@/-]{0,127}")
_MAX_BODY = 4 << 20
_LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")


@dataclass(frozen=True, slots=True, kw_only=True)
class ServerConfig:
    """How the web side runs (the Zenoh side is :class:`FleetLink`'s)."""

    token: str | None = None  # None: no token checked (loopback only)
    push_rate: float = 10.0  # WebSocket frames per second (at most)
    host: str = "127.0.0.1"  # the address bound (Host header check)
    port: int = 8080

    def __post_init__(self) -> None:
        if not (0.5 <= self.push_rate <= 60.0):
            raise ValueError(f"push rate must be in [0.5, 60] frames/s, got {self.push_rate}")
        if self.token is not None and len(self.token) < 8:
            raise ValueError("a console token must have at least 8 characters")


class ApiError(Exception):
    """An API request that cannot be served: HTTP ``status`` and a message for the user."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


def _finite(v: Any) -> Any:
    """JSON-safe copy: non-finite floats become None (JSON has no inf / NaN)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def _json(data: Any, status: int = 200) -> JSONResponse:
    return JSONResponse(_finite(data), status_code=status)


class ConsoleApp:
    """The routes over one model and link (see docs/console.md for the API)."""

    def __init__(self, model: FleetModel, link: FleetLink | None, cfg: ServerConfig) -> None:
        self.model, self.link, self.cfg = model, link, cfg
        self.lessons: dict[str, Any] = {}
        self.clients = 0
        self.frames_sent = 0
        self.frames_skipped = 0

    # -- helpers -------------------------------------------------------------------------------
    def trainer(self) -> Any:
        if self.link is None:
            raise ApiError(503, "the console has no connection to the fleet")
        try:
            return self.link.trainer()
        except ImportError as exc:
            raise ApiError(503, f"training is not available: {exc}") from None

    async def call(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        """Run a blocking trainer call in a worker thread; host errors become 4xx/5xx."""
        try:
            from controller_host.trainer_client import TrainerError
        except ImportError as exc:
            raise ApiError(503, f"training is not available: {exc}") from None
        try:
            return await asyncio.to_thread(fn, *args, **kwargs)
        except TrainerError as exc:
            text = str(exc)
            timeout = "no answer from the host" in text or ": zenoh: " in text
            raise ApiError(504 if timeout else 422, text) from None

    async def body(self, request: Request) -> dict[str, Any]:
        raw = await request.body()
        if len(raw) > _MAX_BODY:
            raise ApiError(413, f"request body over {_MAX_BODY} bytes")
        if not raw:
            return {}
        try:
            data = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise ApiError(400, f"request body is not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ApiError(400, f"request body must be a JSON object, not {type(data).__name__}")
        return data

    def lesson(self, sid: str) -> Any:
        if not _ID.fullmatch(sid):
            raise ApiError(400, f"session id {sid!r} must match {_ID.pattern}")
        les = self.lessons.get(sid)
        if les is None:
            raise ApiError(404, f"no training session {sid!r} known to this console")
        return les

    # -- watch ---------------------------------------------------------------------------------
    async def index(self, request: Request) -> Response:
        resp = FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})
        tok = request.query_params.get("token")
        if self.cfg.token is not None and tok is not None:
            resp.set_cookie(COOKIE, tok, httponly=True, samesite="strict")
        return resp

    async def state(self, request: Request) -> Response:
        return _json(self.model.delta(0))

    async def robots(self, request: Request) -> Response:
        full = self.model.delta(0)
        return _json(sorted(full.get("robots", {}).values(), key=lambda r: r["id"]))

    async def robot(self, request: Request) -> Response:
        aid = request.path_params["aid"]
        r = self.model.robot(aid)
        if r is None:
            raise ApiError(404, f"unknown robot {aid!r}")
        return _json(r)

    async def controllers(self, request: Request) -> Response:
        full = self.model.delta(0)
        return _json(sorted(full.get("controllers", {}).values(), key=lambda c: c["id"]))

    async def controller(self, request: Request) -> Response:
        cid = request.path_params["cid"]
        c = self.model.controller(cid)
        if c is None:
            raise ApiError(404, f"unknown controller {cid!r}")
        return _json(c)

    async def hierarchy(self, request: Request) -> Response:
        h = self.model.hierarchy
        if h is None:
            raise ApiError(503, "no hierarchy received from the host yet")
        return _json(h)

    async def world(self, request: Request) -> Response:
        w = self.model.world
        if w is None:
            raise ApiError(503, "no world snapshot received (is the sim publishing snapshots?)")
        return _json(w)

    async def stats(self, request: Request) -> Response:
        return _json(
            {
                "host": self.model.stats,
                "console": {
                    **self.model.counters,
                    "rejects_total": self.model.rejects.total,
                    "rejects": self.model.rejects.by_kind(),
                    "clients": self.clients,
                    "frames_sent": self.frames_sent,
                    "frames_skipped": self.frames_skipped,
                    "push_rate": self.cfg.push_rate,
                },
                "summary": self.model.summary(),
            }
        )

    async def ws(self, ws: WebSocket) -> None:
        await ws.accept()
        self.clients += 1
        period = 1.0 / self.cfg.push_rate
        closed = asyncio.Event()

        async def reader() -> None:
            try:
                while True:
                    await ws.receive_text()  # the page sends nothing that matters; drain
            except (WebSocketDisconnect, RuntimeError):
                closed.set()

        task = asyncio.create_task(reader())
        last, next_at, last_sent = 0, time.monotonic(), 0.0
        try:
            while not closed.is_set():
                now = time.monotonic()
                if self.model.seq != last or now - last_sent > 1.0:
                    frame = self.model.delta(last)
                    frame["library_seq"] = self.link.library_seq if self.link else 0
                    last = frame["seq"]
                    # a slow client holds this send; no frame is queued behind it, the next
                    # delta covers whatever changed meanwhile (intermediate frames dropped)
                    await ws.send_text(json.dumps(_finite(frame)))
                    self.frames_sent += 1
                    last_sent = time.monotonic()
                next_at += period
                wait = next_at - time.monotonic()
                if wait < 0:
                    self.frames_skipped += int(-wait / period)
                    next_at = time.monotonic()
                    wait = 0
                try:
                    await asyncio.wait_for(closed.wait(), timeout=wait)
                except TimeoutError:
                    pass
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass
        finally:
            task.cancel()
            self.clients -= 1

    # -- catalogue and library -----------------------------------------------------------------
    async def vocabulary(self, request: Request) -> Response:
        t = self.trainer()
        return _json(await self.call(t.vocabulary))

    async def library(self, request: Request) -> Response:
        t = self.trainer()
        return _json(await self.call(t.library))

    async def behavior(self, request: Request) -> Response:
        name = _name(request.path_params["name"])
        v = request.query_params.get("version")
        version = None
        if v is not None:
            if not v.isdigit() or int(v) < 1:
                raise ApiError(400, f"version must be an integer >= 1, got {v!r}")
            version = int(v)
        t = self.trainer()
        return _json(await self.call(t.behavior, name, version))

    async def rollback(self, request: Request) -> Response:
        name = _name(request.path_params["name"])
        body = await self.body(request)
        version = body.get("version")
        if type(version) is not int or version < 1:
            raise ApiError(400, f'body needs "version": an integer >= 1, got {version!r}')
        t = self.trainer()
        return _json(await self.call(t.rollback, name, version))

    async def set_behavior(self, request: Request) -> Response:
        cid = request.path_params["cid"]
        if not _CID.fullmatch(cid):
            raise ApiError(400, f"controller id {cid!r} must match {_CID.pattern}")
        if cid not in self.model.controller_ids():
            raise ApiError(404, f"unknown controller {cid!r}")
        body = await self.body(request)
        beh = _name(body.get("behavior"), "behavior")
        bindings = body.get("bindings")
        if bindings is not None and not isinstance(bindings, dict):
            raise ApiError(400, '"bindings" must be an object {param: target}')
        t = self.trainer()
        return _json(await self.call(t.set_behavior, cid, beh, bindings))

    async def put_joint(self, request: Request) -> Response:
        body = await self.body(request)
        _name(body.get("name"), "joint behavior name")
        t = self.trainer()
        return _json(await self.call(t.put_joint, body))

    # -- training sessions ---------------------------------------------------------------------
    async def sessions(self, request: Request) -> Response:
        t = self.trainer()
        return _json(await self.call(t.sessions))

    async def start_session(self, request: Request) -> Response:
        body = await self.body(request)
        allowed = {"agent", "controller", "behavior", "library", "bindings", "sid"}
        extra = sorted(set(body) - allowed)
        if extra:
            raise ApiError(400, f"unknown field(s) {extra}; allowed: {sorted(allowed)}")
        agent, ctrl = body.get("agent"), body.get("controller")
        if (agent is None) == (ctrl is None):
            raise ApiError(400, 'give exactly one of "agent" (a robot id) or "controller"')
        if agent is not None:
            if not isinstance(agent, str) or self.model.robot(agent) is None:
                raise ApiError(404, f"unknown robot {agent!r}")
        elif not isinstance(ctrl, str) or ctrl not in self.model.controller_ids():
            raise ApiError(404, f"unknown controller {ctrl!r}")
        draft, lib = body.get("behavior"), body.get("library")
        if (draft is None) == (lib is None):
            raise ApiError(
                400, 'give exactly one of "behavior" (a new draft) or "library" (a name)'
            )
        if draft is not None:
            _check_draft(draft)
        else:
            _name(lib, "library behavior")
        bindings = body.get("bindings") or {}
        if not isinstance(bindings, dict):
            raise ApiError(400, '"bindings" must be an object {param: target}')
        sid = body.get("sid")
        if sid is not None and (not isinstance(sid, str) or not _ID.fullmatch(sid)):
            raise ApiError(400, f"session id {sid!r} must match {_ID.pattern}")
        t = self.trainer()
        les = await self.call(
            t.start, agent=agent, controller=ctrl, behavior=draft, library=lib,
            bindings=bindings, sid=sid,
        )  # fmt: skip
        self.lessons[les.sid] = les
        return _json(await self.call(les.status))

    async def attach(self, sid: str) -> Any:
        """The Lesson of ``sid``: this console's, or re-attached (a session started elsewhere)."""
        if not _ID.fullmatch(sid):
            raise ApiError(400, f"session id {sid!r} must match {_ID.pattern}")
        if sid not in self.lessons:
            t = self.trainer()
            try:
                self.lessons[sid] = await self.call(t.lesson, sid)
            except ApiError as exc:
                if exc.status == 422:
                    raise ApiError(404, f"no training session {sid!r}: {exc.message}") from None
                raise
        return self.lesson(sid)

    async def session(self, request: Request) -> Response:
        les = await self.attach(request.path_params["sid"])
        return _json(await self.call(les.status))

    async def session_op(self, request: Request) -> Response:
        sid, op = request.path_params["sid"], request.path_params["op"]
        if op not in LESSON_OPS:
            raise ApiError(404, f"unknown session op {op!r} (ops: {', '.join(LESSON_OPS)})")
        les = await self.attach(sid)
        body = await self.body(request)
        if op == "switch":
            state = body.get("state")
            if not isinstance(state, str) or not state:
                raise ApiError(400, 'switch needs {"state": <state name>}')
            if state not in les.states:
                raise ApiError(400, f"no state {state!r} in {les.behavior} (states: {les.states})")
            out = await self.call(les.switch, state)
        else:
            out = await self.call(getattr(les, op))
        if op == "stop":
            self.lessons.pop(sid, None)
        return _json(out if isinstance(out, dict) else {"result": out})


def _name(v: Any, what: str = "behavior name") -> str:
    if not isinstance(v, str) or not _ID.fullmatch(v):
        raise ApiError(400, f"{what} {v!r} must match {_ID.pattern}")
    return v


def _check_draft(doc: Any) -> None:
    """Structural check of a draft HFA document before it goes to the host."""
    if not isinstance(doc, dict):
        raise ApiError(400, '"behavior" must be an HFA document (an object)')
    from swarm_agent.errors import EngineError
    from swarm_agent.hfa import HFA

    try:
        HFA.from_dict(doc)
    except (EngineError, ValueError, TypeError) as exc:
        raise ApiError(400, f"malformed draft: {exc}") from None


# -- the ASGI app ------------------------------------------------------------------------------


class _Guard:
    """ASGI middleware: token, Origin and Host checks on every HTTP and WebSocket request."""

    def __init__(self, app: Any, cfg: ServerConfig) -> None:
        self.app, self.cfg = app, cfg
        self.hosts = {*_LOOPBACK, cfg.host}

    def _token_of(self, scope: dict[str, Any]) -> str | None:
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope["headers"]}
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip()
        for part in headers.get("cookie", "").split(";"):
            k, _, v = part.strip().partition("=")
            if k == COOKIE:
                return v
        q = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token")
        return q[0] if q else None

    def _refuse(self, scope: dict[str, Any]) -> tuple[int, str] | None:
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope["headers"]}
        host = headers.get("host", "")
        hostname = urlsplit(f"//{host}").hostname or ""
        if self.cfg.host in ("0.0.0.0", "::"):
            pass  # bound everywhere: any name may reach it; the token protects it
        elif hostname not in self.hosts and f"[{hostname}]" not in self.hosts:
            return 403, f"Host {host!r} is not this console's address"
        origin = headers.get("origin")
        if origin is not None and origin != "null" and urlsplit(origin).netloc != host:
            return 403, f"cross-origin request from {origin!r} refused"
        if self.cfg.token is not None:
            got = self._token_of(scope)
            if got is None or not hmac.compare_digest(got.encode(), self.cfg.token.encode()):
                return 401, "missing or wrong console token (Authorization: Bearer <token>)"
        return None

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        refused = self._refuse(scope)
        if refused is None:
            await self.app(scope, receive, send)
            return
        status, message = refused
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 4000 + status, "reason": message})
            return
        await JSONResponse({"error": message}, status_code=status)(scope, receive, send)


def build_app(model: FleetModel, link: FleetLink | None, cfg: ServerConfig) -> Any:
    """The console's ASGI application (Starlette routes behind the token guard)."""
    c = ConsoleApp(model, link, cfg)

    def api(fn: Any) -> Any:
        async def handler(request: Request) -> Response:
            try:
                return await fn(request)
            except ApiError as exc:
                return JSONResponse({"error": exc.message}, status_code=exc.status)

        return handler

    routes = [
        Route("/", c.index),
        Route("/api/state", api(c.state)),
        Route("/api/robots", api(c.robots)),
        Route("/api/robots/{aid}", api(c.robot)),
        Route("/api/controllers", api(c.controllers)),
        Route("/api/controllers/{cid:path}/behavior", api(c.set_behavior), methods=["POST"]),
        Route("/api/controllers/{cid:path}", api(c.controller)),
        Route("/api/hierarchy", api(c.hierarchy)),
        Route("/api/world", api(c.world)),
        Route("/api/stats", api(c.stats)),
        Route("/api/vocabulary", api(c.vocabulary)),
        Route("/api/library", api(c.library)),
        Route("/api/library/{name}", api(c.behavior)),
        Route("/api/library/{name}/rollback", api(c.rollback), methods=["POST"]),
        Route("/api/joint", api(c.put_joint), methods=["POST"]),
        Route("/api/sessions", api(c.sessions), methods=["GET"]),
        Route("/api/sessions", api(c.start_session), methods=["POST"]),
        Route("/api/sessions/{sid}", api(c.session)),
        Route("/api/sessions/{sid}/{op}", api(c.session_op), methods=["POST"]),
        WebSocketRoute("/ws", c.ws),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]

    async def not_found(request: Request, exc: Exception) -> Response:
        code = getattr(exc, "status_code", 500)
        return JSONResponse({"error": f"{request.method} {request.url.path}: {exc}"}, code)

    app = Starlette(routes=routes, exception_handlers={404: not_found, 405: not_found})
    app.state.console = c
    return _Guard(app, cfg)
