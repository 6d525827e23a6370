"""The console end to end in a real browser: the page (headless system Chromium, Playwright)
drives the real simulated session (:class:`SimSession`, the sampled engine paced by the clock)
through the real server. What the page did is read back from the run's record: the m(t) that
was used, the robots' errors, the events.

Waits are on conditions with a safety net; the claims are on the record (sample times, the
shaper's limits, event order), never on how long something took.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

import formtrack as ft
from console_fixtures import Served
from formtrack.console.simulated import SimSession
from formtrack.formation import shape_offsets
from formtrack.scenario.changes import shape_spacing

if TYPE_CHECKING:
    from playwright.sync_api import Browser, Page

CHROMIUM = "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    pytest.skip(
        f"no {CHROMIUM}: the browser tests need the system chromium", allow_module_level=True
    )
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="playwright is not importable: the browser tests need it"
)

SAFETY_S = 30.0
V_MAX, A_MAX, DT = 0.3, 0.6, 0.02
SPEED = 3.0  # simulated seconds per second


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


def wait_for(condition: Callable[[], Any], what: str) -> Any:
    deadline = time.monotonic() + SAFETY_S
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    pytest.fail(f"{what} never happened (safety net {SAFETY_S} s)")


@pytest.fixture
def console(browser: Browser, console_factory: Callable[..., Served], tmp_path: Path):
    """``open() -> (session, page)``: operator-points in real time (x SPEED), served, a page."""
    made: list[tuple[SimSession, threading.Thread, Any]] = []

    def open_() -> tuple[SimSession, Page]:
        scenario = ft.load_scenario("operator-points")
        session = SimSession(scenario, tmp_path / "run", None, SPEED)
        loop = threading.Thread(target=session.run_loop, daemon=True)
        loop.start()
        served = console_factory(session)
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        page = context.new_page()
        page.goto(served.url)
        page.wait_for_function(
            "() => window.formtrackConsole && window.formtrackConsole.states > 0"
        )
        made.append((session, loop, context))
        return session, page

    yield open_
    for session, loop, context in made:
        session.stop("test over")
        loop.join(SAFETY_S)
        context.close()


def screen(page: Page, x: float, y: float) -> tuple[float, float]:
    box = page.locator("#arena").bounding_box()
    assert box is not None
    px, py = page.evaluate(f"() => window.formtrackConsole.toScreen({x}, {y})")
    return box["x"] + px, box["y"] + py


def m_now(session: SimSession) -> np.ndarray:
    f = session.latest()
    assert f is not None
    return f.m


def test_an_operator_drives_an_l_and_the_keys_then_the_formation_is_kept(console) -> None:
    session, page = console()
    page.click("#btn-start")
    wait_for(lambda: session.state == "running", "the run started")
    # A drag along an L: right 0.6 m, then up 0.6 m (world), waiting at the corner.
    corner, end = np.array([0.6, 0.0]), np.array([0.6, 0.6])
    page.mouse.move(*screen(page, 0.0, 0.0))
    page.mouse.down()
    page.mouse.move(*screen(page, *corner), steps=15)
    wait_for(lambda: np.allclose(m_now(session), session.path.target, atol=1e-6), "m at the corner")
    reached = session.path.target.copy()  # the corner as the page measured it (sub-pixel)
    np.testing.assert_allclose(reached, corner, atol=0.01)
    page.mouse.move(*screen(page, *end), steps=15)
    page.mouse.up()
    target = session.path.target.copy()
    wait_for(lambda: np.allclose(m_now(session), target, atol=1e-6), "m at the end of the L")
    # The followers converge once the input has stopped (k = 2: e^(-2t)).
    wait_for(lambda: np.abs(session.latest().errors).max() < 2e-3, "the formation reached")
    # Hold ArrowUp, then release: the reference moves up at most at max_speed, then holds.
    page.locator("#arena").focus()
    y0 = m_now(session)[1]
    page.keyboard.down("ArrowUp")
    wait_for(lambda: m_now(session)[1] > y0 + 0.2, "m moved up under ArrowUp")
    page.keyboard.up("ArrowUp")
    wait_for(lambda: session.path.input.kind == "hold", "a hold on release")
    wait_for(lambda: np.all(session.latest().dm == 0), "the reference at rest")
    page.click("#btn-finish")
    wait_for(lambda: session.ended, "the end of the run")
    traj = session.trajectory
    assert traj is not None and session.state == "finished"
    m, dm = traj.reference, traj.reference_velocity
    assert np.hypot(dm[:, 0], dm[:, 1]).max() <= V_MAX * (1 + 1e-12)
    acc = np.diff(dm, axis=0) / DT
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= A_MAX * (1 + 1e-9)
    # The L: along x first (no y at all until the corner was reached), then up to the end.
    at_corner = int(np.argmax(np.hypot(*(m - reached).T) < 1e-6))
    assert at_corner > 0 and np.abs(m[:at_corner, 1]).max() < 1e-6  # sub-pixel rounding only
    assert np.all(np.diff(m[:at_corner, 0]) >= -A_MAX * DT**2)  # settling: within a_max h^2
    assert np.hypot(*(m - target).T).min() < 1e-6
    up = m[:, 1].max()
    assert up > target[1] + 0.2 and np.allclose(m[-1, 0], target[0], atol=1e-9)


def test_stop_halts_every_robot_within_one_sample(console) -> None:
    session, page = console()
    page.click("#btn-start")
    page.locator("#arena").focus()
    page.keyboard.down("ArrowRight")
    wait_for(lambda: m_now(session)[0] > 0.1, "driving right")
    page.keyboard.press("Space")
    wait_for(lambda: session.ended, "the stop")
    assert session.state == "stopped" and session.end_reason.startswith("operator stop")
    stop = next(e for e in session.events_since(0) if e["event"] == "stop")
    traj = session.trajectory
    assert traj is not None
    assert traj.t[-1] <= stop["t"] + DT + 1e-9  # no sample after the one in progress


def test_pause_holds_the_reference_and_a_menu_change_is_applied_and_logged(console) -> None:
    session, page = console()
    page.click("#btn-start")
    page.locator("#arena").focus()
    page.keyboard.down("ArrowLeft")
    wait_for(lambda: m_now(session)[0] < -0.1, "driving left")
    page.click("#btn-pause")
    wait_for(lambda: session.state == "paused", "paused")
    page.keyboard.up("ArrowLeft")
    wait_for(lambda: np.all(session.latest().dm == 0), "the reference at rest while paused")
    held = m_now(session).copy()
    page.select_option("#sel-shape", "wedge")
    wait_for(lambda: any(e["event"] == "set" for e in session.events_since(0)), "the set event")
    wait_for(lambda: np.abs(session.latest().errors).max() < 2e-3, "the wedge reached")
    np.testing.assert_array_equal(m_now(session), held)  # the reference held all along
    f = session.config.formation
    np.testing.assert_allclose(
        f.offsets, shape_offsets(f, "wedge", shape_spacing(session.original))
    )
    e = next(e for e in session.events_since(0) if e["event"] == "set")
    assert (e["path"], e["value"]) == ("formation.shape", "wedge")


def test_closing_the_page_while_driving_holds_the_reference(console) -> None:
    session, page = console()
    page.click("#btn-start")
    page.locator("#arena").focus()
    page.keyboard.down("ArrowDown")
    wait_for(lambda: m_now(session)[1] < -0.1, "driving down")
    page.close()  # the key still down
    wait_for(lambda: session.path.input.kind == "hold", "a hold after the page closed")
    hold = next(e for e in reversed(session.events_since(0)) if e["event"] == "hold")
    wait_for(lambda: session.latest().t > hold["t"] + V_MAX / A_MAX + 2 * DT, "time to brake")
    session.finish()
    wait_for(lambda: session.ended, "the end")
    traj = session.trajectory
    assert traj is not None
    after = traj.t > hold["t"] + V_MAX / A_MAX + 2 * DT  # braking at A_MAX from the hold
    assert after.any() and np.all(traj.reference_velocity[after] == 0.0)
