"""Scenario variants: the base scenario's data with dotted keys set, validated, chunk by chunk.

Variants are plain dicts (ready to send to another process or a Dask worker). They are built
only for the chunk about to run, never for the whole grid: a 3000 x 3000 sweep holds at most a
few chunks of dicts at a time.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

from formtrack.errors import ScenarioError
from formtrack.scenario import Scenario, parse_scenario
from formtrack.workflows.sweep.grammar import Param, Value, grid_size, iter_combinations


def apply(data: Mapping[str, Any], combo: Mapping[str, Value]) -> dict[str, Any]:
    """A deep copy of scenario ``data`` with each dotted key of ``combo`` set."""
    out = copy.deepcopy(dict(data))
    for path, value in combo.items():
        node = out
        keys = path.split(".")
        for key in keys[:-1]:
            nxt = node.get(key)
            if not isinstance(nxt, dict):
                nxt = {}
                node[key] = nxt
            node = nxt
        node[keys[-1]] = value
        if keys == ["robots", "count"]:
            node.pop("initial", None)
        if keys == ["formation", "repeat"]:
            node.pop("offsets", None)
    return out


def base_data(scenario: Scenario, params: Sequence[Param]) -> dict[str, Any]:
    """The scenario as plain data, ready for the swept keys to be set on it."""
    data = scenario.to_dict()
    # Resolved nulls would block a swept robots.count or formation.repeat: drop them.
    for section in ("robots", "formation"):
        data[section] = {k: v for k, v in data[section].items() if v is not None}
    sim = data["simulation"]
    swept = {p.path for p in params}
    if "simulation.dt" in swept and sim["mode"] == "sampled" and sim["output_dt"] == sim["dt"]:
        sim.pop("output_dt")  # the default output grid follows the swept dt
    return data


def _checked(base: Mapping[str, Any], combo: Mapping[str, Value]) -> dict[str, Any]:
    data = apply(base, combo)
    try:
        parse_scenario(data)
    except ScenarioError as exc:
        shown = ", ".join(f"{k}={v}" for k, v in combo.items())
        raise ScenarioError(f"--param {shown}: {exc}") from None
    return data


def chunk_variants(
    base: Mapping[str, Any], params: Sequence[Param], indices: range
) -> list[dict[str, Any]]:
    """The validated scenario data of the combinations numbered ``indices``.

    Raises
    ------
    ScenarioError
        Naming the first combination that makes an invalid scenario.
    """
    return [_checked(base, combo) for combo in iter_combinations(params, indices)]


def check_values(base: Mapping[str, Any], params: Sequence[Param]) -> None:
    """Validate each value of each parameter alone on the base scenario (a sum, not a product,
    of scenario checks), so that most bad values are refused before anything runs.

    A value that is only invalid together with another parameter's value is found when its
    chunk is built (:func:`chunk_variants`).
    """
    for p in params:
        first = {q.path: q.values[0] for q in params}
        for value in dict.fromkeys(p.values):
            _checked(base, {**first, p.path: value})


def variants(scenario: Scenario, params: Sequence[Param]) -> list[dict[str, Any]]:
    """The validated scenario data of every combination (for small grids; a sweep builds them
    chunk by chunk with :func:`chunk_variants`)."""
    return chunk_variants(base_data(scenario, params), params, range(grid_size(params)))
