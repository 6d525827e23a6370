"""The layout is the architecture: imports point down the layers, heavy imports stay put."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "formtrack"

# Layer of each top-level module (docs/api.md); the fraction orders modules within a layer.
LAYERS = {
    "_types": 0.0,
    "errors": 0.0,
    "geometry": 0.5,
    "formation": 1.0,
    "paths": 1.0,
    "models": 1.0,
    "estimators": 2.0,
    "laws": 2.3,
    "closedloop": 2.6,
    "sensing": 2.0,
    "safety": 2.0,
    "presets": 3.0,
    "scenario": 3.5,
    "sim": 4.0,
    "runtime": 4.0,
    "metrics": 4.0,
    "records": 4.0,
    "analysis": 4.0,
    "plotting": 5.0,
    "plotting_unicycle": 5.1,
    "plotting_analysis": 5.1,
    "animation": 5.2,
    "experiments": 5.4,
    "runs": 5.3,
    "reproduce": 5.6,
    "sweep": 5.5,
    "plotting_sweep": 5.0,
    "preflight": 5.5,
    "cli": 6.0,
    "cli_sweep": 6.0,
    "cli_live": 6.0,
    "cli_analyze": 6.0,
    "__main__": 6.0,
    "__init__": 6.0,
}


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py"))


def _top(path: Path) -> str:
    rel = path.relative_to(SRC)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    return names


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_point_down(path: Path) -> None:
    me = _top(path)
    assert me in LAYERS, f"{me} has no layer; add it to LAYERS and docs/api.md"
    for name in _imports(path):
        if not name.startswith("formtrack."):
            continue
        other = name.split(".")[1]
        if other == me:
            continue
        assert LAYERS[other] < LAYERS[me] or me in ("cli", "__main__", "__init__"), (
            f"{path.relative_to(SRC)} (L{LAYERS[me]:g}) imports {name} (L{LAYERS[other]:g})"
        )


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_matplotlib_only_in_plotting(path: Path) -> None:
    # The picture layer: plotting*, animation (STYLE.md, L5).
    if _top(path).startswith("plotting") or _top(path) == "animation":
        return
    for name in _imports(path):
        assert not name.startswith("matplotlib"), f"{path.name} imports {name}"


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
