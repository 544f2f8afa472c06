"""The live view: a run's topics on a Foxglove WebSocket server, as a Foxglove client sees them."""

from __future__ import annotations

import asyncio
import json
import socket

import websockets

from milo.nav.controller import CostmapNav
from milo.runtime.session import SessionConfig, run_session
from milo.runtime.view import LiveView


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _advertised(url: str) -> set[str]:
    topics: set[str] = set()
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
        try:
            while True:
                msg = await asyncio.wait_for(ws.recv(), 1.0)
                if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                    topics |= {c["topic"] for c in json.loads(msg)["channels"]}
        except TimeoutError:
            return topics


def test_a_run_is_live_on_the_foxglove_server(make_backend, pipeline):
    view = LiveView(port=_free_port()).start()
    try:
        run_session(make_backend(), CostmapNav(), pipeline, SessionConfig(max_duration_s=1.5), sinks=(view,))
        topics = asyncio.run(_advertised(view.url))
    finally:
        view.close()
    assert {"/bev", "/camera/image", "/lidar", "/command", "/state", "/tf"} <= topics
