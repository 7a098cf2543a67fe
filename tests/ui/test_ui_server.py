"""The server without a browser: tokens, origins, static files, one controller, lost tabs."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any
from urllib.parse import urlsplit

import aiohttp
import numpy as np
import pytest

from armctl.kinematics.fk import forward
from armctl.ui.server import check_host, needs_token

from .conftest import start_ui, torque_off_config


def _base(url: str) -> str:
    u = urlsplit(url)
    return f"{u.scheme}://{u.netloc}"


async def _drain(ws: Any) -> None:
    """Read (and so answer the server's pings) as a browser does, until the socket closes."""
    async for _ in ws:
        pass


async def _get(url: str, **kw: Any) -> tuple[int, str]:
    async with aiohttp.ClientSession() as s, s.get(url, **kw) as r:
        return r.status, await r.text()


def test_only_127_0_0_1_is_open_without_a_token() -> None:
    assert not needs_token("127.0.0.1")
    assert needs_token("127.0.0.2") and needs_token("0.0.0.0") and needs_token("::1")
    from armctl.errors import InputError

    with pytest.raises(InputError, match="give an IP address"):
        check_host("example.com")


def test_a_server_on_another_address_refuses_what_lacks_the_token() -> None:
    r = start_ui(host="127.0.0.2")
    try:
        token = r.hub.token
        assert token and f"token={token}" in r.url
        base = _base(r.url)

        async def check() -> None:
            assert (await _get(base + "/"))[0] == 403
            assert (await _get(base + "/?token=wrong"))[0] == 403
            status, text = await _get(r.url)
            assert status == 200 and "armctl ui" in text
            # the right token, asked for by a name instead of the address (DNS rebinding)
            assert (await _get(r.url, headers={"Host": "evil.example:80"}))[0] == 403
            async with aiohttp.ClientSession() as s:
                with pytest.raises(aiohttp.WSServerHandshakeError):
                    await s.ws_connect(base + "/ws")
                with pytest.raises(aiohttp.WSServerHandshakeError):  # another site's page
                    await s.ws_connect(f"{base}/ws?token={token}",
                                       origin="http://evil.example")
                ws = await s.ws_connect(f"{base}/ws?token={token}", origin=base)
                hello = json.loads((await ws.receive()).data)
                assert hello["type"] == "hello"
                await ws.close()

        asyncio.run(check())
    finally:
        r.stop()


def test_only_the_static_folder_is_served() -> None:
    r = start_ui()
    try:
        base = _base(r.url)

        async def check() -> None:
            status, text = await _get(base + "/static/app.js")
            assert status == 200 and "requestAnimationFrame" in text
            assert (await _get(base + "/"))[0] == 200
            assert (await _get(base + "/", headers={"Host": "rebound.example:8477"}))[0] == 403
            for sneaky in ("/static/../server.py", "/static/%2e%2e/server.py",
                           "/static/..%2fserver.py", "/static/../../config.py"):
                status, text = await _get(base + sneaky)
                assert status in (403, 404), sneaky
                assert "def run_ui" not in text and "import" not in text

        asyncio.run(check())
    finally:
        r.stop()


def test_one_tab_controls_the_others_watch_and_a_closed_tab_leaves_the_arm_holding() -> None:
    r = start_ui()
    try:
        base = _base(r.url)
        n = r.live.arm.n

        async def check() -> None:
            async with aiohttp.ClientSession() as s:
                a = await s.ws_connect(base + "/ws")
                b = await s.ws_connect(base + "/ws")
                ha = json.loads((await a.receive()).data)
                hb = json.loads((await b.receive()).data)
                readers = [asyncio.ensure_future(_drain(w)) for w in (a, b)]
                # the viewer's drag is ignored, the controller's taken
                await b.send_json({"type": "drag", "link": n - 1, "x": 0.05, "y": 0.15})
                await asyncio.sleep(0.3)
                assert r.live.teleop.state.target != (0.05, 0.15)
                await a.send_json({"type": "drag", "link": n - 1, "x": 0.12, "y": 0.12})
                await asyncio.sleep(0.3)
                assert r.live.teleop.state.target == pytest.approx((0.12, 0.12))
                state = json.loads(r.hub.snapshot)
                assert state["roles"] == {"controller": ha["id"], "viewers": 1}
                await a.close()  # a clean close: the arm holds, the session goes on
                await asyncio.sleep(0.3)
                assert r.live.c.holding and r.hub.stop_reason is None
                assert json.loads(r.hub.snapshot)["roles"]["controller"] is None
                await b.send_json({"type": "control"})
                await asyncio.sleep(0.1)
                assert json.loads(r.hub.snapshot)["roles"]["controller"] == hb["id"]
                await b.close()
                await asyncio.gather(*readers)

        asyncio.run(check())
        assert r.thread.is_alive()
    finally:
        r.stop()


def test_a_lost_connection_of_the_controlling_tab_stops_the_arm_within_half_a_second(
) -> None:
    r = start_ui(torque_off_config())
    try:
        base = _base(r.url)

        async def check() -> float:
            # A client that does not answer the server's pings: a network that went away
            # without closing the connection.
            async with aiohttp.ClientSession() as s:
                ws = await s.ws_connect(base + "/ws", autoping=False)
                await ws.receive()
                await ws.send_json({"type": "drag", "link": 2, "x": 0.18, "y": -0.06})
                last = time.monotonic()  # its last word
                while r.hub.stop_reason is None and time.monotonic() - last < 5:
                    await asyncio.sleep(0.005)
                took = time.monotonic() - last
                await ws.close()
                return took

        took = asyncio.run(check())
        assert "connection was lost" in (r.hub.stop_reason or "")
        assert took < 0.5
        r.thread.join(30)
        assert not any(r.chain.servo(i).torque_enabled for i in r.live.config.ids)  # on_exit
        assert "connection was lost" in r.result[0]
    finally:
        if r.thread.is_alive():
            r.stop()


def test_a_watching_tab_can_stop_the_arm_but_not_drive_it() -> None:
    r = start_ui(torque_off_config())
    try:
        base = _base(r.url)

        async def check() -> None:
            async with aiohttp.ClientSession() as s:
                a = await s.ws_connect(base + "/ws")
                b = await s.ws_connect(base + "/ws")
                await a.receive()
                await b.receive()
                readers = [asyncio.ensure_future(_drain(w)) for w in (a, b)]
                await b.send_json({"type": "home"})
                await b.send_json({"type": "stop", "why": "Stop pressed in a watching tab"})
                await asyncio.gather(*readers)  # the server ends and closes both

        asyncio.run(check())
        r.thread.join(30)
        assert r.result == ["Stop pressed in a watching tab"]
        assert "homing" not in r.live.teleop.state.message  # the watcher's Home was ignored
        assert not any(r.chain.servo(i).torque_enabled for i in r.live.config.ids)
    finally:
        if r.thread.is_alive():
            r.stop()


def test_commands_from_the_page_never_raise_and_bad_ones_say_why() -> None:
    r = start_ui()
    try:
        base = _base(r.url)

        async def check() -> None:
            async with aiohttp.ClientSession() as s:
                ws = await s.ws_connect(base + "/ws")
                await ws.receive()
                reader = asyncio.ensure_future(_drain(ws))
                for msg in ({"type": "drag", "link": 99, "x": 1, "y": 1},
                            {"type": "drag", "link": 2, "x": "a"},
                            {"type": "teach_move", "index": 42, "x": 0, "y": 0},
                            {"type": "teach_add", "x": 0.1, "y": 0.1, "r": -1},
                            '{"type": "drag", "link": Infinity, "x": 0.1, "y": 0.1}',
                            '{"type": "teach_step", "n": 1e12}',
                            {"type": "teach_load", "name": "x.yaml", "text": "arm: [1"},
                            {"type": "key", "key": "m"}, "not json", [1, 2],
                            {"type": "lock", "link": 1}, {"type": "lock", "link": 1}):
                    await ws.send_str(msg if isinstance(msg, str) else json.dumps(msg))
                await asyncio.sleep(0.4)
                await ws.close()
                await reader

        asyncio.run(check())
        assert r.thread.is_alive() and r.hub.stop_reason is None
        assert r.live.c.settings.method == "sdls"  # m after dls
        assert not r.live.locks and not any(t.held for t in r.live.c.targets)  # unlocked again
        assert "not valid YAML" in r.scene.message
        q = r.live.c.q_cmd
        assert np.all(q >= r.live.c.lower) and np.all(q <= r.live.c.upper)
        assert forward(r.live.arm, q).tips.shape == (3, 2)
    finally:
        r.stop()


def test_the_command_refuses_bad_flags_with_one_line(capsys) -> None:
    from armctl.cli import main

    assert main(["ui", "--host", "example.com"]) == 2
    assert main(["ui", "--http-port", "70000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["armctl ui: --host 'example.com': give an IP address such as 127.0.0.1",
                   "armctl ui: --http-port must be 0..65535, got 70000"]


def test_a_taken_http_port_is_refused_before_the_arm_is_touched() -> None:
    import socket

    from armctl.config import default_config
    from armctl.errors import InputError
    from armctl.ui.server import run_ui

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(InputError, match=f"cannot serve on 127.0.0.1:{port}"):
            run_ui(default_config(), http_port=port)
