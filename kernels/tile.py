"""Eager entry points over the numba kernels for a grid tile: :func:`simulate_tile` and :func:`default_grid`.

These are the boundary where names, units and validation turn into arrays; the pipeline only
schedules :func:`simulate_tile`, and computes exactly what an eager call computes.  Balls from
arbitrary states are classified by :func:`kernels.states.classify_states`.
"""

import functools
import math

import numpy as np

from .budget import check_allocation, check_flight
from .certify import certified_regions
from .designs import SwitchedPaddle
from .params import ModelParameters, SimulationSettings, check_int, check_range
from .simulate import tile_kernel
from .states import check_bundles, check_coordinates


@functools.lru_cache(maxsize=256)
def _paddle(params, phase):
    # One switched paddle per (parameters, phase): tiles of the same slice share it.
    return SwitchedPaddle(params, phase)


def _check_inputs(params, settings, phase):
    check_bundles(params, settings)
    phase = check_range("phase", phase, 0.0, 1.0, low_open=False)
    return _paddle(params, phase)


def simulate_tile(x, v, params=None, phase=0.75, settings=None):
    """Labels and deciding impact indices of a tile of the state grid (MODEL.md sections 3-5).

    Args:
        x: ball positions at the switching instant [m], 1-D.
        v: ball velocities at the switching instant [m/s], 1-D.
        params: :class:`ModelParameters` (defaults: the thesis reference).
        phase: switching phase, a fraction of the chaos period in [0, 1).
        settings: :class:`SimulationSettings` (defaults: MODEL.md section 3).

    With ``settings.classification == "certified"`` the stable orbits' trapping regions are proven
    first (once per parameters and settings, :func:`kernels.certify.orbit_certificates`), and a
    ball is also decided at its first impact inside one (MODEL.md section 9).

    Returns:
        ``(label, steps)``: int8 and int16 arrays of shape ``(len(x), len(v))``; states outside
        the set R are OUTSIDE (-1) with steps 0.  Pure and deterministic.

    >>> label, steps = simulate_tile([0.5], [0.0])
    >>> label.shape, label.dtype.name
    ((1, 1), 'int8')
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    paddle = _check_inputs(params, settings, phase)
    x = check_coordinates("x", x)
    v = check_coordinates("v", v)
    check_allocation("x, v", (x.size, v.size), items=x.size * v.size, item_bytes=3, hint="simulate a smaller tile")
    check_flight("params.apex_height", params.apex_height, period=paddle.design.period, gravity=params.gravity,
                 height=settings.height_limit + params.stroke)
    label = np.empty((x.size, v.size), dtype=np.int8)
    steps = np.empty((x.size, v.size), dtype=np.int16)
    tile_kernel(
        x, v, paddle.trajectory.kernel_args(), settings.kernel_args(), params.gravity, params.restitution,
        paddle.join_time, paddle.design.period, paddle.switch_position, certified_regions(params, settings), label, steps,
    )  # fmt: skip
    return label, steps


def default_grid(params=None, settings=None, nx=512, nv=512):
    """The reference grid of MODEL.md section 5: inclusive linspaces x in [-A, h_max], |v| <= sqrt(2 g (h_max + A)).

    Args:
        params: :class:`ModelParameters` (default: the reference): A is its ``stroke``, g its ``gravity``.
        settings: :class:`SimulationSettings` (default: the reference): h_max is its ``height_limit``.
        nx, nv: grid points along x and v.

    Returns:
        ``(x [m], v [m/s])`` 1-D float64 arrays of lengths ``nx`` and ``nv``.
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    check_bundles(params, settings)
    nx = check_int("nx", nx, 2)
    nv = check_int("nv", nv, 2)
    check_allocation("nx", nx, items=nx, item_bytes=8)
    check_allocation("nv", nv, items=nv, item_bytes=8)
    h_max = settings.height_limit
    v_max = math.sqrt(2.0 * params.gravity * (h_max + params.stroke))
    return np.linspace(-params.stroke, h_max, nx), np.linspace(-v_max, v_max, nv)
