"""The web server of `armctl ui` (aiohttp: HTTP and websockets in one package) and its loop.

Two threads share a `Hub`: the control loop (`run_loop`, the thread that owns the session: it
drains the page's commands before every cycle, runs the controller and the A2 scene, and
publishes a JSON snapshot at up to 50 Hz) and the server (`serve`, an asyncio loop in a thread of
its own: the page, its static files and one websocket per tab that sends the newest snapshot at
up to 50 Hz). Nothing in the server thread touches the controller.

Safety, as `move`/`teleop`: the session holds the port lock and applies ``control.on_exit`` on
every way out. One tab controls at a time (the first to ask); any number watch. A tab that
closes (a clean websocket close) leaves the arm holding and control free; a connection that
stops answering the server's pings (`LOST_S`) or breaks without a close is a lost operator, and
the run stops (the exit policy) within 0.5 s. Stop works from any tab.

Security: on 127.0.0.1 anyone on this machine may connect (as with teleop). Bound to any other
address, a random token printed at start is required by the page and the websocket, and the
websocket's Origin must be the page's own. Static files come from `static/` only.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import hmac
import ipaddress
import json
import math
import queue
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aiohttp import WSCloseCode, WSMsgType, web

STATIC = Path(__file__).with_name("static")
# The server pings every tab every PING_S and counts a tab that has sent nothing (no pong, no
# message) for LOST_S as lost: if it was the controlling tab, the arm stops, within 0.5 s of its
# last word. Browsers answer pings in their network stack, not in the page's JavaScript, so a
# tab in the background (whose timers Chrome slows to 1 Hz) is not "lost"; four pings in a row
# must go unanswered, so a loaded machine's hiccup is not either.
PING_S = 0.1
LOST_S = 0.4
SEND_PERIOD_S = 0.02  # snapshots to each tab at up to 50 Hz; the page draws at its own rate
STATS_EVERY_S = 0.5  # the loop's rate and worst cycle, recomputed this often
MAX_STEPS = 100  # iterations one Step may ask for: the control cycle runs them
CLEAN_CLOSES = (WSCloseCode.OK, WSCloseCode.GOING_AWAY)

def needs_token(host: str) -> bool:
    """Only 127.0.0.1 (the default) is open without the token; any other address needs it."""
    return host not in ("127.0.0.1", "localhost")


def check_host(host: str) -> None:
    """Refuse a bind address that is not an IP literal or localhost (no name lookups)."""
    from armctl.errors import InputError

    if host == "localhost":
        return
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise InputError(f"--host {host!r}: give an IP address such as 127.0.0.1") from None


@dataclass
class Client:
    id: int
    said_bye: bool = False  # the page said it is closing (pagehide): a clean end
    heard: float = 0.0  # the server loop's time of its last frame (a pong or a message)
    lost: bool = False  # dropped by the server for not answering


class Hub:
    """What the two threads share. Commands go one way (queue), snapshots the other (a string
    replaced whole), the client table under a lock."""

    def __init__(self, description: dict[str, Any], token: str | None,
                 lost_s: float = LOST_S) -> None:
        self.description = description
        self.token = token
        self.lost_s = lost_s  # a tab silent this long is a lost operator
        self.commands: queue.SimpleQueue[tuple[int, dict[str, Any], float]] = queue.SimpleQueue()
        self.snapshot = "{}"
        self.seq = 0
        self.lock = threading.Lock()
        self.clients: dict[int, Client] = {}
        self.controller: int | None = None
        self._next_id = 1
        self.stop_reason: str | None = None  # set once: the loop ends and applies on_exit
        self.finished = threading.Event()  # the session is over (the arm is in on_exit state)
        # per drag: (page event -> server received, received -> goals written), ms
        self.latencies_ms: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=10_000)

    # --- clients (server thread) -------------------------------------------------------------

    def join(self) -> Client:
        with self.lock:
            c = Client(self._next_id)
            self._next_id += 1
            self.clients[c.id] = c
            if self.controller is None:
                self.controller = c.id
            return c

    def take_control(self, cid: int) -> bool:
        with self.lock:
            if self.controller is None and cid in self.clients:
                self.controller = cid
            return self.controller == cid

    def leave(self, cid: int, clean: bool) -> None:
        """A tab went away: a clean close holds the arm; a broken connection stops it."""
        with self.lock:
            c = self.clients.pop(cid, None)
            clean = clean and not (c is not None and c.lost)
            was = self.controller == cid
            if was:
                self.controller = None
        if was and c is not None:
            if clean or c.said_bye:
                self.commands.put((cid, {"type": "hold", "why": "the controlling tab closed"},
                                   time.time()))
            else:
                self.request_stop("the controlling tab's connection was lost")

    def may_act(self, cid: int, msg: dict[str, Any]) -> bool:
        """Note a message; True if it may act (controller, or a Stop from anyone)."""
        with self.lock:
            c = self.clients.get(cid)
            if c is None:
                return False
            if msg.get("type") == "bye":
                c.said_bye = True
            return msg.get("type") == "stop" or self.controller == cid

    def roles(self) -> dict[str, Any]:
        with self.lock:
            return {"controller": self.controller, "viewers": len(self.clients)
                    - (self.controller is not None)}

    # --- the loop's side -----------------------------------------------------------------------

    def request_stop(self, reason: str) -> None:
        with self.lock:
            if self.stop_reason is None:
                self.stop_reason = reason

    def publish(self, state: dict[str, Any]) -> None:
        state["seq"] = self.seq + 1
        state["roles"] = self.roles()
        state["stopped"] = self.stop_reason if self.finished.is_set() else None
        self.snapshot = json.dumps(state, allow_nan=False, separators=(",", ":"))
        self.seq += 1


# --- the control loop --------------------------------------------------------------------------


def run_loop(hub: Hub, live: Any, scene: Any, *, teach_per_cycle: int = 1) -> str:
    """Cycle until a Stop (or a lost operator); returns why it stopped. The caller's session
    then applies the exit policy. Runs in the thread that owns the session."""
    stats_at = published_at = -math.inf
    stats: dict[str, Any] = {}
    while True:
        received: list[tuple[float, float]] = []  # (page's send time, received), epoch s
        while True:
            try:
                cid, msg, t_recv = hub.commands.get_nowait()
            except queue.Empty:
                break
            if msg.get("type") == "stop":
                hub.request_stop(str(msg.get("why") or "Stop pressed in the browser"))
                continue
            sent = _apply(live, scene, hub, msg)
            if sent is not None and msg.get("type") == "drag":
                received.append((sent, t_recv))
        if hub.stop_reason is not None:
            return hub.stop_reason
        scene.tick(teach_per_cycle)
        started = time.time()
        cyc = live.tick()
        written = started + cyc.work_s  # the goals were written within the cycle's work
        for t_page, t_recv in received:
            hub.latencies_ms.append(((t_recv - t_page) * 1e3, (written - t_recv) * 1e3))
        now = time.monotonic()
        if now - published_at < SEND_PERIOD_S:
            continue  # the tabs get 50 snapshots a second at most; building one costs ~0.8 ms
        published_at = now
        live_state = live.snapshot(with_stats=now - stats_at >= STATS_EVERY_S)
        if "rate_hz" in live_state:
            stats_at = now
            stats = {k: live_state[k]
                     for k in ("rate_hz", "worst_ms", "overruns", "bus_bound", "stalled",
                               "cycles")}
        live_state.update(stats)
        hub.publish({"live": live_state, "teach": scene.snapshot()})


def _number(msg: dict[str, Any], key: str, default: float | None = None) -> float | None:
    v = msg.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float):
        return default
    return float(v)


def _apply(live: Any, scene: Any, hub: Hub, msg: dict[str, Any]) -> float | None:
    """One command from the page; returns the page's send time of a drag (epoch s), if any.
    Bad input is answered in the snapshot's message, never with an exception."""
    from armctl.errors import ArmctlError

    kind = msg.get("type")
    x, y = _number(msg, "x", math.nan), _number(msg, "y", math.nan)
    try:
        link = int(_number(msg, "link", -1) or 0)
        if kind == "drag":
            live.drag(link, x, y)
            t = _number(msg, "t")
            return None if t is None else t / 1000.0
        if kind == "hold":
            live.hold()
        elif kind == "resume":
            live.resume()
        elif kind == "key" and isinstance(msg.get("key"), str):
            if msg["key"] == "q":
                hub.request_stop("q pressed in the browser")
            elif msg["key"] == "h":
                live.home()  # teleop's home, and the locks let go
            else:
                live.key(msg["key"])
        elif kind == "lock":
            live.toggle_lock(link)
        elif kind == "home":
            live.home()
        elif kind == "torque":
            live.torque(bool(msg.get("on")))
        elif kind == "settings":
            live.settings(msg.get("method"), msg.get("avoidance"), _number(msg, "damping"))
        elif kind == "teach_drag":
            scene.set_drag(link, x, y)
        elif kind == "teach_release":
            scene.release()
        elif kind == "teach_lock":
            scene.toggle_lock(link)
        elif kind == "teach_settings":
            scene.set_settings(msg.get("method"), msg.get("avoidance"),
                               _number(msg, "damping"), _number(msg, "margin"))
        elif kind == "teach_step":
            scene.step(min(MAX_STEPS, max(1, int(_number(msg, "n", 1) or 1))))
        elif kind == "teach_run":
            scene.running = bool(msg.get("on"))
        elif kind == "teach_add":
            scene.add_circle(x, y, _number(msg, "r", 0.02))
        elif kind == "teach_move":
            scene.move_obstacle(int(_number(msg, "index", -1) or 0), x, y, _number(msg, "r"))
        elif kind == "teach_delete":
            scene.delete_obstacle(int(_number(msg, "index", -1) or 0))
        elif kind == "teach_load":
            scene.load(str(msg.get("text", "")), str(msg.get("name", "scene.yaml")))
        elif kind == "teach_save":
            scene.save("a2" if msg.get("kind") == "a2" else "problem")
        elif kind == "teach_reset":
            scene.reset()
    except (ArmctlError, IndexError, ValueError, TypeError, OverflowError) as exc:
        scene.note(f"{kind}: {exc}")
    return None


# --- the server ------------------------------------------------------------------------------


HUB = web.AppKey("hub", Hub)
SOCKETS = web.AppKey("sockets", set)


def make_app(hub: Hub) -> web.Application:
    app = web.Application()
    app[HUB] = hub
    app[SOCKETS] = set()
    app.router.add_get("/", index)
    app.router.add_get("/ws", websocket)
    app.router.add_static("/static/", STATIC, follow_symlinks=False, show_index=False)
    return app


def _host_ok(request: web.Request) -> bool:
    """The page must be asked for by address (an IP literal or localhost), never by another
    name: a site whose name is made to resolve to this machine (DNS rebinding) would otherwise
    be same-origin with the page and drive the arm through a visitor's browser."""
    name = request.url.host or ""
    if name == "localhost":
        return True
    try:
        ipaddress.ip_address(name.strip("[]"))
    except ValueError:
        return False
    return True


def _token_ok(hub: Hub, request: web.Request) -> bool:
    if not _host_ok(request):
        return False
    if hub.token is None:
        return True
    given = request.query.get("token", "")
    return hmac.compare_digest(given.encode(), hub.token.encode())


async def index(request: web.Request) -> web.StreamResponse:
    hub = request.app[HUB]
    if not _token_ok(hub, request):
        return web.Response(status=403, text="armctl ui: this server needs the token printed "
                            "when it started; open the address it printed (with ?token=...)\n")
    return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})


def _origin_ok(request: web.Request) -> bool:
    """A browser's websocket must come from this server's own page (no other site may drive
    the arm through the visitor's browser). Clients without an Origin are not browsers."""
    origin = request.headers.get("Origin")
    if origin is None:
        return True
    return origin == f"{request.scheme}://{request.host}"


async def websocket(request: web.Request) -> web.StreamResponse:
    hub = request.app[HUB]
    if not _token_ok(hub, request):
        return web.Response(status=403, text="token required\n")
    if not _origin_ok(request):
        return web.Response(status=403, text="websocket from another origin refused\n")
    ws = web.WebSocketResponse(max_msg_size=4 * 1024 * 1024, autoping=False)
    await ws.prepare(request)
    request.app[SOCKETS].add(ws)
    client = hub.join()
    loop = asyncio.get_running_loop()
    client.heard = loop.time()
    await ws.send_json({"type": "hello", "id": client.id, "description": hub.description})
    sender = asyncio.ensure_future(_send_snapshots(ws, hub, client))
    try:
        async for msg in ws:
            client.heard = loop.time()
            if msg.type == WSMsgType.PING:
                await ws.pong(msg.data)
            if msg.type != WSMsgType.TEXT:
                continue
            try:
                data = json.loads(msg.data)
            except json.JSONDecodeError:
                continue
            if not isinstance(data, dict):
                continue
            if data.get("type") == "control":
                hub.take_control(client.id)
                continue
            if hub.may_act(client.id, data) and data.get("type") != "bye":
                hub.commands.put((client.id, data, time.time()))
    finally:
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await sender
        request.app[SOCKETS].discard(ws)
        hub.leave(client.id, clean=ws.close_code in CLEAN_CLOSES)
    return ws


async def _send_snapshots(ws: web.WebSocketResponse, hub: Hub, client: Client) -> None:
    """The newest snapshot at up to 50 Hz, a ping every PING_S, and the lost-tab check."""
    loop = asyncio.get_running_loop()
    seq = -1
    next_ping = 0.0
    while not ws.closed:
        now = loop.time()
        if now - client.heard > hub.lost_s:
            await asyncio.sleep(0.01)  # let frames that arrived while this loop was late in
            if loop.time() - client.heard > hub.lost_s + 0.01:
                client.lost = True
                await ws.close(code=WSCloseCode.POLICY_VIOLATION, message=b"no answer to pings")
                return
        if now >= next_ping:
            next_ping = now + PING_S
            await ws.ping()
        if hub.seq != seq:
            seq = hub.seq
            await ws.send_str(hub.snapshot)
        await asyncio.sleep(SEND_PERIOD_S)


class Server:
    """The aiohttp app on its own event loop in a daemon thread."""

    def __init__(self, hub: Hub, host: str, port: int) -> None:
        self.hub, self.host, self.port = hub, host, port
        self._loop = asyncio.new_event_loop()
        self._runner: web.AppRunner | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="armctl-ui-http", daemon=True)

    def start(self) -> None:
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            from armctl.errors import InputError

            raise InputError(f"cannot serve on {self.host}:{self.port}: {self._error}")

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._runner = web.AppRunner(make_app(self.hub), handle_signals=False,
                                         access_log=None)
            self._loop.run_until_complete(self._runner.setup())
            site = web.TCPSite(self._runner, self.host, self.port)
            self._loop.run_until_complete(site.start())
            server = site._server
            if self.port == 0 and server is not None and server.sockets:
                self.port = server.sockets[0].getsockname()[1]
        except OSError as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_forever()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        query = f"/?token={self.hub.token}" if self.hub.token else "/"
        return f"http://{host}:{self.port}{query}"

    def stop(self) -> None:
        if not self._thread.is_alive():
            return

        async def shutdown() -> None:
            if self._runner is not None:
                for app in self._runner.app, :
                    for ws in list(app[SOCKETS]):
                        await ws.close(code=WSCloseCode.GOING_AWAY, message=b"armctl ui ended")
                await self._runner.cleanup()

        fut = asyncio.run_coroutine_threadsafe(shutdown(), self._loop)
        with contextlib.suppress(Exception):
            fut.result(5)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)
        if not self._thread.is_alive():
            self._loop.close()


def new_token(host: str) -> str | None:
    return secrets.token_urlsafe(16) if needs_token(host) else None


def run_ui(config: Any, port: str | None = None, *, host: str = "127.0.0.1",
           http_port: int = 8477, log_path: Any = None,
           on_ready: Callable[[Server, Hub, Any, Any], None] | None = None,
           linger_s: float = 0.3, lost_s: float = LOST_S) -> str:
    """Serve the page and drive the arm until Stop (or a lost operator, Ctrl-C, SIGTERM);
    returns why it stopped. The arm ends in ``control.on_exit`` state whatever happens.
    `lost_s`: how long the controlling tab may go silent before it counts as lost."""
    from armctl.errors import ArmctlError
    from armctl.ui.session import arm_description, live_session
    from armctl.ui.teach import TeachScene

    check_host(host)
    settings = config.control.solver_settings()
    hub = Hub(arm_description(config, settings.margin), new_token(host), lost_s)
    server = Server(hub, host, http_port)
    server.start()
    reason = "interrupted"
    final: Any = None
    error: BaseException | None = None
    try:
        scene = TeachScene(config.arm, config.home(), config.obstacles, settings)
        scene.warm_up()  # before the session arms the servos' watchdog
        with live_session(config, port, log_path=log_path) as live:
            final = live
            if on_ready is not None:
                on_ready(server, hub, live, scene)
            reason = run_loop(hub, live, scene)
    except ArmctlError as exc:
        reason, error = str(exc), exc
    except KeyboardInterrupt as exc:
        reason, error = "interrupted (Ctrl-C)", exc
    finally:
        hub.request_stop(reason)
        hub.finished.set()
        with contextlib.suppress(Exception):
            state = json.loads(hub.snapshot) if hub.snapshot != "{}" else {}
            if final is not None:
                state["live"] = final.snapshot(with_stats=True)
            hub.publish(state)
            time.sleep(linger_s)  # let the tabs see that it stopped, and why
        server.stop()
    if error is not None:
        raise error
    return hub.stop_reason or reason


@dataclass
class Background:
    """`run_ui` in a thread of its own (benchmarks, tests): the page's address, the hub, the
    live arm, the A2 scene and the simulated servos, and how it ended."""

    url: str
    hub: Hub
    live: Any
    scene: Any
    chain: Any  # the simulated servos (None on a real port)
    thread: threading.Thread
    result: list[Any]

    def stop(self, why: str = "stopped by its caller") -> None:
        self.hub.request_stop(why)
        self.thread.join(30)


def start_background(config: Any, host: str = "127.0.0.1", port: str | None = None,
                     timeout_s: float = 120.0, lost_s: float = LOST_S) -> Background:
    """Start `run_ui` on a free TCP port in a thread (the session's SIGTERM hook is a no-op
    off the main thread) and return once the page can be opened."""
    ready = threading.Event()
    box: dict[str, Any] = {}
    result: list[Any] = []

    def on_ready(server: Server, hub: Hub, live: Any, scene: Any) -> None:
        box.update(url=server.url, hub=hub, live=live, scene=scene, chain=live.sim_chain)
        ready.set()

    def run() -> None:
        try:
            result.append(run_ui(config, port, host=host, http_port=0, on_ready=on_ready,
                                 linger_s=0.05, lost_s=lost_s))
        except BaseException as exc:  # handed to the caller
            result.append(exc)
            ready.set()

    thread = threading.Thread(target=run, name="armctl-ui-loop", daemon=True)
    thread.start()
    if not ready.wait(timeout_s):
        raise TimeoutError(f"armctl ui did not start within {timeout_s:g} s")
    if not box:
        raise result[0]
    return Background(thread=thread, result=result, **box)
