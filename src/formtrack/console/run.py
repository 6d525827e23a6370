"""``formtrack console`` as a function: open the session, serve the page, write the folder.

:func:`run_console` is the whole command: it picks the run behind the page (simulated robots
in real time; ``emulate``: emulated Creates and the synthetic camera; a ``live`` section: the
real robots), claims the run folder, serves the console until the operator finishes or stops
(or the duration passes, or Ctrl-C), then writes a normal run folder:

- simulated: ``trajectory.csv``, ``metrics.json``, ``events.jsonl``, ``figures/`` and a
  ``scenario.yaml`` whose path is the run's m(t) as ``type: recorded`` (sampled engine, the
  reference implementation), so ``formtrack run`` on it replays the run;
- emulated and hardware: everything ``formtrack live`` writes (the crash-safe logs, with
  ``reference.csv``), and ``scenario.yaml`` rewritten with the recorded path at the end.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import webbrowser
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from formtrack._types import Trajectory
from formtrack.console import DEFAULT_HOST, DEFAULT_PORT
from formtrack.console.base import BaseSession
from formtrack.console.live import LiveSession
from formtrack.console.simulated import SimSession
from formtrack.files import atomic_write_text, claim_folder, hold_folder
from formtrack.paths.operator import OperatorPath, Pausable, Recorded
from formtrack.scenario import Scenario, load_scenario
from formtrack.scenario.specs import MAX_SECONDS
from formtrack.workflows.live import write_events, write_record

#: Exit status of a run ended by SIGINT or SIGTERM.
INTERRUPTED = 130
#: The interpreter's thread switch interval while a console runs (s; Python's default is
#: 0.005): the control loop and the server share the GIL, and a loop thread that wants it back
#: waits up to this long, which would otherwise add up to 5 ms to a frame's latency.
SWITCH_INTERVAL_S = 0.0005


def prefer_the_loop() -> None:
    """Make the control loop's thread get the GIL back quickly from the server's."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)


def default_console_folder(scenario: Scenario, root: Path = Path("runs")) -> Path:
    """``runs/console-<name>-<date-time>``."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return root / f"console-{scenario.name or 'run'}-{stamp}"


def replayed_path(session: BaseSession, traj: Trajectory | None) -> OperatorPath | Recorded | None:
    """The m(t) a run used, for its ``scenario.yaml``: an operator's path as recorded; a
    scenario path that was paused as its samples (cubic Hermite through m and dm/dt at every
    sample: exact where the sampled engine reads it); None when the scenario's own path is
    the one used."""
    path = session.path
    if isinstance(path, OperatorPath):
        return path
    if isinstance(path, Pausable) and path.paused_ever and traj is not None:
        return Recorded(traj.t, traj.reference, traj.reference_velocity)
    return None


def replay_scenario(
    session: BaseSession, t_final: float, traj: Trajectory | None = None
) -> Scenario:
    """The scenario that replays ``session``'s run offline: the m(t) it used
    (:func:`replayed_path`), the sampled engine's reference implementation, every sample in
    the output."""
    path = replayed_path(session, traj)
    if path is None:
        sim0 = session.original.simulation.model_copy(update={"t_final": t_final})
        s = session.original.model_copy(update={"simulation": sim0})
    else:
        s = session.original.with_path(path, t_final=t_final)
    sim = s.simulation.model_copy(
        update={"mode": "sampled", "engine": "reference", "output_dt": None}
    )
    return s.model_copy(update={"simulation": sim})


def write_simulated_run(session: SimSession, folder: Path, figures: bool = True) -> dict[str, Any]:
    """Write a simulated console run's files into ``folder``; return its metrics."""
    from formtrack.workflows.records import SCENARIO_FILE

    traj = session.trajectory
    facts = {
        "scenario": session.original.name,
        "law": None if traj is None else traj.metadata.get("law"),
        "engine": "sampled",
        "mode": "simulated",
        "stop_reason": session.end_reason,
        "console": _console_facts(session),
    }
    info = write_record(traj, folder, facts)
    t_final = float(traj.t[-1]) if traj is not None and traj.t.shape[0] > 1 else None
    scenario = replay_scenario(session, t_final, traj) if t_final is not None else session.original
    atomic_write_text(folder / SCENARIO_FILE, scenario.to_yaml())
    write_events(session.events_since(0), folder / "events.jsonl")
    if figures and traj is not None and traj.t.shape[0] > 1:
        from formtrack.plotting.figures import save_run_figures

        save_run_figures(traj, folder / "figures")
    return info


def _console_facts(session: BaseSession) -> dict[str, Any]:
    changes = sum(1 for e in session.events_since(0) if e.get("event") == "set")
    return {
        "mode": session.mode,
        "changes": changes,
        "replay": "exact" if changes == 0 else (
            "the parameters changed during the run (events.jsonl): scenario.yaml holds the "
            "starting ones, so a replay differs after the first change"
        ),
    }  # fmt: skip


def _serve(
    session: BaseSession,
    run_loop: Callable[[], None],
    host: str,
    port: int,
    token: str | None,
    open_browser: bool,
    say: Callable[[str], None],
) -> None:
    """Run the session's loop in its thread and serve the console until it ends."""
    from formtrack.console.server import serve

    loop = threading.Thread(target=run_loop, name="formtrack-console-loop", daemon=True)
    loop.start()

    def ready(url: str) -> None:
        say(f"console: {url}")
        if open_browser:
            webbrowser.open(url)

    try:
        serve(session, host, port, token, ready=ready)
    finally:
        session.stop("the console's server ended")
        loop.join()


def run_console(
    scenario_ref: str | Path,
    *,
    emulate: bool = False,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    out: Path | None = None,
    duration: float | None = None,
    speed: float = 1.0,
    token: str | None = None,
    open_browser: bool = False,
    priority: int | None = None,
    say: Callable[[str], None] = print,
) -> int:
    """Serve the console for ``scenario_ref`` until the run ends; return the exit status.

    Parameters
    ----------
    scenario_ref : a scenario file or preset name
    emulate : emulated Creates and the synthetic camera (needs a scenario for unicycles)
    host, port : where the console listens (a non-loopback host needs ``token``)
    out : the run folder (default ``runs/console-<name>-<date-time>``; must be new or empty)
    duration : run time after start (s); default until the operator finishes
    speed : simulated robots only: simulated seconds per second
    token : the access token (default a random one, printed in the URL)
    open_browser : open the console in the default browser
    priority : run the loop's thread (the live loop, or the simulated robots' loop) at this
        real-time (``SCHED_FIFO``) priority, 1-99, as ``formtrack live --priority`` (the page
        and the server then never delay a sample)
    say : where the one-line URL (and the summary) go

    Returns
    -------
    int
        0 when the operator finished or stopped the run or its duration passed, 130 after
        SIGINT/SIGTERM.

    Raises
    ------
    FormtrackError
        Bad input (one line); a safety stop or a fault of the run (after every robot was
        stopped and the folder written).
    """
    from formtrack.console.server import check_host
    from formtrack.runtime.process import stop_on_signals

    check_host(host, token is not None)
    scenario = load_scenario(scenario_ref)
    prefer_the_loop()
    folder = default_console_folder(scenario) if out is None else out
    session: BaseSession
    if emulate or scenario.live is not None:
        live = _live_session(scenario, folder, emulate, duration, priority)
        session = live
        try:
            with stop_on_signals(live.stop_request):
                _serve(live, live.run_loop, host, port, token, open_browser, say)
        finally:
            live.rig.close()
        _write_live(live)
    else:
        with claim_folder(folder, False) as staging:
            sim = SimSession(scenario, staging, duration, speed, priority=priority)
            sim.report_folder = folder
            session = sim
            with stop_on_signals(sim.stop_request):
                _serve(sim, sim.run_loop, host, port, token, open_browser, say)
            write_simulated_run(sim, staging)
    say(f"console: {session.end_reason}; wrote {folder}")
    if session.error is not None:
        raise session.error
    reason = session.end_reason or ""
    return INTERRUPTED if reason.startswith(("interrupted", "terminated")) else 0


def _live_session(
    scenario: Scenario, folder: Path, emulate: bool, duration: float | None, priority: int | None
) -> LiveSession:
    from formtrack.runtime.rig import emulated_rig, hardware_rig, loop_settings
    from formtrack.workflows.preflight import preflight

    span = duration if duration is not None else scenario.simulation.t_final
    report = preflight(scenario, span)
    for issue in report.issues:
        print(f"pre-flight: {issue}", file=sys.stderr)
    report.raise_for_issues()
    hold_folder(
        folder, refusal="exists and is not an empty folder; a live log is never overwritten"
    )
    atomic_write_text(folder / "scenario.yaml", scenario.to_yaml())
    settings = loop_settings(scenario, duration if duration is not None else MAX_SECONDS)
    settings = dataclasses.replace(settings, priority=priority)
    rig = (
        emulated_rig(scenario, folder, extent=report.extent) if emulate else hardware_rig(scenario)
    )
    mode = "emulated" if emulate else "hardware"
    meta = {"scenario": scenario.name, "mode": mode, "console": True}
    return LiveSession(scenario, folder, duration, rig, settings, mode, meta)


def _write_live(session: LiveSession) -> None:
    from formtrack.workflows.live import write_live_run

    result = session.result
    if result is None:
        write_events(session.events_since(0), session.folder / "console-events.jsonl")
        return
    result = dataclasses.replace(
        result, metadata={**result.metadata, "console": _console_facts(session)}
    )
    write_live_run(result)
    traj = result.trajectory
    path = replayed_path(session, traj)
    if traj is not None and traj.t.shape[0] > 1 and path is not None:
        recorded = session.original.with_path(path, t_final=float(traj.t[-1]))
        atomic_write_text(session.folder / "scenario.yaml", recorded.to_yaml())


__all__ = ["default_console_folder", "replay_scenario", "run_console", "write_simulated_run"]
