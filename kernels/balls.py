"""Eager wrappers for single-ball impact sequences and for sampling N balls under a paddle.

Used by the orbit catalogue, the chaos attractor and the planner (the chaos phase).
"""

from typing import NamedTuple

import numpy as np

from .errors import BasinAtlasError
from .params import (
    DEFAULT_REST_INTERVAL,
    DEFAULT_RESTITUTION,
    GRAVITY,
    check_finite,
    check_int,
    check_range,
    real_array,
    short_repr,
)
from .simulate import END_BUDGET, END_REST, END_TRAJECTORY, impact_sequence_kernel, sample_states_kernel
from .trajectory import Trajectory

__all__ = ["ImpactSequence", "BallStates", "impact_sequence", "END_BUDGET", "END_REST", "END_TRAJECTORY"]


#: Most impacts one :func:`impact_sequence` call may record: four float64 arrays of this length
#: (128 MiB). Longer runs are made of several calls, each starting where the last one stopped.
MAX_SEQUENCE_IMPACTS = 2**22
#: Longest stretch of simulated time [s] one ``BallStates.sample`` call may cover (27 hours): the
#: work grows with it, so a huge time (1e9 s, say) is refused, not run.
MAX_SAMPLE_SPAN = 1e5
#: The shortest rest interval [s] a time-bounded simulation (:meth:`BallStates.sample`) accepts. Its impacts
#: are bounded only by the time span, so a ball that chatters to rest must be caught by the rest rule: with
#: an interval at or below the float resolution of the impact times (about 1e-14 s at t ~ 100 s), a
#: chattering ball makes impacts 1 ulp apart for ever. impact_sequence, bounded by max_impacts, takes 0.
MIN_SAMPLE_REST_INTERVAL = 1e-9


def _check_flag(name, value):
    if not isinstance(value, (bool, np.bool_)):
        raise BasinAtlasError(f"{name}={short_repr(value)} must be True or False")
    return bool(value)


class ImpactSequence(NamedTuple):
    """Impacts of one ball: ``times`` [s], ``positions`` [m], ``v_pre`` and ``v_post`` [m/s]; ``end`` says why it stopped."""

    times: np.ndarray
    positions: np.ndarray
    v_pre: np.ndarray
    v_post: np.ndarray
    end: int


def impact_sequence(
    trajectory,
    x0,
    v0,
    *,
    t0=None,
    restitution=DEFAULT_RESTITUTION,
    gravity=GRAVITY,
    max_impacts=100,
    rest_interval=DEFAULT_REST_INTERVAL,
    release_at_rest=False,
):
    """The impacts of a ball in free flight from (x0 [m], v0 [m/s]) at time ``t0`` [s] under ``trajectory``.

    ``release_at_rest=False`` stops at rest (the stabilizing rule); True applies ride-and-release
    (the chaos rule, MODEL.md section 3).  ``t0`` defaults to the trajectory's start.

    Args:
        trajectory: the paddle (:class:`Trajectory`).
        x0, v0: the ball's position [m] and velocity [m/s] at ``t0``, above the paddle.
        t0: the start time [s] (default: the trajectory's start).
        restitution: e, in (0, 1); gravity: g [m/s^2], > 0.
        max_impacts: impacts simulated at most (at most ``MAX_SEQUENCE_IMPACTS``).
        rest_interval: two impacts closer than this [s] mean the ball is at rest.
        release_at_rest: apply ride-and-release at a rest instead of stopping.

    Returns:
        :class:`ImpactSequence`.

    Raises:
        BasinAtlasError: a trajectory that is not a :class:`Trajectory`, a non-finite number, or a
            gravity that is not positive.
    """
    if not isinstance(trajectory, Trajectory):
        raise BasinAtlasError(f"trajectory={short_repr(trajectory)} is not a kernels.Trajectory")
    t0 = trajectory.start_time if t0 is None else check_finite("t0", t0)
    x0 = check_finite("x0", x0)
    v0 = check_finite("v0", v0)
    restitution = check_range("restitution", restitution, 0.0, 1.0)
    gravity = check_range("gravity", gravity, 0.0)
    max_impacts = check_int("max_impacts", max_impacts, 0, MAX_SEQUENCE_IMPACTS)
    release_at_rest = _check_flag("release_at_rest", release_at_rest)
    rest_interval = check_range("rest_interval", rest_interval, 0.0, low_open=False)
    if t0 < trajectory.start_time:
        raise BasinAtlasError(f"t0={t0!r} s is before the trajectory starts at {trajectory.start_time!r} s")
    out = [np.empty(max_impacts) for _ in range(4)]
    count, end = impact_sequence_kernel(
        trajectory.kernel_args(), gravity, restitution, t0, x0, v0, rest_interval, release_at_rest, *out
    )
    return ImpactSequence(*(o[:count] for o in out), end)


class BallStates:
    """The states of N balls, advanced in place under a paddle (ride-and-release at rest).

    Attributes:
        flight: (N, 5) [flight start t0 s, x0 m, v0 m/s, previous impact time s, contact flag].
        resting: (N,) bool, riding the paddle (then ``flight[:, 0]`` is the release time).
        restitution: (N,) each ball's own coefficient of restitution.
        impacts: (N,) impacts made so far.
    """

    def __init__(self, t, x, v, restitution):
        x = np.atleast_1d(real_array("x", x))
        v = np.atleast_1d(real_array("v", v))
        n = x.size
        if x.ndim != 1 or v.shape != x.shape:
            raise BasinAtlasError(f"x and v must be 1-D arrays of the same length; got shapes {x.shape} and {v.shape}")
        e = real_array("restitution", restitution)
        if e.ndim > 1 or e.size not in (1, n):
            raise BasinAtlasError(f"restitution has shape {e.shape}; give one value or one per ball ({n})")
        e = np.broadcast_to(e, (n,)).copy()
        for name, values in (("x", x), ("v", v), ("restitution", e)):
            if not np.all(np.isfinite(values)):
                raise BasinAtlasError(f"{name} contains non-finite values {values!r}")
        if np.any((e <= 0) | (e >= 1)):
            raise BasinAtlasError(f"restitution={e!r}: every value must lie in (0, 1)")
        t = check_finite("t", t)
        self.flight = np.empty((n, 5))
        self.flight[:, 0] = t
        self.flight[:, 1] = x
        self.flight[:, 2] = v
        self.flight[:, 3] = -np.inf
        self.flight[:, 4] = 0.0
        self.resting = np.zeros(n, dtype=np.bool_)
        self.restitution = e
        self.impacts = np.zeros(n, dtype=np.int64)

    def __len__(self):
        return self.flight.shape[0]

    def copy(self):
        other = object.__new__(BallStates)
        other.flight = self.flight.copy()
        other.resting = self.resting.copy()
        other.restitution = self.restitution.copy()
        other.impacts = self.impacts.copy()
        return other

    def sample(self, trajectory, times, *, gravity=GRAVITY, rest_interval=DEFAULT_REST_INTERVAL):
        """Advance under ``trajectory`` and return the states at ascending ``times`` [s].

        Returns:
            ``(x, v, resting)`` of shape (N, len(times)); the balls' state is left at the last time's flight.
        """
        if not isinstance(trajectory, Trajectory):
            raise BasinAtlasError(f"trajectory={short_repr(trajectory)} is not a kernels.Trajectory")
        gravity = check_range("gravity", gravity, 0.0)
        rest_interval = check_range("rest_interval", rest_interval, MIN_SAMPLE_REST_INTERVAL, low_open=False,
                                    hint=" s: a shorter one cannot stop a ball that chatters to rest (MODEL.md 3)")
        times = np.ascontiguousarray(np.atleast_1d(real_array("times", times)))
        if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
            raise BasinAtlasError(f"times must be a non-empty 1-D array of finite times; got {times!r}")
        if np.any(np.diff(times) < 0):
            raise BasinAtlasError("times must be ascending")
        if times[0] < trajectory.start_time:
            raise BasinAtlasError(f"times start at {times[0]!r} s, before the trajectory starts at {trajectory.start_time!r} s")
        span = float(times[-1] - self.flight[:, 0].min()) if len(self) else 0.0
        if span > MAX_SAMPLE_SPAN:
            raise BasinAtlasError(f"times reach {times[-1]!r} s, {span:.3g} s after the balls' time; one call "
                                  f"simulates at most MAX_SAMPLE_SPAN = {MAX_SAMPLE_SPAN:g} s")
        n, m = len(self), times.size
        x_out, v_out = np.empty((n, m)), np.empty((n, m))
        rest_out = np.empty((n, m), dtype=np.bool_)
        sample_states_kernel(
            trajectory.kernel_args(),
            gravity,
            self.restitution,
            rest_interval,
            self.flight,
            self.resting,
            times,
            x_out,
            v_out,
            rest_out,
            self.impacts,
        )
        return x_out, v_out, rest_out
