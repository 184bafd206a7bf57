"""One budget for work whose size comes from input: memory of one allocation, and simulated impacts.

Every allocation or loop whose size an argument sets (grid points, tiles, drops, samples, trials,
impacts, give-up times) is checked here *before* it runs, so a typo (``samples=10**12``,
``impacts=10**9``) is one clear error within milliseconds instead of a multi-GiB allocation or a
loop of hours. The limits are far above any real use: a 4096^2 tile, 10^7 bottom-point samples,
10^8 simulated impacts (about a minute of numba time) in one call.

Lives in ``kernels`` (stdlib only) so that kernels, the atlas studies and the pipeline share it.

>>> check_allocation("samples", 10**12, items=10**12, item_bytes=8)
Traceback (most recent call last):
...
basin_atlas.kernels.errors.BasinAtlasError: samples=1000000000000 needs 8.0 TB (1,000,000,000,000 items of 8 B), over the budget of one allocation (1.1 GB); lower samples
"""

from __future__ import annotations

from .errors import BasinAtlasError
from .params import short_repr

__all__ = ["MAX_ALLOCATION_BYTES", "MAX_IMPACTS", "MAX_PERIODS_PER_FLIGHT", "check_allocation", "check_flight",
           "check_impacts", "human_bytes"]

#: Most bytes one input-sized allocation may take: 1 GiB.
MAX_ALLOCATION_BYTES = 2**30
#: Most simulated impacts (impact-map steps, over every ball) of one call: 10^8, about a minute.
MAX_IMPACTS = 10**8


#: Most paddle periods one ball flight may span: the impact solver walks a flight piece by piece,
#: so a period far below the flight time (``apex_height = 1e-300``: 1e-150 s) would loop for hours.
MAX_PERIODS_PER_FLIGHT = 10**4


def human_bytes(size: float) -> str:
    """``size`` bytes in decimal units (``"1.1 GB"``)."""
    if abs(size) >= 10**18:  # an integer beyond the float range (nx=10**400) cannot be divided as a float
        return "more than 1000 PB"
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(size) < 1000 or unit == "PB":
            return f"{int(size)} B" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    raise AssertionError("unreachable")


def check_allocation(name: str, value, *, items: int, item_bytes: int, hint: str = "") -> int:
    """Refuse (``BasinAtlasError`` naming ``name=value``) ``items`` of ``item_bytes`` each over the budget.

    Returns ``items * item_bytes``. ``hint`` replaces the default advice ("lower NAME").
    """
    total = int(items) * int(item_bytes)
    if total > MAX_ALLOCATION_BYTES:
        raise BasinAtlasError(
            f"{name}={short_repr(value)} needs {human_bytes(total)} "
            f"({f'{int(items):,}' if int(items) < 10**18 else 'over 10^18'} items of {item_bytes} B), over "
            f"the budget of one allocation ({human_bytes(MAX_ALLOCATION_BYTES)}); {hint or f'lower {name}'}"
        )
    return total


def check_impacts(name: str, value, *, impacts: int, hint: str = "") -> int:
    """Refuse (``BasinAtlasError`` naming ``name=value``) a call that would simulate more than MAX_IMPACTS impacts."""
    impacts = int(impacts)
    if impacts > MAX_IMPACTS:
        raise BasinAtlasError(
            f"{name}={short_repr(value)} asks for {impacts:,} simulated impacts, over the budget of "
            f"{MAX_IMPACTS:,} in one call (about a minute); {hint or f'lower {name}'}"
        )
    return impacts


def check_flight(name: str, value, *, period: float, gravity: float, height: float, hint: str = "") -> None:
    """Refuse (``BasinAtlasError`` naming ``name=value``) a paddle period [s] so short that the longest
    flight (apex ``height`` [m] under ``gravity`` [m/s^2]) spans more than MAX_PERIODS_PER_FLIGHT periods."""
    flight = 2.0 * (2.0 * max(height, 0.0) / gravity) ** 0.5
    if not period > 0 or flight / period > MAX_PERIODS_PER_FLIGHT:
        raise BasinAtlasError(
            f"{name}={short_repr(value)} makes the paddle period {period!r} s, so short that a flight of "
            f"{flight:.3g} s spans more than {MAX_PERIODS_PER_FLIGHT:,} periods (the simulation would take hours); "
            f"{hint or f'raise {name}'}"
        )
