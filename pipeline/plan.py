"""The tile plan: the atlas grid times its parameter axes, cut into tiles.

A tile is one (parameter combination, phase) slice restricted to a rectangle of the (x, v)
grid. It is exactly one zarr chunk of ``label`` and of ``steps`` and exactly one write task, so
no two tasks ever write the same chunk (zarr-python#3682). Pure index math: no I/O, no dask.

>>> from basin_atlas.pipeline.spec import parse_spec
>>> plan = TilePlan.from_spec(parse_spec("[grid]\\nx = { n = 32 }\\nv = { n = 32 }\\n[tiles]\\nx = 16\\nv = 16"))
>>> plan.shape, plan.chunks, len(plan.tiles), plan.tiles[1].tile_id
((1, 1, 1, 1, 1, 1, 32, 32), (1, 1, 1, 1, 1, 1, 16, 16), 4, '0.0.0.0.0.0.0.1')
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from ..atlas.schema import DIMS, slice_id
from ..kernels.labels import LABEL_CODES, ORBIT_NAMES
from .spec import AtlasSpec

__all__ = ["GridSlice", "Tile", "TilePlan"]


@dataclass(frozen=True)
class Tile:
    """One tile: a chunk of the atlas.

    Attributes:
        parameter_index: index into the parameter axes (atlas order: five for the thesis designs).
        phase_index: index into the phase axis.
        x_block, v_block: chunk index along x and v.
        x_start, x_stop, v_start, v_stop: the grid-point slice the tile covers (stop exclusive).
    """

    parameter_index: tuple[int, ...]
    phase_index: int
    x_block: int
    v_block: int
    x_start: int
    x_stop: int
    v_start: int
    v_stop: int

    @property
    def chunk_coords(self) -> tuple[int, ...]:
        """The tile's chunk-grid coordinates over the atlas dimensions (parameters, phase, x, v)."""
        return (*self.parameter_index, self.phase_index, self.x_block, self.v_block)

    @property
    def tile_id(self) -> str:
        """Stable name of the tile: its chunk coordinates joined by dots (e.g. "0.0.0.0.0.0.1.0")."""
        return ".".join(map(str, self.chunk_coords))

    @property
    def grid_slice(self) -> GridSlice:
        """The 2-D (x, v) slice the tile lies in."""
        return GridSlice(self.parameter_index, self.phase_index)

    @property
    def chunk_key(self) -> str:
        """The zarr v3 default chunk key of the tile inside an array ("c/0/0/0/0/0/0/1/0")."""
        return "c/" + "/".join(map(str, self.chunk_coords))

    @property
    def region(self) -> tuple[slice, ...]:
        """The tile's region of an atlas array (parameters, phase, x, v)."""
        scalar = tuple(slice(i, i + 1) for i in (*self.parameter_index, self.phase_index))
        return (*scalar, slice(self.x_start, self.x_stop), slice(self.v_start, self.v_stop))


@dataclass(frozen=True)
class GridSlice:
    """One 2-D (x, v) slice of the atlas: a parameter combination and a phase.

    Attributes:
        parameter_index: the index along each of the five parameter axes.
        phase_index: the index along ``phase``.
    """

    parameter_index: tuple[int, ...]
    phase_index: int

    @property
    def index(self) -> tuple[int, ...]:
        """The slice's six selection indices: five parameters, then phase."""
        return (*self.parameter_index, self.phase_index)

    @property
    def slice_id(self) -> str:
        """Stable name (:func:`atlas.schema.slice_id`): the six selection indices joined by dots ("1.0.0.0.0.0")."""
        return slice_id(self.index)

    @property
    def region(self) -> tuple[slice, ...]:
        """The slice's region of an eight-dimensional atlas array (all of x and v)."""
        return (*(slice(i, i + 1) for i in (*self.parameter_index, self.phase_index)), slice(None), slice(None))


@dataclass(frozen=True)
class TilePlan:
    """Every tile of an atlas, in a fixed order, with the array shape and chunk shape they imply.

    Attributes:
        shape: the ``label`` array's shape over ``dims``.
        chunks: its chunk shape: one tile of one (parameters, phase) slice.
        tiles: every :class:`Tile`, in plan order.
        dims: the atlas's dimensions (the schema's eight for the thesis designs; an [excitation]
            atlas's own, MODEL.md 10).
        orbits: (name, label code) of the ``orbit`` dimension, in storage order.
    """

    shape: tuple[int, ...]
    chunks: tuple[int, ...]
    tiles: tuple[Tile, ...]
    dims: tuple[str, ...] = DIMS
    orbits: tuple[tuple[str, int], ...] = tuple((name, LABEL_CODES[name]) for name in ORBIT_NAMES)

    @classmethod
    def from_spec(cls, spec: AtlasSpec) -> TilePlan:
        """Cut the spec's atlas into tiles of ``spec.tile_x`` x ``spec.tile_v`` grid points."""
        axis_lengths = [len(spec.axis_values(dim)) for dim in spec.parameter_dims]
        nx, nv = spec.grid_x.n, spec.grid_v.n
        tile_x, tile_v = min(spec.tile_x, nx), min(spec.tile_v, nv)
        tiles = []
        for parameter_index in itertools.product(*map(range, axis_lengths)):
            for phase_index in range(len(spec.phases)):
                for x_block, x_start in enumerate(range(0, nx, tile_x)):
                    for v_block, v_start in enumerate(range(0, nv, tile_v)):
                        tiles.append(
                            Tile(
                                parameter_index, phase_index, x_block, v_block,
                                x_start, min(x_start + tile_x, nx), v_start, min(v_start + tile_v, nv),
                            )
                        )
        shape = (*axis_lengths, len(spec.phases), nx, nv)
        chunks = (*(1,) * len(axis_lengths), 1, tile_x, tile_v)
        return cls(shape, chunks, tuple(tiles), spec.dims, spec.orbits)

    def by_id(self) -> dict[str, Tile]:
        """The tiles keyed by :attr:`Tile.tile_id`."""
        return {tile.tile_id: tile for tile in self.tiles}

    def slices(self) -> list[GridSlice]:
        """Every 2-D (x, v) slice of the atlas, in C order."""
        return sorted({tile.grid_slice for tile in self.tiles}, key=lambda grid_slice: grid_slice.index)

    def tiles_by_slice(self) -> dict[GridSlice, list[Tile]]:
        """The tiles of each 2-D slice, slices in C order, tiles in plan order."""
        by_slice: dict[GridSlice, list[Tile]] = {grid_slice: [] for grid_slice in self.slices()}
        for tile in self.tiles:
            by_slice[tile.grid_slice].append(tile)
        return by_slice
