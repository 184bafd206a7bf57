"""Eager entry points over the numba kernels: a grid tile, and arbitrary ball states.

These are the boundary where names, units and validation turn into arrays; the pipeline only
schedules :func:`simulate_tile`, and computes exactly what an eager call computes.
"""

import functools
import math

import numpy as np

from .designs import StabilizingDesign, SwitchedPaddle
from .errors import BasinAtlasError
from .params import ModelParameters, SimulationSettings, check_int, check_range, real_array, short_repr
from .simulate import REGION_COLUMNS, classify_states_kernel, tile_kernel
from .trajectory import Trajectory

_NO_REGIONS = np.empty((0, REGION_COLUMNS))
_NO_REGIONS.setflags(write=False)


def check_coordinates(name, values):
    """A finite 1-D float64 array of coordinates, or a BasinAtlasError naming ``name``.

    Strict: real numbers only (ints or floats); bools, strings, complex numbers, ``None`` and
    mappings are refused rather than converted.
    """
    array = np.atleast_1d(real_array(name, values))  # a scalar is one coordinate
    if array.ndim != 1:
        raise BasinAtlasError(f"{name} must be a 1-D array of coordinates; got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = float(array[~np.isfinite(array)][0])
        raise BasinAtlasError(f"{name} contains a non-finite value {bad!r}; states must be finite")
    return array


def check_trajectory(name, trajectory):
    """``trajectory`` if it is a :class:`Trajectory`, else a BasinAtlasError naming ``name``."""
    if not isinstance(trajectory, Trajectory):
        raise BasinAtlasError(f"{name}={short_repr(trajectory)} is not a kernels.Trajectory")
    return trajectory


def _per_ball(name, values, shape):
    """``values`` (a scalar or an array broadcastable to ``shape``) as a flat float64 array, named in errors."""
    array = real_array(name, values)
    try:
        return np.broadcast_to(array, shape).ravel()
    except ValueError:
        raise BasinAtlasError(
            f"{name} has shape {array.shape}, which does not fit the states' shape {shape}; "
            "give one value or one per state"
        ) from None


@functools.lru_cache(maxsize=64)
def certified_regions(params, settings):
    """The kernel rows of the proven regions for ``settings.classification`` (zero rows for "model")."""
    if settings.classification != "certified":
        return _NO_REGIONS
    from .certify import kernel_regions, orbit_certificates

    regions = kernel_regions(orbit_certificates(params, settings), StabilizingDesign(params))
    regions.setflags(write=False)
    return regions


@functools.lru_cache(maxsize=256)
def _paddle(params, phase):
    # One switched paddle per (parameters, phase): tiles of the same slice share it.
    return SwitchedPaddle(params, phase)


def _check_bundles(params, settings):
    if not isinstance(params, ModelParameters):
        raise BasinAtlasError(f"params={params!r} must be a kernels.ModelParameters")
    if not isinstance(settings, SimulationSettings):
        raise BasinAtlasError(f"settings={settings!r} must be a kernels.SimulationSettings")


def _check_inputs(params, settings, phase):
    _check_bundles(params, settings)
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
    label = np.empty((x.size, v.size), dtype=np.int8)
    steps = np.empty((x.size, v.size), dtype=np.int16)
    tile_kernel(
        x, v, paddle.trajectory.kernel_args(), settings.kernel_args(), params.gravity, params.restitution,
        paddle.join_time, paddle.design.period, paddle.switch_position, certified_regions(params, settings), label, steps,
    )  # fmt: skip
    return label, steps


def classify_states(
    x, v, *, trajectory, join_time, stabilizing_period, params=None, settings=None, t0=None, restitution=None
):
    """Labels of balls in flight from states (x [m], v [m/s]) at times ``t0`` [s] under ``trajectory``.

    Unlike :func:`simulate_tile` there is no R test: any finite state is simulated.  ``join_time``
    is where the P12/P13 phase count starts; ``restitution`` may give each ball its own e.

    Returns:
        ``(label int8, steps int16)`` with the shape of ``x``.
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    _check_bundles(params, settings)
    check_trajectory("trajectory", trajectory)
    x, v = real_array("x", x), real_array("v", v)
    if v.shape != x.shape:
        raise BasinAtlasError(f"x and v must have the same shape; got x.shape={x.shape} and v.shape={v.shape}")
    shape = x.shape
    x = check_coordinates("x", x.ravel())
    v = check_coordinates("v", v.ravel())
    t0 = check_coordinates("t0", _per_ball("t0", 0.0 if t0 is None else t0, shape))
    e = params.restitution if restitution is None else restitution
    e = check_coordinates("restitution", _per_ball("restitution", e, shape))
    if np.any((e <= 0) | (e >= 1)):
        raise BasinAtlasError(f"restitution values must lie in (0, 1); got {e[(e <= 0) | (e >= 1)][0]!r}")
    label = np.empty(x.size, dtype=np.int8)
    steps = np.empty(x.size, dtype=np.int16)
    join_time = check_range("join_time", join_time, None, None)
    stabilizing_period = check_range("stabilizing_period", stabilizing_period, 0.0)
    classify_states_kernel(
        t0, x, v, e, trajectory.kernel_args(), settings.kernel_args(), params.gravity, join_time, stabilizing_period,
        label, steps,
    )  # fmt: skip
    return label.reshape(shape), steps.reshape(shape)


def default_grid(params=None, settings=None, nx=512, nv=512):
    """The reference grid of MODEL.md section 5: inclusive linspaces x in [-A, h_max], |v| <= sqrt(2 g (h_max + A)).

    Returns:
        ``(x [m], v [m/s])`` 1-D float64 arrays of lengths ``nx`` and ``nv``.
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    nx = check_int("nx", nx, 2)
    nv = check_int("nv", nv, 2)
    h_max = settings.height_limit
    v_max = math.sqrt(2.0 * params.gravity * (h_max + params.stroke))
    return np.linspace(-params.stroke, h_max, nx), np.linspace(-v_max, v_max, nv)
