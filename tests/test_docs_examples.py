"""Every scenario example in the README and docs/ is valid as printed: a whole scenario parses
on its own, a fragment (a few top-level sections) parses merged into a paper preset."""

from __future__ import annotations

import re
from importlib.resources import files
from pathlib import Path
from typing import Any

import pytest

from formtrack.files.yaml12 import load_yaml
from formtrack.scenario import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
DOCS = [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md"]
BLOCKS = [
    pytest.param(block, id=f"{doc.name}:{k}")
    for doc in DOCS
    for k, block in enumerate(re.findall(r"```yaml\n(.*?)```", doc.read_text(), re.S))
]
BASE = "paper-exp1-sampled"


def test_the_docs_have_scenario_examples() -> None:
    assert len(BLOCKS) >= 5


@pytest.mark.parametrize("block", BLOCKS)
def test_a_scenario_example_in_the_docs_is_valid(block: str) -> None:
    data = load_yaml(block, "docs")  # the reader formtrack uses (YAML 1.2 numbers)
    assert isinstance(data, dict)
    if not {"robots", "path"} <= data.keys():  # a fragment: the sections it shows
        base: dict[str, Any] = load_yaml(
            files("formtrack.scenario.presets").joinpath(f"{BASE}.yaml").read_text(), BASE
        )
        data = {**base, **data}
    parse_scenario(data)
