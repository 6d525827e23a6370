"""How the compiled engine lays its work out: one frozen value instead of module globals.

None of these change a result (the kernels' state arithmetic is element-wise and the same in
every layout; only the order of the metric sums moves, by rounding), except
``sparse_distance_every``, which sets how often the smallest inter-robot distance of a large
fleet is checked. Tests pass tiny values (2-robot blocks, 3-sample tiles) so that a 5-robot
chain crosses every block, tile and pipeline boundary.
"""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class Tuning:
    """The work layout of :func:`formtrack.sim.compiled.engine.simulate_batch`.

    Parameters
    ----------
    block : robots per cache block of the general tile (:mod:`.kernels.chain`)
    point_block : robots per cache block of the fused point-robot tile (:mod:`.kernels.point`)
    tile : samples per tile of the chain pipeline, at most
    pipeline_min_n : a chain of this many robots or more is split into chunks (one per thread)
        when the batch alone cannot use the threads
    pipeline_fill : pipeline tiles are short enough that a window holds ``pipeline_fill x P``
        of them (filling and draining the pipeline idles threads for ``P - 1`` tiles)
    ghost_tile : samples per tile, at most, when the chunks of a chain of ideal point robots
        run side by side (each recomputing the robots above it)
    window_bytes : upper bound of the per-window work buffers (bytes)
    pairs_max_n : up to this many robots the distance check at every sample goes pair by pair
        (above it, an exact hashed-grid search)
    sparse_distance_every : samples between distance checks of fleets larger than ``block``
        (the default of ``distance_every`` there)
    members_max_n, members_min_b : chains of up to ``members_max_n`` robots, in batches of at
        least ``members_min_b`` members, run with the members in the vector lanes
        (:mod:`.kernels.members`)
    members_unit_robots : robots per work unit of the member lanes, about
    """

    block: int = 512
    point_block: int = 2048
    tile: int = 32
    pipeline_min_n: int = 8 * 512
    pipeline_fill: int = 8
    ghost_tile: int = 256
    window_bytes: int = 48 * 2**20
    pairs_max_n: int = 16
    sparse_distance_every: int = 1000
    members_max_n: int = 16
    members_min_b: int = 8
    members_unit_robots: int = 1024

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            least = 0 if f.name == "ghost_tile" else 1
            if not isinstance(value, int) or value < least:
                raise ValueError(f"Tuning.{f.name} must be an integer >= {least}, got {value!r}")


#: The layout every run takes unless told otherwise.
DEFAULT_TUNING = Tuning()
