"""Eager classification of balls in flight from arbitrary states, and the input checks it shares with tiles.

The boundary where names, units and validation turn into arrays for
:func:`kernels.simulate.classify_states_kernel`; :mod:`kernels.tile` reuses the checks.
"""

import numpy as np

from .budget import check_allocation, check_flight
from .errors import BasinAtlasError
from .params import ModelParameters, SimulationSettings, check_range, real_array, short_repr
from .simulate import classify_states_kernel
from .trajectory import Trajectory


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


def per_ball(name, values, shape):
    """``values`` (a scalar or an array broadcastable to ``shape``) as a flat float64 array, named in errors."""
    array = real_array(name, values)
    try:
        return np.broadcast_to(array, shape).ravel()
    except ValueError:
        raise BasinAtlasError(
            f"{name} has shape {array.shape}, which does not fit the states' shape {shape}; "
            "give one value or one per state"
        ) from None


def check_bundles(params, settings):
    """Refuse anything but a :class:`ModelParameters` and a :class:`SimulationSettings`, naming the argument."""
    if not isinstance(params, ModelParameters):
        raise BasinAtlasError(f"params={params!r} must be a kernels.ModelParameters")
    if not isinstance(settings, SimulationSettings):
        raise BasinAtlasError(f"settings={settings!r} must be a kernels.SimulationSettings")


def classify_states(
    x, v, *, trajectory, join_time, stabilizing_period, params=None, settings=None, t0=None, restitution=None
):
    """Labels of balls in flight from states (x [m], v [m/s]) at times ``t0`` [s] under ``trajectory``.

    Unlike :func:`kernels.tile.simulate_tile` there is no R test: any finite state is simulated.  ``join_time``
    is where the P12/P13 phase count starts; ``restitution`` may give each ball its own e.

    Args:
        x, v: ball positions [m] and velocities [m/s], arrays of one shape.
        trajectory: the paddle (:class:`Trajectory`), e.g. a :class:`SwitchedPaddle`'s ``trajectory``.
        join_time: when the paddle joins the stabilizing trajectory [s].
        stabilizing_period: the stabilizing trajectory's period xi [s].
        params: :class:`ModelParameters` (default: the reference); settings: :class:`SimulationSettings`.
        t0: the states' time [s], a scalar or an array like ``x`` (default: the trajectory's start).
        restitution: a per-ball e, an array like ``x`` (default: ``params.restitution`` for all).

    Returns:
        ``(label int8, steps int16)`` with the shape of ``x``.
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    check_bundles(params, settings)
    check_trajectory("trajectory", trajectory)
    x, v = real_array("x", x), real_array("v", v)
    if v.shape != x.shape:
        raise BasinAtlasError(f"x and v must have the same shape; got x.shape={x.shape} and v.shape={v.shape}")
    shape = x.shape
    x = check_coordinates("x", x.ravel())
    v = check_coordinates("v", v.ravel())
    t0 = check_coordinates("t0", per_ball("t0", 0.0 if t0 is None else t0, shape))
    e = params.restitution if restitution is None else restitution
    e = check_coordinates("restitution", per_ball("restitution", e, shape))
    if np.any((e <= 0) | (e >= 1)):
        raise BasinAtlasError(f"restitution values must lie in (0, 1); got {e[(e <= 0) | (e >= 1)][0]!r}")
    join_time = check_range("join_time", join_time, None, None)
    stabilizing_period = check_range("stabilizing_period", stabilizing_period, 0.0)
    check_allocation("x", shape, items=x.size, item_bytes=3)
    if trajectory.periodic:
        check_flight("trajectory", trajectory, period=trajectory.period, gravity=params.gravity,
                     height=settings.height_limit, hint="give a trajectory with a longer period")
    label = np.empty(x.size, dtype=np.int8)
    steps = np.empty(x.size, dtype=np.int16)
    classify_states_kernel(
        t0, x, v, e, trajectory.kernel_args(), settings.kernel_args(), params.gravity, join_time, stabilizing_period,
        label, steps,
    )  # fmt: skip
    return label.reshape(shape), steps.reshape(shape)
