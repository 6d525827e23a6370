"""The layout is the architecture: imports point down the layers, heavy imports stay put."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "formtrack"

# Layer of each top-level unit (a root module or a package; docs/api.md). Imports point to a
# lower layer, or sideways within a layer as long as the graph of units stays acyclic.
LAYERS = {
    # L0 ground: the record, errors, small helpers
    "_types": 0,
    "errors": 0,
    "geometry": 0,
    "files": 0,
    # L1 the physical world
    "formation": 1,
    "models": 1,
    "paths": 1,
    # L2 the per-sample pipeline
    "estimators": 2,
    "laws": 2,
    "controller": 2,
    "closedloop": 2,
    "sensing": 2,
    "safety": 2,
    # L3 the one place user input is parsed (presets inside)
    "scenario": 3,
    # L4 engines, the real-time platform, theory and measurements
    "sim": 4,
    "runtime": 4,
    "analysis": 4,
    "metrics": 4,
    # the field's file formats (MCAP, ROS 2 bags): pure consumers of the Trajectory record
    "formats": 4,
    # L5 what a command does end to end; pictures
    "workflows": 5,
    "plotting": 5,
    # the decentralised runtime: agents step robots with the L2 controller (as sim does) and
    # will drive runtime's robot links (L4), so it sits above both and imports only runtime
    "agents": 5,
    # L6 long-running front ends: the operator console (a web server)
    "console": 6,
    # L7 the command line and the package's front door
    "cli": 7,
    "__main__": 7,
    "__init__": 7,
}
MAX_ROOT_MODULES = 12


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py"))


def _top(path: Path) -> str:
    rel = path.relative_to(SRC)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _is_unit(name: str) -> bool:
    return (SRC / f"{name}.py").exists() or (SRC / name / "__init__.py").exists()


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
            if node.module == "formtrack":  # `from formtrack import x`: a unit, or the front door
                names += [
                    f"formtrack.{a.name}" if _is_unit(a.name) else "formtrack.__init__"
                    for a in node.names
                ]
    return names


def _unit_imports(path: Path) -> set[str]:
    me = _top(path)
    out = set()
    for name in _imports(path):
        parts = name.split(".")
        if parts[0] == "formtrack" and len(parts) > 1 and parts[1] != me:
            out.add(parts[1])
    return out


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in _modules():
        graph.setdefault(_top(path), set()).update(_unit_imports(path))
    return graph


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_point_down(path: Path) -> None:
    me = _top(path)
    assert me in LAYERS, f"{me} has no layer; add it to LAYERS and docs/api.md"
    for other in _unit_imports(path):
        assert other in LAYERS, (
            f"{path.relative_to(SRC)} imports formtrack.{other}, which has no layer"
        )
        assert LAYERS[other] <= LAYERS[me], (
            f"{path.relative_to(SRC)} (L{LAYERS[me]}) imports formtrack.{other} (L{LAYERS[other]})"
        )


def test_the_units_form_no_cycle() -> None:
    graph = _graph()
    state: dict[str, int] = {}

    def visit(unit: str, trail: list[str]) -> None:
        state[unit] = 1
        for other in sorted(graph.get(unit, ())):
            assert state.get(other) != 1, f"import cycle: {' -> '.join([*trail, unit, other])}"
            if other not in state:
                visit(other, [*trail, unit])
        state[unit] = 2

    for unit in sorted(graph):
        if unit not in state:
            visit(unit, [])


def test_sim_and_runtime_never_import_each_other() -> None:
    graph = _graph()
    assert "runtime" not in graph["sim"]
    assert "sim" not in graph["runtime"]


def test_only_workflows_and_cli_see_both_sim_and_runtime() -> None:
    for unit, deps in _graph().items():
        if {"sim", "runtime"} <= deps:
            assert unit in ("workflows", "console", "cli"), f"{unit} imports both sim and runtime"


def test_the_pictures_never_import_workflows_or_the_cli() -> None:
    assert not _graph()["plotting"] & {"workflows", "cli"}


def test_the_root_holds_few_modules() -> None:
    root = [p.stem for p in SRC.glob("*.py") if p.stem not in ("__init__", "__main__")]
    assert len(root) <= MAX_ROOT_MODULES, sorted(root)
    for p in SRC.iterdir():
        if p.is_dir() and (p / "__init__.py").exists():
            assert p.name in LAYERS, f"package {p.name} has no layer"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_matplotlib_only_in_plotting(path: Path) -> None:
    # The picture layer: the plotting/ package (STYLE.md, L5).
    if _top(path) == "plotting":
        return
    for name in _imports(path):
        assert not name.startswith("matplotlib"), f"{path.relative_to(SRC)} imports {name}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_hardware_libraries_only_in_runtime(path: Path) -> None:
    if _top(path) == "runtime":
        return
    for name in _imports(path):
        assert name.split(".")[0] not in ("cv2", "serial", "harvesters"), (
            f"{path.relative_to(SRC)} imports {name}"
        )


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_web_libraries_only_in_console(path: Path) -> None:
    if _top(path) == "console":
        return
    for name in _imports(path):
        assert name.split(".")[0] not in ("starlette", "uvicorn", "websockets"), (
            f"{path.relative_to(SRC)} imports {name}"
        )


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_format_libraries_only_in_formats(path: Path) -> None:
    if _top(path) == "formats":
        return
    for name in _imports(path):
        assert name.split(".")[0] not in ("foxglove", "mcap", "mcap_protobuf", "rosbags"), (
            f"{path.relative_to(SRC)} imports {name}"
        )


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_zenoh_only_in_agents(path: Path) -> None:
    if _top(path) == "agents":
        return
    for name in _imports(path):
        assert name.split(".")[0] != "zenoh", f"{path.relative_to(SRC)} imports {name}"


def test_the_agents_never_import_the_engines() -> None:
    assert "sim" not in _graph().get("agents", set())


def test_no_eval_or_exec_in_the_package() -> None:
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in ("eval", "exec", "compile"), (
                    f"{path.name} calls {node.func.id}"
                )


def test_import_formtrack_is_light() -> None:
    code = (
        "import sys, formtrack; "
        "print(','.join(m for m in ('scipy', 'pydantic', 'matplotlib', 'yaml') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_the_scenario_layer_does_not_load_matplotlib() -> None:
    code = (
        "import sys; from formtrack.sim import simulate; from formtrack.scenario import load_scenario; "
        "simulate(load_scenario('paper-fig3a')); print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
