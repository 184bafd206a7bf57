"""What a build will cost, before it runs: tiles, grid points, store size, memory and core-hours.

``build --dry-run`` prints :func:`estimate_build`; ``build`` itself checks the same estimate
against the stated limits (:func:`check_limits`) and refuses a plan that exceeds them unless the
user confirms. Nothing here writes anything: the calibration tile is computed in memory.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

from ..kernels.errors import BasinAtlasError
from ..kernels.labels import ORBIT_NAMES
from ..kernels.params import short_repr
from .costs import longest_first, tile_cost_function, window_cost
from .plan import TilePlan
from .spec import AtlasSpec
from .tasks import compute_tile_eagerly

__all__ = ["BuildEstimate", "PlanTooLargeError", "check_limits", "estimate_build", "parse_size"]

logger = logging.getLogger(__name__)

#: Stored bytes per grid point, uncompressed: label (int8) + steps (int16) + margin (int8 per orbit).
BYTES_PER_POINT = 1 + 2 + len(ORBIT_NAMES)
#: Driver bytes per planned tile: the Tile object and its share of the plan (about 220 bytes) plus
#: the ledger state (pipeline.ledger.LedgerState, 169 bytes), and finalize's transient per-tile
#: hashes and key sets about as much again, so 800 is an upper bound.
DRIVER_BYTES_PER_TILE = 800
#: Worker bytes per tile point in flight: inputs, label, steps, encoded chunks (generous).
WORKER_BYTES_PER_POINT = 32
#: Default limits a build refuses to exceed without --yes.
DEFAULT_MAX_STORE_BYTES = 200 * 10**9
DEFAULT_MAX_MEMORY_BYTES = 16 * 10**9

_UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12,
          "KIB": 2**10, "MIB": 2**20, "GIB": 2**30, "TIB": 2**40}


class PlanTooLargeError(BasinAtlasError):
    """The plan's store-size or memory estimate exceeds the stated limit, and the user did not confirm."""


#: Largest size a limit may name: 1 EB (a bigger "limit" is a typo, and an infinite one is no limit).
MAX_SIZE_BYTES = 10**18


def parse_size(text: str | int, name: str = "size") -> int:
    """``"200GB"``, ``"16GiB"``, ``"5e9"`` or an int as bytes: finite, positive, at most MAX_SIZE_BYTES.

    >>> parse_size("16GiB")
    17179869184
    """
    if isinstance(text, bool) or not isinstance(text, (str, int)):
        raise BasinAtlasError(f"{name}={short_repr(text)} is not a size; give bytes with a unit, e.g. '200GB' or '16GiB'")
    if isinstance(text, int):
        number, unit = float(text) if abs(text) < 10**300 else math.inf, ""
    else:
        raw = text.strip().upper().replace(" ", "")
        number_text = raw.rstrip("KMGTIB")
        unit = raw[len(number_text):]
        try:
            if unit not in _UNITS or len(raw) > 64:
                raise ValueError(unit)
            number = float(number_text)
        except ValueError:
            raise BasinAtlasError(f"{name}={short_repr(text)} is not a size; give bytes with a unit, e.g. '200GB' "
                                  "or '16GiB'") from None
    size = number * _UNITS[unit]
    if not math.isfinite(size) or not 0 < size <= MAX_SIZE_BYTES:
        raise BasinAtlasError(f"{name}={short_repr(text)} is not a usable size; give a positive, finite size of at "
                              f"most {MAX_SIZE_BYTES:.0e} bytes, e.g. '200GB' or '16GiB'")
    return int(size)


def human(size: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if size < 1000 or unit == "TB":
            return f"{size:.1f} {unit}" if unit != "B" else f"{int(size)} B"
        size /= 1000
    raise AssertionError


@dataclass(frozen=True)
class BuildEstimate:
    """What a build of a spec will produce and cost.

    Attributes:
        tiles: tiles in the plan.
        grid_points: grid points of the atlas (all parameter combinations and phases).
        store_bytes: stored size, uncompressed (label, steps, margin; zstd makes it smaller).
        driver_memory_bytes: the driver's memory for the plan and its ledger state.
        worker_memory_bytes: a worker thread's memory for one tile.
        calibration_tile: the tile computed to calibrate (None when not calibrated).
        calibration_seconds: its wall time [s].
        core_hours: estimated core-hours of all tiles (None when not calibrated).
    """

    tiles: int
    grid_points: int
    store_bytes: int
    driver_memory_bytes: int
    worker_memory_bytes: int
    calibration_tile: str | None = None
    calibration_seconds: float | None = None
    core_hours: float | None = None

    def lines(self) -> list[str]:
        text = [f"tiles: {self.tiles}", f"grid points: {self.grid_points}",
                f"store size: at most {human(self.store_bytes)} (uncompressed)",
                f"driver memory: about {human(self.driver_memory_bytes)}; per worker thread: about "
                f"{human(self.worker_memory_bytes)}"]
        if self.core_hours is not None:
            text.append(f"estimate: {self.core_hours:.3g} core-hours (a window of calibration tile {self.calibration_tile} took "
                        f"{self.calibration_seconds:.3g} s)")
        return text


def estimate_build(spec: AtlasSpec, *, calibrate: bool = True, plan: TilePlan | None = None) -> BuildEstimate:
    """The estimate of ``spec``'s build; with ``calibrate``, core-hours from one tile computed in memory.

    The calibration tile is the one of median estimated cost (grid points inside the region R;
    the rest are OUTSIDE and free); the total scales its time by the summed cost of all tiles.

    Args:
        spec: the atlas's :class:`AtlasSpec`.
        calibrate: time one tile in memory for the core-hours (otherwise they are not estimated).
        plan: the spec's :class:`TilePlan`, if already made.

    Returns:
        :class:`BuildEstimate`: tiles, grid points, store size and memory [bytes], core-hours.
    """
    plan = plan or TilePlan.from_spec(spec)
    points = 1
    for size in plan.shape:
        points *= int(size)
    tile_points = plan.chunks[-1] * plan.chunks[-2]
    estimate = dict(tiles=len(plan.tiles), grid_points=points, store_bytes=points * BYTES_PER_POINT,
                    driver_memory_bytes=len(plan.tiles) * DRIVER_BYTES_PER_TILE,
                    worker_memory_bytes=tile_points * WORKER_BYTES_PER_POINT)
    if not calibrate:
        return BuildEstimate(**estimate)
    cost = tile_cost_function(spec)
    ordered = longest_first(spec, list(plan.tiles))
    tile = ordered[len(ordered) // 2]
    if cost(tile) == 0:
        tile = ordered[0]
    # Time a window of at most CALIBRATION_SIDE^2 points at the tile's centre, not the whole tile:
    # the estimate's cost stays bounded whatever the tile size (a 4096^2 tile would take minutes).
    window = _calibration_window(tile)
    gravity = spec.parameters_at(tile.parameter_index).gravity
    window_points = window_cost(spec, gravity, window.x_start, window.x_stop, window.v_start, window.v_stop)
    compute_tile_eagerly(spec, window)  # compile (numba) outside the timing
    started = time.perf_counter()
    compute_tile_eagerly(spec, window)
    seconds = time.perf_counter() - started
    total_cost = sum(cost(t) for t in plan.tiles)
    per_cost = seconds / max(window_points, 1)
    window_share = (window.x_stop - window.x_start) * (window.v_stop - window.v_start) / max(
        (tile.x_stop - tile.x_start) * (tile.v_stop - tile.v_start), 1)
    core_seconds = per_cost * total_cost if window_points else seconds / window_share * len(plan.tiles)
    logger.info("calibration tile %s: %.3f s", tile.tile_id, seconds)
    return BuildEstimate(**estimate, calibration_tile=tile.tile_id, calibration_seconds=seconds,
                         core_hours=core_seconds / 3600.0)


#: Largest side of the window of the calibration tile that is timed [grid points].
CALIBRATION_SIDE = 64


def _calibration_window(tile):
    """``tile`` cut to at most CALIBRATION_SIDE x CALIBRATION_SIDE points around its centre."""
    def centred(start: int, stop: int) -> tuple[int, int]:
        if stop - start <= CALIBRATION_SIDE:
            return start, stop
        middle = (start + stop) // 2
        return middle - CALIBRATION_SIDE // 2, middle - CALIBRATION_SIDE // 2 + CALIBRATION_SIDE

    x_start, x_stop = centred(tile.x_start, tile.x_stop)
    v_start, v_stop = centred(tile.v_start, tile.v_stop)
    return dataclasses.replace(tile, x_start=x_start, x_stop=x_stop, v_start=v_start, v_stop=v_stop)


def check_limits(estimate: BuildEstimate, *, max_store_bytes: int | None = None, max_memory_bytes: int | None = None,
                 confirmed: bool = False) -> None:
    """Refuse (``PlanTooLargeError``) a plan whose store size or driver memory exceeds its limit, unless ``confirmed``."""
    if confirmed:
        return
    max_store = DEFAULT_MAX_STORE_BYTES if max_store_bytes is None else max_store_bytes
    max_memory = DEFAULT_MAX_MEMORY_BYTES if max_memory_bytes is None else max_memory_bytes
    if estimate.store_bytes > max_store:
        raise PlanTooLargeError(
            f"the plan's store size is up to {human(estimate.store_bytes)} ({estimate.grid_points} grid points), over "
            f"the limit max_store_size={human(max_store)}; check the spec with --dry-run, raise --max-store-size, "
            "or confirm with --yes"
        )
    if estimate.driver_memory_bytes > max_memory:
        raise PlanTooLargeError(
            f"the plan's driver memory is about {human(estimate.driver_memory_bytes)} ({estimate.tiles} tiles), over "
            f"the limit max_memory={human(max_memory)}; use larger tiles, raise --max-memory, or confirm with --yes"
        )
