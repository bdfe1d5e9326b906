"""The console's web server: aiohttp on an asyncio loop of its own, in a thread beside the ROS executor.

The page at `/` (static files shipped in this package), a WebSocket `/ws` streaming the view (a JSON
message with the frame's stamp, size and the tracker's result on it, then the JPEG), and the commands
`POST /api/target`, `POST /api/stop`, `POST /api/manual` (a held push of pan, tilt, zoom) and
`POST /api/centre` (a clicked pixel). Each viewer gets the newest frame only: a slow browser skips
frames, it never queues them. A page's WebSocket closing releases any manual motion.
"""
import asyncio
import concurrent.futures
import importlib.resources
import json
import socket
import threading
from dataclasses import dataclass
from typing import Callable, Optional, Protocol, Set, Tuple

from aiohttp import web

from ..tracking.frame_buffer import FRAMES_KEPT
from ..tracking.tracker_parameters import check_box_in_frame, DEFAULT_MIN_SIDE
from . import access
from .frame_view import Stamp, ViewFrame
from .manual_body import parse_centre, parse_manual
from .target_body import BodyError, parse_target
from .tracker_status import FrameResult, TargetRequest

ANSWER_TIMEOUT_S = 5.0   # how long a command waits for the tracker's answer
STATUS_PERIOD_S = 0.5    # the status still reaches the page this often when no frame comes
MAX_BODY_BYTES = 16 * 1024
MAX_VIEWERS = 8
STATIC = {'/': ('index.html', 'text/html'), '/console.js': ('console.js', 'text/javascript'),
          '/console.css': ('console.css', 'text/css')}
HEADERS = {'Cache-Control': 'no-store', 'X-Content-Type-Options': 'nosniff',
           'Content-Security-Policy': "default-src 'self'; img-src 'self' blob:; connect-src 'self'; "
                                      "frame-ancestors 'none'"}


class Unavailable(RuntimeError):
    """The tracker cannot be reached for a command; the message says why."""


class ConsoleBackend(Protocol):
    """What the server needs of the node."""

    def next_view(self) -> Optional[Tuple[ViewFrame, Optional[FrameResult]]]:
        """Encode the frame to show next, or None when there is nothing new (called in a worker thread)."""

    def status(self) -> dict:
        """Return the tracker's pace and state (TrackerStatus.summary)."""

    def shown_frame_size(self, stamp: Stamp) -> Optional[Tuple[int, int]]:
        """Width and height of a frame recently sent to a page, None when no such frame was."""

    def frames_since(self, stamp: Stamp) -> int:
        """Return how many frames arrived after the one of `stamp`."""

    def send_target(self, box, stamp: Stamp) -> TargetRequest:
        """Send the target to the tracker (Unavailable when nobody listens)."""

    def request_stop(self):
        """Call the tracker's stop service; return its rclpy future (Unavailable when not offered)."""

    def send_manual(self, push: Tuple[float, float, float]) -> None:
        """Send a held push (pan, tilt, zoom in [-1, 1]) to the controller (Unavailable: nobody listens)."""

    def send_centre(self, point: Tuple[float, float], stamp: Stamp) -> None:
        """Ask the controller to bring `point` of the frame of `stamp` to the centre (or Unavailable)."""

    def release_manual(self) -> None:
        """Stop any manual motion (a page went away)."""


@dataclass(frozen=True)
class ServerSettings:
    host: str
    port: int
    token: str
    max_fps: float


class _Viewer:
    """One open page: the newest message waiting for it, sent as soon as the previous one went out."""

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.latest: Optional[Tuple[str, Optional[bytes]]] = None
        self.ready = asyncio.Event()

    def offer(self, meta: str, jpeg: Optional[bytes]) -> None:
        self.latest = (meta, jpeg)   # replaces one not sent yet
        self.ready.set()

    async def send_forever(self) -> None:
        try:
            while not self.ws.closed:
                await self.ready.wait()
                self.ready.clear()
                meta, jpeg = self.latest
                await self.ws.send_str(meta)
                if jpeg is not None:
                    await self.ws.send_bytes(jpeg)
        except ConnectionResetError:   # the page went away mid-frame: its reader ends the stream
            pass


class WebServer:
    """Serves the console until `stop`; `start` returns once it listens (ValueError when it cannot)."""

    def __init__(self, backend: ConsoleBackend, settings: ServerSettings,
                 warn: Callable[[str], None]) -> None:
        self.backend, self.settings, self._warn = backend, settings, warn
        folder = importlib.resources.files(__package__) / 'static'
        self._static = {path: ((folder / name).read_bytes(), kind) for path, (name, kind) in STATIC.items()}
        self._viewers: Set[_Viewer] = set()
        self._encoder = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix='console_encoder')
        self._thread: Optional[threading.Thread] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._stopping: Optional[asyncio.Event] = None
        self._listening = threading.Event()
        self._target_pending = False   # one target request at a time waits for the tracker
        self._failure: Optional[str] = None
        self.port: Optional[int] = None

    # --- life cycle (called from the node's thread) ---------------------------------------------
    def start(self, timeout: float = 15.0) -> None:
        self._thread = threading.Thread(target=self._serve, name='console_web', daemon=True)
        self._thread.start()
        if not self._listening.wait(timeout):
            raise ValueError(f'the web server did not start within {timeout:.0f} s')
        if self._failure:
            raise ValueError(self._failure)

    def stop(self, timeout: float = 2.0) -> None:
        if self._loop is not None and self._stopping is not None:
            self._loop.call_soon_threadsafe(self._stopping.set)
        if self._thread is not None:
            self._thread.join(timeout)
        self._encoder.shutdown(wait=False, cancel_futures=True)

    def url(self) -> str:
        """Return the address to open (with the token, which the page needs)."""
        host = self.settings.host
        if host in ('0.0.0.0', '::', ''):
            host = socket.gethostname()
        elif ':' in host:
            host = f'[{host}]'
        query = f'?token={self.settings.token}' if self.settings.token else ''
        return f'http://{host}:{self.port}/{query}'

    def _serve(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop, self._stopping = asyncio.get_running_loop(), asyncio.Event()
        app = web.Application(middlewares=[self._guard], client_max_size=MAX_BODY_BYTES)
        app.router.add_get('/ws', self._stream)
        app.router.add_get('/api/status', self._status)
        app.router.add_post('/api/target', self._target)
        app.router.add_post('/api/stop', self._stop)
        app.router.add_post('/api/manual', self._manual)
        app.router.add_post('/api/centre', self._centre)
        for path in STATIC:
            app.router.add_get(path, self._file)
        runner = web.AppRunner(app, handle_signals=False, access_log=None)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.settings.host, self.settings.port)
            await site.start()
        except OSError as exc:
            where = f'{self.settings.host}:{self.settings.port}'
            self._failure = f'cannot serve on {where}: {exc.strerror or exc}'
            self._listening.set()
            await runner.cleanup()
            return
        self.port = runner.addresses[0][1]
        self._listening.set()
        pump = asyncio.create_task(self._pump())
        await self._stopping.wait()
        pump.cancel()
        for viewer in list(self._viewers):
            await viewer.ws.close()
        await runner.cleanup()

    # --- the view ------------------------------------------------------------------------------
    async def _pump(self) -> None:
        """At most max_fps times a second, while a page is open: encode the frame to show, offer it."""
        loop = asyncio.get_running_loop()
        period, last_status = 1.0 / self.settings.max_fps, 0.0
        while True:
            began = loop.time()
            if self._viewers:
                try:
                    last_status = await self._offer_view(loop, began, last_status)
                except Exception as exc:  # noqa: B902 (the view must go on whatever one frame did)
                    self._warn(f'view: {exc}')
            await asyncio.sleep(max(0.0, period - (loop.time() - began)))

    async def _offer_view(self, loop, now: float, last_status: float) -> float:
        view = await loop.run_in_executor(self._encoder, self.backend.next_view)
        if view is None and now - last_status < STATUS_PERIOD_S:
            return last_status
        message = {'type': 'status', 'status': self.backend.status()}
        jpeg = None
        if view is not None:
            frame, result = view
            message.update(type='frame', stamp={'sec': frame.stamp[0], 'nanosec': frame.stamp[1]},
                           width=frame.width, height=frame.height, frame_id=frame.frame_id,
                           result=result.as_json() if result else None)
            jpeg = frame.jpeg
        text = json.dumps(message)
        for viewer in list(self._viewers):
            viewer.offer(text, jpeg)
        return now

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        if len(self._viewers) >= MAX_VIEWERS:
            return _error(503, f'{MAX_VIEWERS} pages are open already')
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
        await ws.prepare(request)
        viewer = _Viewer(ws)
        self._viewers.add(viewer)
        sender = asyncio.create_task(viewer.send_forever())
        try:
            async for _ in ws:   # the page sends nothing the console needs; read to notice the close
                pass
        finally:
            self._viewers.discard(viewer)
            sender.cancel()
            self.backend.release_manual()
        return ws

    # --- requests ------------------------------------------------------------------------------
    @web.middleware
    async def _guard(self, request: web.Request, handler) -> web.StreamResponse:
        """Refuse what access.refusal refuses; turn every HTTP error into JSON with its reason."""
        presented = access.presented_token(request.query, request.headers, request.cookies)
        origin = request.headers.get('Origin')
        refused = access.refusal(self.settings.token, presented, request.host, origin)
        if refused:
            return _error(*refused)
        try:
            return await handler(request)
        except web.HTTPException as exc:
            if exc.status < 400:
                raise
            return _error(exc.status, exc.text if exc.text and exc.text != exc.reason else exc.reason)

    async def _file(self, request: web.Request) -> web.Response:
        body, kind = self._static[request.path]
        response = web.Response(body=body, content_type=kind, charset='utf-8', headers=HEADERS)
        if self.settings.token and 'token' in request.query:
            response.set_cookie(access.COOKIE, self.settings.token, httponly=True, samesite='Strict')
        return response

    async def _status(self, request: web.Request) -> web.Response:
        return web.json_response(self.backend.status())

    async def _target(self, request: web.Request) -> web.Response:
        try:
            box, stamp = parse_target(await _json_body(request))
        except BodyError as exc:
            return _error(422, str(exc))
        size = self.backend.shown_frame_size(stamp)
        if size is None:
            return _not_shown(stamp)
        # The tracker's minimum with its default settings (it refuses a smaller box itself too).
        reason = check_box_in_frame(box, *size, min_side=DEFAULT_MIN_SIDE)
        if reason:
            return _error(422, reason)
        later = self.backend.frames_since(stamp)
        if later >= FRAMES_KEPT:
            return _error(409, f'the frame the box was drawn on is {later} frames old and tracker_node keeps '
                               f'the last {FRAMES_KEPT}: draw the box again')
        if self._target_pending:
            return _error(409, "another target request is waiting for the tracker's answer")
        self._target_pending = True
        try:
            pending = self.backend.send_target(box, stamp)
            if not await _until(lambda: pending.outcome is not None, ANSWER_TIMEOUT_S):
                return _error(504, f'the tracker did not answer in {ANSWER_TIMEOUT_S:.0f} s (see its log)')
        except Unavailable as exc:
            return _error(503, str(exc))
        finally:
            self._target_pending = False
        taken, text = pending.outcome
        return web.json_response({'ok': True, 'message': text}) if taken else _error(409, text)

    async def _stop(self, request: web.Request) -> web.Response:
        await _json_body(request)
        try:
            future = self.backend.request_stop()
        except Unavailable as exc:
            return _error(503, str(exc))
        if not await _until(future.done, ANSWER_TIMEOUT_S):
            return _error(504, f'the tracker\'s stop service did not answer within {ANSWER_TIMEOUT_S:.0f} s')
        result = future.result()
        return web.json_response({'ok': bool(result.success), 'message': result.message})

    async def _manual(self, request: web.Request) -> web.Response:
        try:
            push = parse_manual(await _json_body(request))
            self.backend.send_manual(push)
        except BodyError as exc:
            return _error(422, str(exc))
        except Unavailable as exc:
            return _error(503, str(exc))
        return web.json_response({'ok': True, 'message': ''})

    async def _centre(self, request: web.Request) -> web.Response:
        try:
            point, stamp = parse_centre(await _json_body(request))
        except BodyError as exc:
            return _error(422, str(exc))
        size = self.backend.shown_frame_size(stamp)
        if size is None:
            return _not_shown(stamp)
        if not (0 <= point[0] <= size[0] and 0 <= point[1] <= size[1]):
            return _error(422, f'point ({point[0]:g}, {point[1]:g}) is outside the {size[0]}x{size[1]} frame')
        try:
            self.backend.send_centre(point, stamp)
        except Unavailable as exc:
            return _error(503, str(exc))
        return web.json_response({'ok': True, 'message': 'centring'})


async def _json_body(request: web.Request) -> object:
    if request.content_type != 'application/json':
        raise web.HTTPUnsupportedMediaType(text=f'Content-Type must be application/json, '
                                                f'got {request.content_type or "none"}')
    try:
        return json.loads(await request.text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise web.HTTPBadRequest(text=f'body is not JSON: {exc}')


async def _until(condition: Callable[[], bool], timeout: float) -> bool:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not condition():
        if loop.time() > deadline:
            return False
        await asyncio.sleep(0.02)
    return True


def _not_shown(stamp: Stamp) -> web.Response:
    return _error(422, f'stamp {stamp[0]}.{stamp[1]:09d} is not a frame this console showed recently')


def _error(status: int, reason: str) -> web.Response:
    headers = dict(HEADERS, **({'WWW-Authenticate': 'Bearer'} if status == 401 else {}))
    return web.json_response({'error': reason}, status=status, headers=headers)
