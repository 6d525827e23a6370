"""``formation.parents``: the rules of a formation tree, each error naming the robot."""

from __future__ import annotations

from formtrack.errors import ScenarioError


def check_parents(parents: list[int | None], n: int, have: str) -> None:
    """``formation.parents``: one entry per robot, robot numbers 1..n or null, one leader,
    every robot reaching it (no cycle); ``have`` says where n comes from.

    Raises
    ------
    ScenarioError
        Naming the robot (R_i, 1-based as in the paper) and the rule.
    """
    if len(parents) != n:
        raise ScenarioError(
            f"formation.parents has {len(parents)} entr{'y' if len(parents) == 1 else 'ies'} "
            f"but {have}; expected {n} (one per robot, null for the leader)"
        )
    for i, p in enumerate(parents):
        if p is not None and not 1 <= p <= n:
            raise ScenarioError(
                f"formation.parents[{i}]: R{i + 1} must follow a robot 1..{n} (or null for the "
                f"leader), got {p}"
            )
        if p == i + 1:
            raise ScenarioError(f"formation.parents[{i}]: R{i + 1} cannot follow itself, got {p}")
    leaders = [i + 1 for i, p in enumerate(parents) if p is None]
    if len(leaders) != 1:
        got = "none" if not leaders else f"{len(leaders)}: " + ", ".join(f"R{r}" for r in leaders)
        raise ScenarioError(f"formation.parents must have exactly one leader (null), got {got}")
    # Walk up from each robot not yet known to reach the leader; each robot is walked once.
    reaches = [False] * (n + 1)
    reaches[leaders[0]] = True
    for start in range(1, n + 1):
        trail: dict[int, None] = {}
        r: int | None = start
        while r is not None and not reaches[r] and r not in trail:
            trail[r] = None
            r = parents[r - 1]
        if r is not None and r in trail:
            walk = list(trail)
            loop = [*walk[walk.index(r) :], r]
            raise ScenarioError(
                f"formation.parents: R{start} never reaches the leader R{leaders[0]}; "
                f"{' -> '.join(f'R{x}' for x in loop)} is a cycle"
            )
        for x in trail:
            reaches[x] = True
