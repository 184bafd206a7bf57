"""What each tile computes from and what it costs: pure functions of the spec and a tile, no I/O, no dask.

The cost of a tile is the number of its grid points inside the region R (points outside are
labelled OUTSIDE without integrating, so they cost nothing). The build submits tiles longest
first (LPT order) so that uneven tiles keep every worker busy until the end, and the estimate
scales one calibration tile's time by the summed cost of all tiles.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .plan import Tile
from .spec import AtlasSpec

__all__ = ["longest_first", "tile_cost_function", "tile_inputs"]


def tile_inputs(spec: AtlasSpec, tile: Tile) -> tuple[np.ndarray, np.ndarray, dict, float, dict]:
    """A tile's ``simulate_tile`` inputs: x [m], v [m/s], parameters (as a dict), phase, settings (as a dict).

    The parameter bundles travel as plain dicts: they are rebuilt (and re-validated) in the task.
    """
    return (
        spec.x()[tile.x_start:tile.x_stop],
        spec.v()[tile.v_start:tile.v_stop],
        spec.parameters_at(tile.parameter_index).as_dict(),
        spec.phases[tile.phase_index],
        spec.settings.as_dict(),
    )


def tile_cost_function(spec: AtlasSpec) -> Callable[[Tile], int]:
    """The relative cost of a tile (its grid points inside R) as a function, computed once per (parameters, x, v) block.

    The cost does not depend on the phase, and the grid and parameter bundles are built once per
    spec, so costing every tile of a large plan stays cheap.
    """
    x_all, v_all = spec.x(), spec.v()
    height_limit = spec.settings.as_dict()["height_limit"]
    gravity: dict[tuple, float] = {}
    costs: dict[tuple, int] = {}

    def cost(tile: Tile) -> int:
        key = (tile.parameter_index, tile.x_block, tile.v_block)
        if key not in costs:
            if tile.parameter_index not in gravity:
                gravity[tile.parameter_index] = spec.parameters_at(tile.parameter_index).as_dict()["gravity"]
            x, v = x_all[tile.x_start:tile.x_stop], v_all[tile.v_start:tile.v_stop]
            headroom = 2.0 * gravity[tile.parameter_index] * np.clip(height_limit - x, 0.0, None)
            costs[key] = int(np.count_nonzero(np.abs(v)[None, :] < np.sqrt(headroom)[:, None]))
        return costs[key]

    return cost


def longest_first(spec: AtlasSpec, tiles: list[Tile]) -> list[Tile]:
    """``tiles`` sorted by decreasing estimated cost (LPT order); equal costs keep their order."""
    cost = tile_cost_function(spec)
    return sorted(tiles, key=lambda tile: -cost(tile))
