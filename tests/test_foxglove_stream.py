"""``formtrack run --foxglove``: a run played to Foxglove over the SDK's WebSocket server.

A plain ``websockets`` client (subprotocol ``foxglove.sdk.v1``, on 127.0.0.1) gets
``serverInfo`` and the advertisements of the run's channels, subscribes, and receives every
sample; the player's pacing is checked on an injected clock (no wall-clock assertions)."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("foxglove")
import websockets

from formtrack.cli.export import foxglove_address
from formtrack.formats.stream import play, serve
from formtrack.scenario import load_scenario, parse_scenario
from formtrack.sim import simulate
from formtrack.workflows.export import run_data

WANTED = ["/formtrack/errors", "/formtrack/robot_1/pose"]
SAFETY_NET = 60.0  # s: only a hung server fails the test this way


async def _client(port: int, n_samples: int) -> dict[str, Any]:
    """Connect, read the advertisements, subscribe to WANTED, collect messages."""
    url = f"ws://127.0.0.1:{port}"
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
        info = json.loads(await ws.recv())
        channels: dict[str, dict[str, Any]] = {}
        while not set(WANTED) <= set(channels):
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        subs = [{"id": k, "channelId": channels[t]["id"]} for k, t in enumerate(WANTED)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in WANTED}
        while len(got[WANTED[0]]) < n_samples or len(got[WANTED[1]]) < n_samples:
            frame = await ws.recv()
            if isinstance(frame, bytes) and frame[0] == 1:  # message data
                sub, stamp = struct.unpack_from("<IQ", frame, 1)
                got[WANTED[sub]].append((stamp, frame[13:]))
        return {"info": info, "channels": channels, "got": got}


def test_a_run_plays_to_a_foxglove_client_at_its_pace() -> None:
    data = load_scenario("paper-exp3-sampled").to_dict()
    data["simulation"]["t_final"] = 1.6
    s = parse_scenario(data)
    traj = simulate(s)
    run = run_data(traj, s)
    view = serve(traj.n_robots, True, port=0, backlog=8192)
    delays: list[float] = []
    failure: list[BaseException] = []

    def player() -> None:
        try:  # a clock that never moves: each wait is the sample's time over the speed
            play(run, view, 2.5, clock=lambda: 100.0, sleep=delays.append, topics=WANTED, grace=0)
        except BaseException as exc:
            failure.append(exc)

    thread = threading.Thread(target=player, daemon=True)
    thread.start()
    try:
        T = traj.t.shape[0]
        out = asyncio.run(asyncio.wait_for(_client(view.server.port, T), SAFETY_NET))
    finally:
        view.stop()
        thread.join(SAFETY_NET)
    assert not failure and not thread.is_alive()
    assert out["info"]["op"] == "serverInfo" and out["info"]["name"] == "formtrack"
    assert out["channels"]["/formtrack/errors"]["schemaName"] == "formtrack.Errors"
    assert out["channels"]["/formtrack/robot_1/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert {"/formtrack/tf", "/formtrack/scene", "/formtrack/commands"} <= set(out["channels"])
    ns = [round(float(t) * 1e9) for t in traj.t]
    errors = out["got"]["/formtrack/errors"]
    assert [stamp for stamp, _ in errors] == ns
    assert [stamp for stamp, _ in out["got"]["/formtrack/robot_1/pose"]] == ns
    ex = np.array([json.loads(payload)["ex"] for _, payload in errors])
    np.testing.assert_array_equal(ex, traj.errors[..., 0])
    np.testing.assert_allclose(delays, (traj.t[1:] - traj.t[0]) / 2.5, rtol=0, atol=1e-12)


def test_the_old_subprotocol_alone_is_refused() -> None:
    view = serve(3, False, port=0)

    async def connect() -> None:
        url = f"ws://127.0.0.1:{view.server.port}"
        async with websockets.connect(url, subprotocols=["foxglove.websocket.v1"]):
            pass

    try:
        with pytest.raises(websockets.InvalidStatus, match="400"):
            asyncio.run(asyncio.wait_for(connect(), SAFETY_NET))
    finally:
        view.stop()


@pytest.mark.parametrize(
    ("text", "expected"),
    [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)), ("[::1]:0", ("::1", 0))],
)
def test_a_foxglove_address_is_loopback_unless_a_host_is_given(
    text: str, expected: tuple[str, int]
) -> None:
    assert foxglove_address(text) == expected


@pytest.mark.parametrize(
    ("args", "why"),
    [
        (["--foxglove", "http"], "must be [HOST:]PORT"),
        (["--foxglove", "70000"], "0-65535"),
        (["--foxglove", ":80"], "a host before"),
        (["--foxglove", "0", "--speed", "0"], "must be > 0"),
        (["--foxglove", "0", "--metrics-only"], "--foxglove needs the trajectory"),
    ],
)
def test_bad_foxglove_options_are_one_line(
    args: list[str], why: str, tmp_path: Path, formtrack_main: Callable[..., Any]
) -> None:
    ran = formtrack_main("run", "paper-fig3a", "--out", str(tmp_path / "o"), *args)
    assert ran.returncode == 2 and ran.stderr.count("\n") == 1 and why in ran.stderr, ran.stderr
    assert not (tmp_path / "o").exists()


def test_an_address_in_use_is_one_line() -> None:
    first = serve(3, False, port=0)
    try:
        with pytest.raises(Exception, match=r"--foxglove 127\.0\.0\.1:\d+: Failed to bind port"):
            serve(3, False, port=first.server.port)
    finally:
        first.stop()
