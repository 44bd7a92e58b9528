"""The console's web server: one page, a JSON API, step pictures and a websocket of changes.

Routes:
    GET  /                          the page (``static/index.html``)
    GET  /static/<file>             its script and style sheet
    GET  /api/state                 steps, open prompt, last result, scenes (`Bridge.state`)
    GET  /api/services              live services, their health, the active policy
    GET  /api/prompt/<id>/labels    the open prompt's label image (base64, for hovering)
    GET  /img/<episode>/<step>.png  a step's picture; /img/prompt/<id>.png a prompt's image
    GET  /ws                        websocket: every change as one JSON message
    POST /api/policy                {"policy"} -> planner set_policy
    POST /api/episode               {"scene", "policy", "seed", "max_picks"} -> run_episode
    POST /api/click                 {"prompt_id", "x", "y"} -> HUMAN answer

Security: with a token (the console binds a non-loopback address) every route but the page
and its static files needs it, as header ``X-Torc-Token`` or query ``?token=``; without it
the answer is 403. Actions are POSTs with a JSON body from the page's own origin, so a
foreign web page cannot trigger them with a plain form or link.
"""

from __future__ import annotations

import asyncio
import base64
import json
import secrets
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from protocol import messages as m
from protocol.errors import ConfigError
from protocol.keys import check_name
from services.console.bridge import Bridge

STATIC = Path(__file__).resolve().parent / "static"
TOKEN_HEADER = "X-Torc-Token"
OPEN_PATHS = ("/", "/favicon.ico")
BRIDGE: web.AppKey[Bridge] = web.AppKey("bridge", Bridge)
TOKEN: web.AppKey[str] = web.AppKey("token", str)
SOCKETS: web.AppKey[set[asyncio.Queue]] = web.AppKey("sockets", set)


@web.middleware
async def guard(request: web.Request, handler: Any) -> web.StreamResponse:
    """Token check (when the console has one) and same-origin JSON bodies for POSTs."""
    token = request.app[TOKEN]
    if token and not (request.path in OPEN_PATHS or request.path.startswith("/static/")):
        given = request.headers.get(TOKEN_HEADER) or request.query.get("token", "")
        if not secrets.compare_digest(given.encode(), token.encode()):
            raise web.HTTPForbidden(text=f"a valid token is required ({TOKEN_HEADER} or ?token=)")
    if request.method == "POST":
        origin = request.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != request.host:
            raise web.HTTPForbidden(text=f"cross-origin request from {origin} refused")
        if request.content_type != "application/json":
            raise web.HTTPUnsupportedMediaType(text="actions take a JSON body")
    return await handler(request)


def _json(data: Any, status: int = 200) -> web.Response:
    return web.json_response(data, status=status)


async def _blocking(fn: Any, *args: Any) -> Any:
    """Run a blocking bridge call in the loop's executor."""
    return await asyncio.get_running_loop().run_in_executor(None, fn, *args)


async def _body(request: web.Request) -> dict[str, Any]:
    try:
        body = await request.json()
    except json.JSONDecodeError:
        raise web.HTTPBadRequest(text="the body is not JSON") from None
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(text="the body must be a JSON object")
    return body


async def index(_request: web.Request) -> web.FileResponse:
    return web.FileResponse(STATIC / "index.html")


async def state(request: web.Request) -> web.Response:
    return _json(request.app[BRIDGE].state())


async def services(request: web.Request) -> web.Response:
    return _json(await _blocking(request.app[BRIDGE].services))


async def step_image(request: web.Request) -> web.Response:
    bridge, episode = request.app[BRIDGE], request.match_info["episode"]
    try:
        step = int(request.match_info["step"])
    except ValueError:
        raise web.HTTPNotFound() from None
    png = bridge.image(episode, step)
    if png is None:
        raise web.HTTPNotFound(text=f"no picture of step {step} of {episode}")
    return web.Response(body=png, content_type="image/png")


async def prompt_image(request: web.Request) -> web.Response:
    png = request.app[BRIDGE].prompt_image(request.match_info["prompt"])
    if not png:
        raise web.HTTPNotFound(text="no open prompt with that id")
    return web.Response(body=png, content_type="image/png")


async def prompt_labels(request: web.Request) -> web.Response:
    labels = request.app[BRIDGE].prompt_labels(request.match_info["prompt"])
    if labels is None:
        raise web.HTTPNotFound(text="no open prompt with that id")
    wide = int(labels.max()) > 255
    raw = (labels.astype("<u2") if wide else labels.astype("u1")).tobytes()
    return _json(
        {
            "width": int(labels.shape[1]),
            "height": int(labels.shape[0]),
            "bytes_per_px": 2 if wide else 1,
            "data": base64.b64encode(raw).decode("ascii"),
        }
    )


async def set_policy(request: web.Request) -> web.Response:
    body = await _body(request)
    policy = str(body.get("policy", ""))
    try:
        check_name(policy, "policy name")
    except ConfigError as exc:
        return _json({"ok": False, "error": exc.message}, 400)
    out = await _blocking(request.app[BRIDGE].set_policy, policy)
    return _json(out, 200 if out["ok"] else 409)


async def start_episode(request: web.Request) -> web.Response:
    body = await _body(request)
    bridge = request.app[BRIDGE]
    scene, policy = str(body.get("scene", "")), str(body.get("policy", ""))
    if scene not in bridge.scenes():
        return _json({"ok": False, "error": f"no scene {scene!r} in {bridge.scene_dir}"}, 400)
    try:
        seed, max_picks = int(body.get("seed", 0)), int(body.get("max_picks", 10))
        if policy:
            check_name(policy, "policy name")
    except (ValueError, TypeError, ConfigError) as exc:
        return _json({"ok": False, "error": f"bad episode request: {exc}"}, 400)
    if max_picks < 1:
        return _json({"ok": False, "error": "max_picks must be >= 1"}, 400)
    episode_id = f"{bridge.ns}-console-{int(time.time() * 1000)}"
    req = m.EpisodeRequest(
        scene=scene, policy=policy, seed=seed, max_picks=max_picks, episode_id=episode_id
    )
    out = bridge.start_episode(req)
    return _json(out, 200 if out["ok"] else 409)


async def click(request: web.Request) -> web.Response:
    body = await _body(request)
    try:
        prompt_id, x, y = str(body["prompt_id"]), int(body["x"]), int(body["y"])
    except (KeyError, ValueError, TypeError):
        return _json({"accepted": False, "reason": "needs prompt_id, x and y"}, 400)
    out = await _blocking(request.app[BRIDGE].click, prompt_id, x, y)
    return _json(out)


async def websocket(request: web.Request) -> web.WebSocketResponse:
    """Send every change as JSON until the page goes; the page reads /api/state first."""
    ws = web.WebSocketResponse(heartbeat=30.0)
    await ws.prepare(request)
    queue: asyncio.Queue = asyncio.Queue()
    sockets = request.app[SOCKETS]
    sockets.add(queue)
    try:
        reader = asyncio.ensure_future(_drain(ws))
        while not ws.closed:
            getter = asyncio.ensure_future(queue.get())
            done, _ = await asyncio.wait({getter, reader}, return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                break
            await ws.send_str(json.dumps(getter.result()))
    finally:
        sockets.discard(queue)
    return ws


async def _drain(ws: web.WebSocketResponse) -> None:
    """Read (and ignore) what the page sends, until it closes the socket."""
    async for msg in ws:
        if msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
            break


def make_app(bridge: Bridge, token: str = "") -> web.Application:
    """The console's aiohttp application over `bridge`; `token` "" = no token needed.

    Call `broadcaster` with the running loop to pass the bridge's changes to the sockets.
    """
    app = web.Application(middlewares=[guard])
    app[BRIDGE], app[TOKEN], app[SOCKETS] = bridge, token, set()
    app.router.add_get("/", index)
    app.router.add_static("/static/", STATIC)
    app.router.add_get("/api/state", state)
    app.router.add_get("/api/services", services)
    app.router.add_get("/api/prompt/{prompt}/labels", prompt_labels)
    app.router.add_get("/img/prompt/{prompt}.png", prompt_image)
    app.router.add_get("/img/{episode}/{step}.png", step_image)
    app.router.add_get("/ws", websocket)
    app.router.add_post("/api/policy", set_policy)
    app.router.add_post("/api/episode", start_episode)
    app.router.add_post("/api/click", click)
    return app


def broadcaster(app: web.Application, loop: asyncio.AbstractEventLoop):
    """A bridge listener (called on bus threads) that queues each change for every socket."""

    def push(msg: dict[str, Any]) -> None:  # runs on the loop, which owns the sockets' set
        sockets: set[asyncio.Queue] = app[SOCKETS]
        for queue in tuple(sockets):
            queue.put_nowait(msg)

    return lambda msg: loop.call_soon_threadsafe(push, msg)
