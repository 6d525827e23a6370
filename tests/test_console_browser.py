"""The console page in a real browser: headless system Chromium driven by Playwright (sync API)
against a real console server (``console_factory``) and a :class:`FakeSession` that records every
call the server makes. The page is the operator; the session's recorded calls are the truth.

Waits are on conditions (the session's calls, the page's ``window.formtrackConsole``); every
timeout is a safety net that fails the test with a message, never a measured duration.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from console_fakes import FakeSession
from console_fixtures import Served
from formtrack.console.protocol import encode_binary

if TYPE_CHECKING:
    from playwright.sync_api import Browser, Page

CHROMIUM = "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    pytest.skip(f"no {CHROMIUM}: the browser tests need the system chromium", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not importable: the browser tests need it")

ARTIFACTS = Path(__file__).parent / "artifacts"
SAFETY_S = 15.0  # safety net of every wait
VIEWPORT = {"width": 1280, "height": 800}
TICK_S = 0.02  # the FakeSession publishes a sample every 20 ms in these tests


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture
def open_console(
    browser: Browser, console_factory: Callable[..., Served]
) -> Iterator[Callable[..., tuple[Served, Page]]]:
    """``open(n=3, model="unicycle", served=None, init=None) -> (served, page)``: a ticking
    FakeSession served (or ``served``), and a page (its own browser context; ``init`` a script
    run before the page's) loaded with the token and holding its first state."""
    contexts: list[Any] = []

    def open_(
        n: int = 3, model: str = "unicycle", served: Served | None = None, init: str | None = None
    ) -> tuple[Served, Page]:
        if served is None:
            session = FakeSession(n, dt=TICK_S, model=model)
            session.tick_every(TICK_S)
            served = console_factory(session)
        context = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
        contexts.append(context)
        page = context.new_page()
        if init is not None:
            page.add_init_script(init)
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        response = page.goto(served.url)
        assert response is not None and response.status == 200
        page_wait(page, "() => window.formtrackConsole && window.formtrackConsole.states > 0", "a first state")
        assert errors == []
        return served, page

    yield open_
    for context in contexts:
        context.close()


def page_wait(page: Page, predicate: str, what: str) -> None:
    """Wait for a JS predicate (an arrow function: strings that are not functions would need
    eval, which the console's CSP forbids); fail naming ``what`` after the safety net."""
    try:
        page.wait_for_function(predicate, timeout=SAFETY_S * 1000)
    except Exception as exc:  # playwright's TimeoutError, or the page went away
        pytest.fail(f"the page never showed {what} (safety net {SAFETY_S} s): {exc}")


def wait_for(condition: Callable[[], Any], what: str) -> Any:
    """Poll ``condition`` until truthy; fail naming ``what`` after the safety net."""
    deadline = time.monotonic() + SAFETY_S
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    pytest.fail(f"{what} never happened (safety net {SAFETY_S} s)")


def calls(session: FakeSession, name: str) -> list[tuple[Any, ...]]:
    return [c for c in list(session.calls) if c[0] == name]


def canvas_origin(page: Page) -> tuple[float, float, float, float]:
    box = page.locator("#arena").bounding_box()
    assert box is not None
    return box["x"], box["y"], box["width"], box["height"]


# ------------------------------------------------------------------------------ loading


def test_page_loads_with_the_token_and_not_without(open_console, browser: Browser) -> None:
    served, page = open_console()
    page_wait(page, "() => window.formtrackConsole.role === 'control'", "the control role")
    assert page.locator("#role-badge").inner_text() == "in control"
    assert page.locator("#btn-stop").is_visible() and page.locator("#btn-stop").is_enabled()
    base = served.url.split("?", 1)[0]
    stranger = browser.new_context()  # no cookie, no token
    try:
        for path in ("", "?token=" + served.token[::-1], "static/console.js"):
            response = stranger.new_page().goto(base + path)
            assert response is not None and response.status == 403, path
            assert "token" in response.text()
    finally:
        stranger.close()


def test_the_page_decodes_the_servers_binary_frames(open_console) -> None:
    """The page's decoder (frames.js) against the server's encoder, for every header padding."""
    _, page = open_console()
    session = FakeSession(5, model="unicycle")
    for k in range(4):  # header lengths of every residue mod 4
        session.events.append({"event": "note", "t": 0.0, "text": "x" * k})
        frame = session.advance()
        data = list(encode_binary(frame))
        got = page.evaluate(
            "(bytes) => { const s = window.formtrackConsole.decode(new Uint8Array(bytes).buffer);"
            " return {header: s.header, data: Array.from(s.data), sat: Array.from(s.saturated)}; }",
            data,
        )
        rows = np.column_stack([frame.poses, frame.desired, frame.errors, frame.wheels])
        np.testing.assert_array_equal(np.array(got["data"]).reshape(5, 9), rows.astype(np.float32))
        assert got["sat"] == [int(s) for s in frame.saturated]
        assert got["header"]["seq"] == frame.seq and got["header"]["event"]["text"] == "x" * k
    bad = page.evaluate(
        "() => { try { window.formtrackConsole.decode(new Uint8Array([70, 84, 83, 50, 0, 0, 0, 0]).buffer);"
        " return null; } catch (e) { return e.message; } }"
    )
    assert bad == "state frame: does not start with FTS1"


def test_the_canvas_shows_the_robots_where_they_are(open_console) -> None:
    from PIL import Image

    served, page = open_console(n=3)
    session: FakeSession = served.session
    session.stop_ticking()
    last = session.latest()
    assert last is not None
    page_wait(page, f"() => window.formtrackConsole.lastState.seq === {last.seq}", "the last sample")
    drawn = page.evaluate("() => window.formtrackConsole.frames")
    page_wait(page, f"() => window.formtrackConsole.frames > {drawn + 2}", "frames drawn after it")
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "console.png"
    page.screenshot(path=str(shot))
    x0, y0, _, _ = canvas_origin(page)
    image = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    colors = page.evaluate("() => window.formtrackConsole.colors")
    bodies = [_rgb(colors[k]) for k in ("robot", "leader", "saturated")]

    def body_pixels(x: float, y: float) -> int:
        px, py = page.evaluate(f"() => window.formtrackConsole.toScreen({x}, {y})")
        cx, cy = round(x0 + px), round(y0 + py)
        patch = image[cy - 8 : cy + 9, cx - 8 : cx + 9]
        return int(sum((np.abs(patch - c).sum(axis=2) <= 30).sum() for c in bodies))

    for x, y, _ in last.poses:
        assert body_pixels(x, y) >= 40, f"no robot drawn at ({x:.3f}, {y:.3f})"
    assert body_pixels(-2.5, 2.0) == 0  # an empty corner of the arena


def _rgb(css: str) -> np.ndarray:
    return np.array([int(css[i : i + 2], 16) for i in (1, 3, 5)])


# ------------------------------------------------------------------------------ inputs


def test_a_drag_along_an_l_sends_targets_along_it_in_world_coordinates(open_console) -> None:
    served, page = open_console()
    session: FakeSession = served.session
    view = session.info()["view"]
    x0, y0, w, h = canvas_origin(page)
    right, down = 160, 120  # px: along +x on the screen, then down the screen

    def arrived(px: float, py: float) -> Callable[[], bool]:  # for the waits only
        goal = page.evaluate(f"() => window.formtrackConsole.toWorld({px}, {py})")
        return lambda: bool(calls(session, "target")) and np.allclose(calls(session, "target")[-1][1:], goal, atol=1e-9)

    page.mouse.move(x0 + w / 2, y0 + h / 2)
    page.mouse.down()
    page.mouse.move(x0 + w / 2 + right, y0 + h / 2, steps=16)
    wait_for(arrived(w / 2 + right, h / 2), "a target at the corner")
    page.mouse.move(x0 + w / 2 + right, y0 + h / 2 + down, steps=12)
    page.mouse.up()
    wait_for(arrived(w / 2 + right, h / 2 + down), "a target at the release point")
    points = np.array([c[1:] for c in calls(session, "target")])

    first, last = points[0], points[-1]
    scale = (last[0] - first[0]) / right  # m per px along x
    assert scale > 0, "a drag to the right must move the target to +x"
    # The canvas' centre is the view's centre.
    np.testing.assert_allclose(first, [(view[0] + view[2]) / 2, (view[1] + view[3]) / 2], atol=1.5 * scale)
    # To scale: the same metres per pixel along y, and down the screen is -y.
    assert (first[1] - last[1]) / down == pytest.approx(scale, rel=1e-6)
    # The view fits the canvas and nearly fills it along one axis.
    fill = max((view[2] - view[0]) / scale / w, (view[3] - view[1]) / scale / h)
    assert 0.8 < fill <= 1.0
    # Every point is on one of the L's legs, the horizontal leg first, each leg monotonic.
    on_h = np.abs(points[:, 1] - first[1]) < 1e-9
    on_v = np.abs(points[:, 0] - last[0]) < 1e-9
    assert np.all(on_h | on_v)
    k = int(np.argmin(on_h))  # the first point below the horizontal leg
    assert k >= 2 and np.all(on_h[:k]) and np.all(on_v[k:]) and len(points) - k >= 2
    assert np.all(np.diff(points[:k, 0]) > 0) and np.all(np.diff(points[k - 1 :, 1]) < 0)


def test_held_arrow_keys_drive_at_max_speed_and_release_holds(open_console) -> None:
    served, page = open_console()
    session: FakeSession = served.session
    v = session.max_speed
    left, diagonal = (-v, 0), (-v / math.sqrt(2), v / math.sqrt(2))

    def count(d: tuple[float, float]) -> int:
        return sum(np.allclose(c[1:], d, rtol=1e-12, atol=0) for c in calls(session, "velocity"))

    page.locator("#arena").focus()
    page.keyboard.down("ArrowLeft")
    wait_for(lambda: count(left) >= 3, "three velocity messages while ArrowLeft is held (re-sent)")
    page.keyboard.down("KeyW")  # and up: the diagonal, still at max_speed
    wait_for(lambda: count(diagonal) >= 2, "two velocity messages while ArrowLeft and W are held")
    page.keyboard.up("KeyW")
    page.keyboard.up("ArrowLeft")
    wait_for(lambda: session.call_names()[-1] == "hold", "a hold after the keys were released")
    velocities = [c[1:] for c in calls(session, "velocity")]
    assert all(d == left for d in velocities[:3])
    assert all(math.hypot(*d) == pytest.approx(v, rel=1e-12) for d in velocities)
    assert count(left) + count(diagonal) == len(velocities)
    names = session.call_names()
    assert "hold" not in names[names.index("velocity") : -1]


# A gamepad the test moves: the Gamepad API's navigator.getGamepads() returns it.
FAKE_PAD = """
window.__pad = {id: "test pad", index: 0, connected: true, axes: [0, 0, 0, 0], buttons: [], timestamp: 0};
Object.defineProperty(navigator, "getGamepads", {value: () => [window.__pad]});
"""


def test_the_gamepads_left_stick_drives_by_velocity(open_console) -> None:
    served, page = open_console(init=FAKE_PAD)
    session: FakeSession = served.session
    v = session.max_speed

    def count(d: tuple[float, float]) -> int:
        return sum(np.allclose(c[1:], d, rtol=1e-6, atol=1e-12) for c in calls(session, "velocity"))

    page.evaluate("() => { window.__pad.axes = [0.6, -0.8, 0, 0]; }")  # full stick, up-right
    wait_for(lambda: count((0.6 * v, 0.8 * v)) >= 2, "velocity messages for the full stick")
    page.evaluate("() => { window.__pad.axes = [0.05, 0.1, 0, 0]; }")  # inside the dead zone
    wait_for(lambda: session.call_names()[-1] == "hold", "a hold when the stick is released")
    page.evaluate("() => { window.__pad.axes = [-0.575, 0, 0, 0]; }")  # half speed past the dead zone
    wait_for(lambda: count((-0.5 * v, 0)) >= 1, "a velocity for the half stick")
    assert count((0.6 * v, 0.8 * v)) + count((-0.5 * v, 0)) == len(calls(session, "velocity"))


def test_space_stops_whatever_has_the_focus(open_console) -> None:
    served, page = open_console()
    session: FakeSession = served.session
    page.locator("#btn-pause").focus()  # Space must stop, not press the focused button
    page.keyboard.press("Space")
    wait_for(lambda: calls(session, "stop"), "a stop after Space")
    assert "pause" not in session.call_names()
    page_wait(page, "() => window.formtrackConsole.ended !== null", "the end of the run")
    assert page.locator("#end-banner").is_visible()


def test_the_pause_and_start_buttons(open_console) -> None:
    served, page = open_console()
    session: FakeSession = served.session
    page.click("#btn-pause")
    wait_for(lambda: calls(session, "pause"), "a pause")
    page.click("#btn-start")
    wait_for(lambda: calls(session, "start"), "a start")
    names = session.call_names()
    assert names.index("pause") < names.index("start")
    page_wait(page, "() => window.formtrackConsole.lastState.state === 'running'", "the running state")


def test_the_formation_menu_and_tau_send_set(open_console) -> None:
    served, page = open_console()
    session: FakeSession = served.session
    page.select_option("#sel-shape", "wedge")
    wait_for(lambda: ("set", "formation.shape", "wedge") in session.calls, "set formation.shape wedge")
    page.fill("#in-tau", "0.23")
    page.press("#in-tau", "Enter")
    wait_for(lambda: ("set", "control.tau", 0.23) in session.calls, "set control.tau 0.23")
    sets = calls(session, "set")
    assert sets == [("set", "formation.shape", "wedge"), ("set", "control.tau", 0.23)]
    # The session's log of the change comes back to the page.
    page_wait(page, "() => /control.tau/.test(document.getElementById('st-event').textContent)", "the set event")


def test_the_finish_button_shows_the_run_folder(open_console) -> None:
    served, page = open_console()
    page.click("#btn-finish")
    page_wait(page, "() => window.formtrackConsole.ended !== null", "the end message")
    assert page.locator("#end-folder").inner_text() == served.session.folder
    assert "finished" in page.locator("#end-title").inner_text()


# ------------------------------------------------------------------------------ safety, roles


def test_closing_the_page_while_driving_holds_the_reference(open_console) -> None:
    served, page = open_console()
    session: FakeSession = served.session
    page.locator("#arena").focus()
    page.keyboard.down("ArrowRight")
    wait_for(lambda: calls(session, "velocity"), "a velocity while ArrowRight is held")
    page.close()  # the key is still down
    wait_for(lambda: session.call_names()[-1] == "hold", "a hold after the page closed")


def test_a_second_page_watches_until_it_takes_control(open_console) -> None:
    served, first = open_console()
    session: FakeSession = served.session
    _, second = open_console(served=served)
    page_wait(second, "() => window.formtrackConsole.role === 'watch'", "the watch role")
    assert second.locator("#role-badge").inner_text() == "watching"
    assert second.locator("#btn-start").is_disabled() and second.locator("#btn-stop").is_enabled()
    x0, y0, w, h = canvas_origin(second)
    second.mouse.move(x0 + w / 2, y0 + h / 2)
    second.mouse.down()
    second.mouse.move(x0 + w / 2 + 80, y0 + h / 2 + 40, steps=8)
    second.mouse.up()
    second.locator("#arena").focus()
    second.keyboard.press("ArrowUp")
    assert second.evaluate("() => window.formtrackConsole.sentOps").keys() <= {"subscribe", "ping"}
    assert calls(session, "target") == [] and calls(session, "velocity") == []
    # Taking control: now the same drag drives, and the first page watches.
    second.click("#btn-take")
    page_wait(second, "() => window.formtrackConsole.role === 'control'", "the control role")
    page_wait(first, "() => window.formtrackConsole.role === 'watch'", "the first page's watch role")
    second.mouse.move(x0 + w / 2, y0 + h / 2)
    second.mouse.down()
    second.mouse.up()
    wait_for(lambda: calls(session, "target"), "a target from the page that took control")
    assert len(calls(session, "target")) == second.evaluate("() => window.formtrackConsole.sentOps.target")


def test_a_thousand_robots_keep_drawing(open_console) -> None:
    _, page = open_console(n=1000)
    page_wait(page, "() => window.formtrackConsole.lastState.n === 1000", "a 1000-robot state")
    frames, states = page.evaluate("() => [window.formtrackConsole.frames, window.formtrackConsole.states]")
    page_wait(
        page,
        f"() => window.formtrackConsole.frames > {frames + 30} && window.formtrackConsole.states > {states + 10}",
        "30 more frames drawn and 10 more states decoded",
    )
