"""Bundled scenario presets: every simulation of the paper, as YAML files beside this module."""

from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path


def preset_path(name: str) -> Path:
    """Path of the YAML file of preset ``name``."""
    return Path(str(resources.files(__name__).joinpath(f"{name}.yaml")))


@cache
def preset_names() -> tuple[str, ...]:
    """Names of the bundled presets, sorted."""
    folder = resources.files(__name__)
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml")))


def preset_descriptions() -> dict[str, str]:
    """Each preset's ``description`` line."""
    from formtrack.files.yaml12 import load_yaml

    out = {}
    for name in preset_names():
        data = load_yaml(preset_path(name).read_text(encoding="utf-8"), name)
        out[name] = str(data.get("description", ""))
    return out
