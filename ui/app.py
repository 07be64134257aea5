"""The web server of `teachbot ui`: the page (ui/static/), the `/api` routes and the two
WebSockets, on Starlette. Every route is a thin call into the zenoh side (ui/bridge.py, or a
double with the same methods in unit tests); docs/ui.md lists them.

Errors are JSON, `{"error": "..."}` with a 4xx/5xx status. Blocking calls to the daemon run in
Starlette's thread pool, never on the event loop. A web page from elsewhere must not drive the
robot through the user's browser: POSTs need a JSON (or, for audio, a WAV) content type, which a
cross-site form cannot send without the pre-flight this server never answers; WebSockets from
another origin and requests for another host name (DNS rebinding) are refused.
"""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from api import jsonio
from api.assistant import MAX_AUDIO_BYTES, MAX_QUERY_BYTES
from api.errors import SpeechError, TeachbotError
from ui.bridge import UiError
from ui.speech import speech_wav

STATIC = Path(__file__).resolve().parent / "static"
JSON_TYPE = "application/json"
AUDIO_TYPES = ("audio/wav", "audio/x-wav", "audio/wave", "audio/vnd.wave")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")
DRAIN_FACTOR = 2  # a body up to this many times the limit is read to its end before the 413


def _error(message: str, status: int) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def _media_type(request: Request) -> str:
    return request.headers.get("content-type", "").split(";", 1)[0].strip().lower()


async def _json_body(request: Request, allowed: tuple[str, ...] = ()) -> dict:
    """The request's JSON object (strictly read, at most MAX_QUERY_BYTES); UiError (400, or
    415 for another content type) otherwise. `allowed`: the only keys it may have."""
    if _media_type(request) != JSON_TYPE:
        raise UiError(f"send the body as {JSON_TYPE} (got "
                      f"{_media_type(request) or 'no content type'})", 415)
    body = await _read(request, MAX_QUERY_BYTES)
    if not body.strip():
        data: object = {}
    else:
        try:
            data = jsonio.loads(body, max_bytes=MAX_QUERY_BYTES)
        except jsonio.JSONFormatError as error:
            raise UiError(f"the body is not JSON ({error})") from None
    if not isinstance(data, dict):
        raise UiError(f"the body must be a JSON object, not {type(data).__name__}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise UiError(f"unknown key(s) {', '.join(unknown)}; allowed: "
                      f"{', '.join(allowed) or 'none'}")
    return data


async def _read(request: Request, limit: int) -> bytes:
    """The body, or UiError 413 when it is over `limit` bytes. A body a little over is read to
    its end first (and dropped), so the client, still sending, gets the answer rather than a
    reset connection; one declared far larger is refused at once."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > DRAIN_FACTOR * limit:
        raise UiError(f"the body is {int(declared)} bytes; at most {limit} are accepted", 413)
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > DRAIN_FACTOR * limit:
            break
        if size <= limit:
            chunks.append(chunk)
    if size > limit:
        raise UiError(f"the body is over {limit} bytes; at most {limit} are accepted", 413)
    return b"".join(chunks)


def _string(data: dict, key: str) -> str:
    value = data.get(key)
    if not isinstance(value, str):
        raise UiError(f"{key!r} must be a string, got {json.dumps(value)[:60]}")
    return value


def create_app(bridge, static_dir: Path = STATIC, allowed_hosts: list[str] | None = None,
               speech=speech_wav) -> Starlette:
    """The Starlette app serving `bridge` (ui/bridge.py's Bridge or a double of it).
    `allowed_hosts`: the Host names requests may name (default: loopback names only)."""

    async def call(function, *args):
        return await run_in_threadpool(function, *args)

    async def index(request: Request) -> Response:
        return FileResponse(static_dir / "index.html", headers={"Cache-Control": "no-store"})

    async def favicon(request: Request) -> Response:
        icon = static_dir / "favicon.ico"
        return FileResponse(icon) if icon.is_file() else Response(status_code=204)

    async def targets(request: Request) -> Response:
        return JSONResponse(bridge.targets())

    async def select(request: Request) -> Response:
        data = await _json_body(request, ("assistant", "robot"))
        names = {key: _string(data, key) for key in ("assistant", "robot") if key in data}
        return JSONResponse(await call(lambda: bridge.select(**names)))

    async def instruct(request: Request) -> Response:
        data = await _json_body(request, ("text",))
        return JSONResponse(await call(bridge.instruct, _string(data, "text")))

    async def audio(request: Request) -> Response:
        if _media_type(request) not in AUDIO_TYPES:
            raise UiError(f"send the recording as audio/wav (got "
                          f"{_media_type(request) or 'no content type'})", 415)
        data = await _read(request, MAX_AUDIO_BYTES)
        if not data:
            raise UiError("the recording is empty")
        return JSONResponse(await call(bridge.audio, data))

    async def stop(request: Request) -> Response:
        await _json_body(request)
        return JSONResponse(await call(bridge.estop, True))

    async def release(request: Request) -> Response:
        await _json_body(request)
        return JSONResponse(await call(bridge.estop, False))

    async def graph(request: Request) -> Response:
        return JSONResponse(await call(bridge.graph))

    async def tasks(request: Request) -> Response:
        return JSONResponse(await call(bridge.tasks))

    async def task(request: Request) -> Response:
        name = request.path_params["name"]
        if request.method == "DELETE":
            return JSONResponse(await call(bridge.delete, name))
        return JSONResponse(await call(bridge.task, name))

    async def run(request: Request) -> Response:
        await _json_body(request)
        return JSONResponse(await call(bridge.run, request.path_params["name"]))

    async def correct(request: Request) -> Response:
        await _json_body(request)
        return JSONResponse(await call(bridge.correct, request.path_params["name"]))

    async def rename(request: Request) -> Response:
        data = await _json_body(request, ("to",))
        return JSONResponse(await call(bridge.rename, request.path_params["name"],
                                       _string(data, "to")))

    async def speech_route(request: Request) -> Response:
        text = request.query_params.get("text")
        if text is None:
            raise UiError("give the words to say: /api/speech?text=WORDS")
        try:
            wav = await call(speech, text)
        except SpeechError as error:
            raise UiError(f"the robot's voice failed: {error}", 500) from None
        return Response(wav, media_type="audio/wav", headers={"Cache-Control": "no-store"})

    async def events_socket(websocket: WebSocket) -> None:
        if not await _accept(websocket):
            return
        queue = bridge.events.subscribe()
        try:
            for message in await call(bridge.greeting):
                await _send_json(websocket, message)
            await _pump(websocket, queue)
        finally:
            bridge.events.unsubscribe(queue)

    async def camera_socket(websocket: WebSocket) -> None:
        if not await _accept(websocket):
            return
        queue = bridge.frames.subscribe()
        try:
            if bridge.camera.error:
                await _send_json(websocket, {"type": "error", "error": bridge.camera.error})
            await _pump(websocket, queue)
        finally:
            bridge.frames.unsubscribe(queue)

    async def on_error(request: Request, error: Exception) -> Response:
        if isinstance(error, UiError):
            return _error(str(error), error.status)
        if isinstance(error, HTTPException):
            return _error(error.detail, error.status_code)
        if isinstance(error, TeachbotError):
            return _error(str(error), 400)  # the input was refused
        return _error(f"internal error: {error!r}", 500)

    routes = [
        Route("/", index),
        Route("/favicon.ico", favicon),
        Route("/api/targets", targets),
        Route("/api/select", select, methods=["POST"]),
        Route("/api/instruct", instruct, methods=["POST"]),
        Route("/api/audio", audio, methods=["POST"]),
        Route("/api/stop", stop, methods=["POST"]),
        Route("/api/release", release, methods=["POST"]),
        Route("/api/graph", graph),
        Route("/api/tasks", tasks),
        Route("/api/tasks/{name}", task, methods=["GET", "DELETE"]),
        Route("/api/tasks/{name}/run", run, methods=["POST"]),
        Route("/api/tasks/{name}/correct", correct, methods=["POST"]),
        Route("/api/tasks/{name}/rename", rename, methods=["POST"]),
        Route("/api/speech", speech_route),
        WebSocketRoute("/ws", events_socket),
        WebSocketRoute("/ws/camera", camera_socket),
        Mount("/static", StaticFiles(directory=static_dir, check_dir=False), name="static"),
    ]
    hosts = list(allowed_hosts or LOOPBACK_HOSTS)
    return Starlette(routes=routes,
                     middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts)],
                     exception_handlers={TeachbotError: on_error, HTTPException: on_error,
                                         Exception: on_error})


async def _accept(websocket: WebSocket) -> bool:
    """Accept a WebSocket from the page's own origin (or from a client that names none);
    close one from another origin."""
    origin = websocket.headers.get("origin")
    host = websocket.headers.get("host", "")
    if origin is not None and urlsplit(origin).netloc != host:
        await websocket.close(code=1008, reason="another origin")
        return False
    await websocket.accept()
    return True


async def _send_json(websocket: WebSocket, message: dict) -> None:
    await websocket.send_text(json.dumps({**message, "sent": time.time()}))


async def _pump(websocket: WebSocket, queue: asyncio.Queue) -> None:
    """Send what comes on `queue` until the client goes away (its reads are drained)."""

    async def drain() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return

    reader = asyncio.create_task(drain())
    try:
        while not reader.done():
            getter = asyncio.create_task(queue.get())
            done, _ = await asyncio.wait({getter, reader}, return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                return
            message = getter.result()
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await _send_json(websocket, message)
    except (WebSocketDisconnect, RuntimeError):
        pass  # the client went away while a message was being sent
    finally:
        reader.cancel()
