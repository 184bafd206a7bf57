"""Balls dropped onto the stabilizing trajectory (thesis Sec. 2.3, Fig. 2.6): which orbit each reaches, and where.

:func:`drop_balls` classifies each drop exactly as the atlas does (MODEL.md sections 3-4, the
one :func:`kernels.simulate.classify_ball`) and, for a ball that reached a periodic orbit,
replays its impacts to report the state right after its deciding impact (impact time, post-impact
velocity), the orbit's impacts per cycle l and paddle periods k.  That state lies within the
classifier's tolerance of the orbit's fixed point, so Newton (:mod:`kernels.continuation`) refines
it to the exact orbit.

Imports numpy, numba and math only, like every kernel.
"""

import numpy as np

from . import labels as L
from ._numba import jit
from .budget import check_allocation, check_impacts
from .designs import StabilizingDesign
from .errors import BasinAtlasError
from .params import ModelParameters, SimulationSettings, check_finite, real_array, short_repr
from .simulate import REGION_COLUMNS, classify_ball, impact_sequence_kernel
from .states import check_bundles

__all__ = ["DropOutcome", "drop_balls"]


@jit
def drop_kernel(paddle, rules, gravity, restitution, join_time, period, t0, heights,
                label_out, steps_out, time_out, velocity_out, lag_out, order_out):  # fmt: skip
    """Classify balls dropped from rest at ``heights`` at time ``t0``; for orbits, their last impact and (l, k)."""
    budget = rules[0]
    tolerance = rules[3]
    times = np.empty(budget)
    positions = np.empty(budget)
    v_pre = np.empty(budget)
    v_post = np.empty(budget)
    no_regions = np.empty((0, REGION_COLUMNS))  # mode "model": MODEL.md section 4 exactly
    for b in range(heights.shape[0]):
        label, steps = classify_ball(paddle, rules, gravity, restitution, join_time, period, no_regions, t0,
                                     heights[b], 0.0)
        label_out[b] = label
        steps_out[b] = steps
        time_out[b] = np.nan
        velocity_out[b] = np.nan
        lag_out[b] = 0
        order_out[b] = 0
        if label < L.P11 or label > L.OTHER or steps < 1:
            continue
        count, _ = impact_sequence_kernel(paddle, gravity, restitution, t0, heights[b], 0.0, 0.0, False,
                                          times[:steps], positions[:steps], v_pre[:steps], v_post[:steps])  # fmt: skip
        last = count - 1
        time_out[b] = times[last]
        velocity_out[b] = v_post[last]
        lag = 2 if label == L.P21 else 1
        if label == L.OTHER and last >= 1:
            ratio = (times[last] - times[last - 1]) / period
            same_velocity = abs(v_pre[last] - v_pre[last - 1]) / (gravity * period) < tolerance
            lag = 1 if abs(ratio - np.floor(ratio + 0.5)) < tolerance and same_velocity else 2
        lag_out[b] = lag
        if last >= lag:
            order_out[b] = int(np.floor((times[last] - times[last - lag]) / period + 0.5))


class DropOutcome:
    """Drops of one design: ``labels`` (int8), ``steps`` (int16), and for orbit labels the state right after
    the deciding impact, ``times`` [s] and ``velocities`` (post-impact) [m/s], with ``lags`` (l) and
    ``orders`` (k); NaN and 0 elsewhere.  ``design`` is the :class:`StabilizingDesign` dropped onto.
    """

    def __init__(self, design, heights, labels, steps, times, velocities, lags, orders):
        self.design, self.heights = design, heights
        self.labels, self.steps = labels, steps
        self.times, self.velocities, self.lags, self.orders = times, velocities, lags, orders


def drop_balls(heights, params=None, settings=None, *, start_time=None):
    """Drop balls from rest at ``heights`` [m] onto the stabilizing trajectory of ``params`` at ``start_time``.

    ``start_time`` [s] defaults to the start of the impact piece (the trajectory's start, phase-0
    frame); the P12/P13 phase is counted from it.

    Args:
        heights: drop heights above the paddle's nominal impact point [m], an array.
        params: :class:`ModelParameters` (default: the reference).
        settings: :class:`SimulationSettings` (default: the reference): the classifier's budget and limits.
        start_time: the drop instant [s].

    Returns:
        :class:`DropOutcome`.
    """
    params = params if params is not None else ModelParameters()
    settings = settings if settings is not None else SimulationSettings()
    check_bundles(params, settings)
    heights = real_array("heights", heights)
    if heights.ndim != 1 or not np.all(np.isfinite(heights)):
        raise BasinAtlasError(f"heights={short_repr(heights)} is invalid: expected a 1-D array of finite drop heights "
                              f"[m]; got shape {heights.shape}")
    check_allocation("heights", heights.shape, items=heights.size, item_bytes=40)
    check_impacts("heights", heights.shape, impacts=heights.size * settings.max_impacts)
    design = StabilizingDesign(params)
    t0 = design.trajectory.start_time if start_time is None else check_finite("start_time", start_time)
    if abs(t0) > 1e7:  # as chaos_paddle's start_time: beyond it a phase is lost in float rounding (or overflows)
        raise BasinAtlasError(f"start_time={t0!r} is invalid: expected |start_time| <= 1e7 s")
    paddle = float(design.trajectory.position(t0))
    if heights.size and not heights.min() > paddle:
        raise BasinAtlasError(f"heights={short_repr(heights)} is invalid: a drop height {float(heights.min())!r} m is not above "
                              f"the paddle ({paddle!r} m at start_time {t0!r} s); balls fall onto the paddle from above")
    n = heights.size
    out = (np.empty(n, np.int8), np.empty(n, np.int16), np.empty(n), np.empty(n), np.empty(n, np.int64),
           np.empty(n, np.int64))  # fmt: skip
    drop_kernel(design.trajectory.kernel_args(), settings.kernel_args(), params.gravity, params.restitution, t0,
                design.period, t0, heights, *out)  # fmt: skip
    return DropOutcome(design, heights, *out)
