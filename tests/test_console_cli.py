"""``formtrack console`` end to end: a real process, a real server on 127.0.0.1, a script as
the operator over the documented WebSocket protocol (no browser)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("websockets")
from websockets.sync.client import connect

import formtrack as ft
from formtrack.cli import main

URL = re.compile(r"^console: http://127\.0\.0\.1:(\d+)/\?token=(\S+)$")
WAIT = 60.0  # a safety net: a hung console fails the test with this message


def start(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen[str], int, str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "formtrack", "console", "operator-points", "--port", "0",
         "--out", str(tmp_path / "run"), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    found = URL.match(line)
    if found is None:
        proc.kill()
        pytest.fail(f"no console URL line, got {line!r}; stderr {proc.communicate()[1]!r}")
    return proc, int(found.group(1)), found.group(2)


def messages(ws, until: str) -> list[dict]:
    seen = []
    while True:
        m = ws.recv(timeout=WAIT)
        if isinstance(m, str):
            d = json.loads(m)
            seen.append(d)
            if d["type"] == until:
                return seen


def test_a_scripted_operator_drives_the_leader_and_finishes_a_complete_run(tmp_path) -> None:
    proc, port, token = start(tmp_path, "--speed", "5")
    with connect(f"ws://127.0.0.1:{port}/ws?token={token}") as ws:
        hello = json.loads(ws.recv(timeout=WAIT))
        assert hello["type"] == "hello" and hello["role"] == "control"
        assert hello["info"]["drivable"] and hello["info"]["n"] == 3
        ws.send(json.dumps({"op": "subscribe", "format": "json"}))
        ws.send(json.dumps({"op": "target", "x": 1.2, "y": -0.4}))
        ws.send(json.dumps({"op": "start"}))
        states = []
        while not states or states[-1]["t"] < 12.0:
            d = json.loads(ws.recv(timeout=WAIT))
            if d["type"] == "state":
                states.append(d)
        ws.send(json.dumps({"op": "finish"}))
        end = messages(ws, "end")[-1]
    assert proc.wait(timeout=WAIT) == 0
    assert end["state"] == "finished" and end["folder"] == str(tmp_path / "run")
    assert {"t", "poses", "m", "targets", "errors", "state"} <= set(states[-1])
    run = tmp_path / "run"
    assert {"trajectory.csv", "metrics.json", "scenario.yaml", "events.jsonl", "figures"} <= {
        p.name for p in run.iterdir()
    }
    replay = ft.run_scenario(
        ft.load_scenario(run / "scenario.yaml"), tmp_path / "replay", figures=False
    )
    m = replay.trajectory.reference
    np.testing.assert_allclose(m[-1], [1.2, -0.4], atol=1e-9)  # the target, reached at rest
    recorded = np.loadtxt(run / "trajectory.csv", delimiter=",", skiprows=1)
    replayed = np.loadtxt(tmp_path / "replay" / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(recorded, replayed)


def test_stop_from_a_watcher_stops_the_run_and_sigint_is_130(tmp_path) -> None:
    proc, port, token = start(tmp_path)
    with (
        connect(f"ws://127.0.0.1:{port}/ws?token={token}") as a,
        connect(f"ws://127.0.0.1:{port}/ws?token={token}") as b,
    ):
        assert json.loads(a.recv(timeout=WAIT))["role"] == "control"
        assert json.loads(b.recv(timeout=WAIT))["role"] == "watch"
        a.send(json.dumps({"op": "start"}))
        messages(b, "event")
        b.send(json.dumps({"op": "stop"}))
        end = messages(b, "end")[-1]
    assert proc.wait(timeout=WAIT) == 0
    assert end["state"] == "stopped" and end["reason"] == "operator stop (console client 2)"
    assert (
        json.loads((tmp_path / "run" / "metrics.json").read_text())["stop_reason"] == end["reason"]
    )

    (tmp_path / "again").mkdir()
    proc, port, token = start(tmp_path / "again")
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=WAIT) == 130
    assert "interrupted (SIGINT)" in (tmp_path / "again" / "run" / "metrics.json").read_text()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--host", "0.0.0.0"], "--host 0.0.0.0 is not a loopback address; give --token"),
        (["--port", "70000"], "--port: must be 0-65535"),
        (["--speed", "0"], "--speed"),
        (["--out", "{existing}"], "not empty"),
    ],
)
def test_bad_console_input_is_one_line_and_status_2(tmp_path, capsys, argv, message) -> None:
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    argv = [a.replace("{existing}", str(existing)) for a in argv]
    code = None
    try:
        code = main(["console", "operator-points", "--port", "0", *argv])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and message in err[0], err
    assert (existing / "keep.txt").read_text() == "mine"


def test_an_emulated_console_run_stopped_mid_way_recovers_with_its_path_and_changes(
    tmp_path,
) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "formtrack", "console", "operator-exp1", "--emulate", "--port", "0",
         "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert proc.stdout is not None
    found = URL.match(proc.stdout.readline().strip())
    assert found is not None, proc.communicate()[1]
    port, token = found.groups()
    with connect(f"ws://127.0.0.1:{port}/ws?token={token}") as ws:
        json.loads(ws.recv(timeout=WAIT))
        ws.send(json.dumps({"op": "subscribe", "format": "json"}))
        ws.send(json.dumps({"op": "start"}))
        ws.send(json.dumps({"op": "target", "x": 1.0, "y": 1.1}))
        t = 0.0
        changed = False
        while t < 4.0:
            d = json.loads(ws.recv(timeout=WAIT))
            if d["type"] == "state":
                t = d["t"]
                if t > 2.0 and not changed:
                    ws.send(json.dumps({"op": "set", "path": "control.tau", "value": 0.35}))
                    changed = True
        ws.send(json.dumps({"op": "stop"}))
        messages(ws, "end")
    assert proc.wait(timeout=WAIT) == 0
    run = tmp_path / "run"
    done = json.loads((run / "metrics.json").read_text())
    kept = np.loadtxt(run / "trajectory.csv", delimiter=",", skiprows=1)
    (run / "metrics.json").unlink()
    (run / "trajectory.csv").unlink()
    assert main(["recover", str(run), "--quiet"]) == 0
    again = json.loads((run / "metrics.json").read_text())
    # The recovered record is the run's own: the logged m(t) (reference.csv) and the tau
    # change put back into force at its frame give the same commands.
    # Within one quantum of the Create's integer mm/s wheel speeds (0.008 rad/s): the logs'
    # 6 decimals may flip a rounding; a change applied a frame late would be 0.1.
    assert again["recovered_command_mismatch"] < 0.01
    np.testing.assert_allclose(
        np.loadtxt(run / "trajectory.csv", delimiter=",", skiprows=1), kept, atol=1e-5
    )
    assert again["e_tilde"] == pytest.approx(done["e_tilde"], rel=1e-4)
