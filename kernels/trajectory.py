"""Piecewise-parabolic paddle trajectories (MODEL.md section 2).

A :class:`Trajectory` is an ordered list of pieces (duration > 0 [s], acceleration [m/s^2])
from a start state.  The first ``n_prefix`` pieces are a one-shot prefix (a transfer, say);
the remaining pieces either repeat forever (``periodic=True``) or end the trajectory.

The numba kernels never see this class: :meth:`Trajectory.kernel_args` turns it into a
``(n, 5)`` float64 table ``[t_start, duration, x_start, v_start, acceleration]`` plus the
prefix length, the cycle period (0 for a one-shot trajectory) and the highest paddle
position, which the impact solver uses to skip pieces the ball cannot reach.
"""

import math

import numpy as np

from .arguments import Flag, Integer, Optional, Real, Text, check
from .budget import check_allocation
from .errors import BasinAtlasError
from .params import check_finite, real_array

#: Periodic trajectories must close to this tolerance in position [m] and velocity [m/s].
CLOSURE_TOLERANCE = 1e-9

T_START, DURATION, X_START, V_START, ACCEL = range(5)


class Trajectory:
    """A continuous, piecewise-quadratic paddle motion x_P(t).

    Args:
        durations: piece durations [s], each finite and > 0.
        accelerations: piece accelerations [m/s^2], each finite.
        start_position: x_P at ``start_time`` [m].
        start_velocity: dx_P/dt at ``start_time`` [m/s].
        start_time: time at which the first piece starts [s].
        periodic: whether the pieces after the prefix repeat forever.
        n_prefix: number of leading one-shot pieces before the repeating cycle.
        acceleration_limit: if given, every |acceleration| must be <= it [m/s^2].
        name: used in error messages.

    Raises:
        ValueError: naming the piece and the value for a non-positive or non-finite
            duration, a non-finite acceleration, one beyond ``acceleration_limit``, or a
            periodic cycle that does not close to 1e-9.

    >>> Trajectory([0.5, 0.5], [-2.0, 2.0], 0.0, 0.5).period
    1.0
    """

    def __init__(
        self,
        durations,
        accelerations,
        start_position=0.0,
        start_velocity=0.0,
        start_time=0.0,
        *,
        periodic=True,
        n_prefix=0,
        acceleration_limit=None,
        name="trajectory",
    ):
        # Every argument checked at entry: a bool, string or NaN is named here, not a numpy or int() error later.
        name = check("name", name, Text(max_length=1000))
        periodic = check(f"{name}: periodic", periodic, Flag())
        n_prefix = check(f"{name}: n_prefix", n_prefix, Integer(0, None))
        acceleration_limit = check(f"{name}: acceleration_limit", acceleration_limit,
                                   Optional(Real(0.0, None, finite=False)))  # inf: no limit
        # real_array refuses ragged, non-numeric or complex input with an error naming it (not a numpy TypeError).
        durations = np.atleast_1d(real_array(f"{name}: durations", durations))
        accelerations = np.atleast_1d(real_array(f"{name}: accelerations", accelerations))
        check_allocation(f"{name}: durations", durations, items=durations.size, item_bytes=5 * 8)  # the table
        if durations.ndim != 1 or durations.shape != accelerations.shape or durations.size == 0:
            raise BasinAtlasError(
                f"{name}: durations (shape {durations.shape}) and accelerations (shape {accelerations.shape}) "
                "must be non-empty 1-D arrays of the same length"
            )
        for i, (duration, acceleration) in enumerate(zip(durations.tolist(), accelerations.tolist())):
            if not (math.isfinite(duration) and duration > 0):
                raise BasinAtlasError(f"{name}: piece {i} has duration={duration!r}; durations must be finite and > 0 s")
            if not math.isfinite(acceleration):
                raise BasinAtlasError(f"{name}: piece {i} has acceleration={acceleration!r}; accelerations must be finite")
            if acceleration_limit is not None and abs(acceleration) > acceleration_limit * (1 + 1e-12):
                raise BasinAtlasError(
                    f"{name}: piece {i} has acceleration={acceleration!r} m/s^2, beyond the limit "
                    f"|a| <= acceleration_limit={acceleration_limit!r} m/s^2"
                )
        if not 0 <= n_prefix <= durations.size or (periodic and n_prefix == durations.size):
            raise BasinAtlasError(
                f"{name}: n_prefix={n_prefix!r} must leave at least one cycle piece of {durations.size} "
                "when periodic" if periodic else f"{name}: n_prefix={n_prefix!r} out of range"
            )
        self.name = name
        self.durations = durations
        self.accelerations = accelerations
        self.start_position = check_finite(f"{name}: start_position", start_position)
        self.start_velocity = check_finite(f"{name}: start_velocity", start_velocity)
        self.start_time = check_finite(f"{name}: start_time", start_time)
        self.periodic = bool(periodic)
        self.n_prefix = n_prefix if periodic else durations.size
        self.acceleration_limit = acceleration_limit

        table = np.empty((durations.size, 5))
        t, x, v = self.start_time, self.start_position, self.start_velocity
        for i, (duration, acceleration) in enumerate(zip(durations, accelerations)):
            table[i] = (t, duration, x, v, acceleration)
            x += v * duration + 0.5 * acceleration * duration * duration
            v += acceleration * duration
            t += duration
        self.table = table
        self.table.setflags(write=False)
        self.end_time = t
        self.end_position = x
        self.end_velocity = v
        if self.periodic:
            cycle_x, cycle_v = table[self.n_prefix, X_START], table[self.n_prefix, V_START]
            dx, dv = x - cycle_x, v - cycle_v
            if abs(dx) > CLOSURE_TOLERANCE or abs(dv) > CLOSURE_TOLERANCE:
                raise BasinAtlasError(
                    f"{name}: the periodic cycle (pieces {self.n_prefix}.. of the durations and accelerations, "
                    f"n_prefix={self.n_prefix}, from start_velocity={self.start_velocity!r}) does not close: its end "
                    f"differs from its start by {float(dx)!r} m in position and {float(dv)!r} m/s in velocity "
                    f"(tolerance {CLOSURE_TOLERANCE})"
                )
        self.max_position = float(max(_piece_max(row) for row in table))

    # ------------------------------------------------------------------ derived quantities
    @property
    def n_pieces(self):
        return self.durations.size

    @property
    def cycle_start(self):
        """Time the repeating cycle starts [s] (periodic trajectories)."""
        return float(self.table[self.n_prefix, T_START]) if self.periodic else None

    @property
    def period(self):
        """Duration of the repeating cycle [s]; None for a one-shot trajectory."""
        return float(self.durations[self.n_prefix :].sum()) if self.periodic else None

    def kernel_args(self):
        """``(table, n_prefix, period, max_position)`` for the numba kernels (period 0 if one-shot)."""
        return self.table, self.n_prefix, (self.period if self.periodic else 0.0), self.max_position

    # ------------------------------------------------------------------ evaluation
    def _locate(self, t):
        """Piece index and time offset (a whole number of periods) of time ``t``."""
        t = check_finite("t", t)
        # A pure cycle extends backwards in time too; a trajectory with a prefix or a one-shot one does not.
        if t < self.start_time - 1e-12 and not (self.periodic and self.n_prefix == 0):
            raise BasinAtlasError(f"{self.name}: t={t!r} s is before the trajectory starts at {self.start_time!r} s")
        prefix_end = self.table[self.n_prefix - 1, T_START] + self.durations[self.n_prefix - 1] if self.n_prefix else self.start_time
        offset = 0.0
        if not self.periodic:
            if t > self.end_time + 1e-12:
                raise BasinAtlasError(f"{self.name}: t={t!r} s is after the one-shot trajectory ends at {self.end_time!r} s")
            first, last = 0, self.n_pieces
        elif self.n_prefix and t < prefix_end:
            first, last = 0, self.n_prefix
        else:
            offset = math.floor((t - self.cycle_start) / self.period) * self.period
            first, last = self.n_prefix, self.n_pieces
        starts = self.table[first:last, T_START] + offset
        index = first + max(0, int(np.searchsorted(starts, t, side="right")) - 1)
        return index, offset

    def state(self, t):
        """Paddle position [m], velocity [m/s] and acceleration [m/s^2] at time ``t`` [s]."""
        index, offset = self._locate(t)
        t0, _, x0, v0, a = self.table[index]
        dt = t - t0 - offset
        return x0 + v0 * dt + 0.5 * a * dt * dt, v0 + a * dt, a

    def position(self, t):
        """x_P(t) [m]; ``t`` may be an array."""
        return np.vectorize(lambda s: self.state(s)[0], otypes=[float])(t)

    def velocity(self, t):
        """dx_P/dt(t) [m/s]; ``t`` may be an array."""
        return np.vectorize(lambda s: self.state(s)[1], otypes=[float])(t)

    def acceleration(self, t):
        """d^2x_P/dt^2(t) [m/s^2] (the right-hand value at a piece boundary); ``t`` may be an array."""
        return np.vectorize(lambda s: self.state(s)[2], otypes=[float])(t)

    # ------------------------------------------------------------------ composition
    def starting_at(self, t):
        """This periodic trajectory's cycle, rotated so that it starts at time ``t`` [s].

        The piece containing ``t`` is split in two; the result has no prefix.
        """
        if not self.periodic:
            raise BasinAtlasError(f"{self.name}: only a periodic trajectory can be restarted at another phase")
        index, offset = self._locate(max(t, self.cycle_start))
        x, v, _ = self.state(t)
        piece_start = self.table[index, T_START] + offset
        head = piece_start + self.durations[index] - t  # what remains of the piece containing t
        cycle = range(self.n_prefix, self.n_pieces)
        order = [i for i in cycle if i > index] + [i for i in cycle if i < index]
        durations = [head] + [self.durations[i] for i in order] + [t - piece_start]
        accelerations = [self.accelerations[index]] + [self.accelerations[i] for i in order] + [self.accelerations[index]]
        # Drop slivers left by a t that sits on a piece boundary (they would be zero-length pieces).
        keep = [i for i, d in enumerate(durations) if d > 1e-13 * self.period]
        return Trajectory(
            [durations[i] for i in keep],
            [accelerations[i] for i in keep],
            x,
            v,
            t,
            periodic=True,
            acceleration_limit=self.acceleration_limit,
            name=self.name,
        )

    def shifted(self, dt):
        """The same motion, ``dt`` seconds later."""
        return Trajectory(
            self.durations,
            self.accelerations,
            self.start_position,
            self.start_velocity,
            self.start_time + dt,
            periodic=self.periodic,
            n_prefix=self.n_prefix if self.periodic else 0,
            acceleration_limit=self.acceleration_limit,
            name=self.name,
        )

    def then(self, periodic):
        """This one-shot trajectory followed by ``periodic``, which must start where and when it ends."""
        if self.periodic:
            raise BasinAtlasError(f"{self.name}: only a one-shot trajectory can be followed by another")
        if not periodic.periodic or periodic.n_prefix:
            raise BasinAtlasError(f"{periodic.name}: the continuation must be periodic without a prefix")
        gaps = (
            periodic.start_time - self.end_time,
            periodic.start_position - self.end_position,
            periodic.start_velocity - self.end_velocity,
        )
        if max(abs(g) for g in gaps) > CLOSURE_TOLERANCE:
            raise BasinAtlasError(
                f"{periodic.name} does not continue {self.name}: time/position/velocity gaps {gaps!r} "
                f"exceed {CLOSURE_TOLERANCE}"
            )
        return Trajectory(
            np.concatenate([self.durations, periodic.durations]),
            np.concatenate([self.accelerations, periodic.accelerations]),
            self.start_position,
            self.start_velocity,
            self.start_time,
            periodic=True,
            n_prefix=self.n_pieces,
            name=f"{self.name} then {periodic.name}",
        )

    def __repr__(self):
        kind = "periodic" if self.periodic else "one-shot"
        return (
            f"Trajectory({self.name!r}, {kind}, pieces={self.n_pieces}, n_prefix={self.n_prefix}, "
            f"start=({self.start_time:.6g} s, {self.start_position:.6g} m, {self.start_velocity:.6g} m/s))"
        )


def _piece_max(row):
    """Highest position reached on one piece."""
    _, duration, x0, v0, a = row
    best = max(x0, x0 + v0 * duration + 0.5 * a * duration * duration)
    if a < 0 and 0 < v0 < -a * duration:  # the vertex t = -v0 / a lies inside the piece
        best = max(best, x0 - 0.5 * v0 * v0 / a)
    return best
