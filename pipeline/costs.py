"""What each tile computes from and what it costs: pure functions of the spec and a tile, no I/O, no dask.

The cost of a tile is the number of its grid points inside the region R (points outside are
labelled OUTSIDE without integrating, so they cost nothing). The build submits tiles longest
first (LPT order) so that uneven tiles keep every worker busy until the end, and the estimate
scales one calibration tile's time by the summed cost of all tiles.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..kernels.orbit_search import catalogue_rows
from .plan import Tile
from .spec import AtlasSpec

__all__ = ["longest_first", "tile_cost_function", "tile_inputs", "window_cost"]


def tile_inputs(spec: AtlasSpec, tile: Tile) -> tuple[np.ndarray, np.ndarray, dict, float, dict]:
    """A tile's ``simulate_tile`` inputs: x [m], v [m/s], parameters (as a dict), phase, settings (as a dict).

    The parameter bundles travel as plain dicts: they are rebuilt (and re-validated) in the task.
    An [excitation] atlas's (MODEL.md 10) parameters are ``{"excitation": Harmonics, "restitution":
    e, "catalogue": rows}``: the slice's paddle and its stable orbits' rows (``kernels.orbit_search.catalogue_rows``).
    """
    if spec.excitation is not None:
        position = spec.branch_positions[tile.parameter_index]
        parameters = {"excitation": spec.excitation_at(tile.parameter_index),
                      "restitution": spec.parameters_at(tile.parameter_index).restitution,
                      "catalogue": catalogue_rows(spec.branches, position)}
        return (spec.x()[tile.x_start:tile.x_stop], spec.v()[tile.v_start:tile.v_stop], parameters,
                spec.phases[tile.phase_index], spec.settings.as_dict())
    return (
        spec.x()[tile.x_start:tile.x_stop],
        spec.v()[tile.v_start:tile.v_stop],
        spec.parameters_at(tile.parameter_index).as_dict(),
        spec.phases[tile.phase_index],
        spec.settings.as_dict(),
    )


#: Most (x row, v block) pairs the cost table evaluates; beyond it x rows are sampled evenly (each
#: sampled row stands for the rows up to the next), so costing is O(tiles) for any grid.
MAX_COST_CELLS = 2**22


def window_cost(spec: AtlasSpec, gravity: float, x_start: int, x_stop: int, v_start: int, v_stop: int) -> int:
    """Grid points of the window ``x[x_start:x_stop] x v[v_start:v_stop]`` inside R (exact; O(window rows))."""
    x, v = spec.x()[x_start:x_stop], spec.v()[v_start:v_stop]
    threshold = np.sqrt(2.0 * gravity * np.clip(spec.settings.height_limit - x, 0.0, None))
    # |v| < t  <=>  -t < v < t; v is increasing, so each row's count is two binary searches.
    inside = np.searchsorted(v, threshold, "left") - np.searchsorted(v, -threshold, "right")
    return int(np.clip(inside, 0, None).sum())


def _cost_table(spec: AtlasSpec, gravity: float) -> np.ndarray:
    """Cost (points inside R) of every (x block, v block) of a slice, int64, shape (x blocks, v blocks)."""
    x_all, v_all = spec.x(), spec.v()
    nx, nv = x_all.size, v_all.size
    tile_x, tile_v = min(spec.tile_x, nx), min(spec.tile_v, nv)
    v_starts = np.arange(0, nv, tile_v)
    v_stops = np.minimum(v_starts + tile_v, nv)
    stride = max(1, -(-(nx * v_starts.size) // MAX_COST_CELLS))
    rows = np.arange(0, nx, stride)
    weights = np.diff(np.append(rows, nx))  # each sampled row stands for the rows up to the next one
    threshold = np.sqrt(2.0 * gravity * np.clip(spec.settings.height_limit - x_all[rows], 0.0, None))
    below = np.searchsorted(v_all, threshold, "left")[:, None]       # first index with v >= t
    above = np.searchsorted(v_all, -threshold, "right")[:, None]     # first index with v > -t
    counts = np.clip(np.minimum(below, v_stops[None, :]) - np.maximum(above, v_starts[None, :]), 0, None)
    counts = counts * weights[:, None]
    # Rows to x blocks: sum the sampled rows of each block.
    blocks = rows // tile_x
    table = np.zeros((-(-nx // tile_x), v_starts.size), dtype=np.int64)
    np.add.at(table, blocks, counts)
    return table


def tile_cost_function(spec: AtlasSpec) -> Callable[[Tile], int]:
    """The relative cost of a tile (its grid points inside R) as a function, O(tiles) for any grid.

    The cost depends on the grid, gravity and height_limit only (not the phase or the swept values),
    so one table of (x block, v block) costs per gravity serves every tile. It is exact when the
    grid has at most MAX_COST_CELLS (x row, v block) pairs, and samples x rows evenly beyond.
    """
    tables: dict[float, np.ndarray] = {}
    gravity_of: dict[tuple, float] = {}

    def cost(tile: Tile) -> int:
        if tile.parameter_index not in gravity_of:
            gravity_of[tile.parameter_index] = spec.parameters_at(tile.parameter_index).gravity
        gravity = gravity_of[tile.parameter_index]
        if gravity not in tables:
            tables[gravity] = _cost_table(spec, gravity)
        return int(tables[gravity][tile.x_block, tile.v_block])

    return cost


def longest_first(spec: AtlasSpec, tiles: list[Tile]) -> list[Tile]:
    """``tiles`` sorted by decreasing estimated cost (LPT order); equal costs keep their order."""
    cost = tile_cost_function(spec)
    return sorted(tiles, key=lambda tile: -cost(tile))
