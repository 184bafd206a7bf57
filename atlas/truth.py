"""The true flights of a planned run's balls on one paddle segment: one realization of the run.

A chaos run amplifies round-off: two computations of the same ball that differ in the last bit
(the impact kernel and the state-sampling kernel locate a piece after a rest or across a call in
slightly different ways) part after a few dozen impacts.  A planned run must be *one* run: the
impacts the robot observes and the states it measures must belong to the same flights.  So the
truth on a segment is the exact impact sequence of each ball (:func:`kernels.impact_sequence`,
one call per ball), and a ball's state at any instant is read off it: free flight from the last
impact (or from the segment start), riding the paddle between a rest and its release (MODEL.md 3).
"""

import math

import numpy as np

from .. import kernels
from ..kernels.balls import END_BUDGET
from ..kernels.errors import BasinAtlasError
from ..kernels.simulate import locate_piece, release_time

__all__ = ["SegmentTruth"]


class SegmentTruth:
    """Each ball's exact impacts on one paddle segment from its state at the segment start.

    Args:
        trajectory: the paddle (:class:`kernels.Trajectory`) from ``t`` [s] on.
        t, x, v, restitution: the segment start [s] and each ball's position [m], velocity [m/s]
            and own restitution there (arrays of one length).
        gravity: g [m/s^2]; rest_interval: [s] (MODEL.md 3).
        release_at_rest: a resting ball rides and is released (chaos) or rests for good (stabilizing).
        max_impacts: impacts simulated per ball; :meth:`states` past the last one of a ball that
            ran out of them is refused.
    """

    def __init__(self, trajectory, t, x, v, restitution, *, gravity, rest_interval, release_at_rest, max_impacts):
        self.trajectory, self.start = trajectory, float(t)
        self.x0, self.v0 = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
        self.gravity, self.rest_interval = float(gravity), float(rest_interval)
        self.sequences, self.rests, self.releases = [], [], []
        paddle = trajectory.kernel_args()
        for b in range(self.x0.size):
            seq = kernels.impact_sequence(trajectory, float(self.x0[b]), float(self.v0[b]), t0=self.start,
                                          restitution=float(restitution[b]), gravity=gravity, max_impacts=max_impacts,
                                          rest_interval=rest_interval, release_at_rest=release_at_rest)
            # The kernel's rest rule: an impact closer than rest_interval to the previous one, unless that
            # one was a rest itself (the release starts the clock again).
            close = np.flatnonzero(np.diff(seq.times) < rest_interval) + 1
            rest = np.zeros(seq.times.size, dtype=bool)
            for j in close:
                rest[j] = not rest[j - 1]
            release = np.full(seq.times.size, math.inf)
            if release_at_rest:
                for j in np.flatnonzero(rest):
                    i, offset = locate_piece(paddle, float(seq.times[j]))
                    release[j] = release_time(paddle, self.gravity, float(seq.times[j]), i, offset)[0]
            self.sequences.append(seq)
            self.rests.append(rest)
            self.releases.append(release)

    def states(self, times):
        """The balls' true positions [m] and velocities [m/s] at ascending ``times`` [s]: (balls, n) each."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        n = self.x0.size
        x, v = np.empty((n, times.size)), np.empty((n, times.size))
        g = self.gravity
        for b in range(n):
            seq, rest, release = self.sequences[b], self.rests[b], self.releases[b]
            if times.size and times[-1] > (seq.times[-1] if seq.times.size else self.start) \
                    and seq.end == END_BUDGET:
                raise BasinAtlasError(f"ball {b}: state at {times[-1]!r} s is past its {seq.times.size} simulated "
                                      "impacts (the truth's impact budget)")
            j = np.searchsorted(seq.times, times, side="right") - 1
            before = j < 0
            jj = np.maximum(j, 0)
            t0 = np.where(before, self.start, seq.times[jj] if seq.times.size else self.start)
            x0 = np.where(before, self.x0[b], seq.positions[jj] if seq.times.size else self.x0[b])
            v0 = np.where(before, self.v0[b], seq.v_post[jj] if seq.times.size else self.v0[b])
            flown = times - t0
            x[b], v[b] = x0 + v0 * flown - 0.5 * g * flown * flown, v0 - g * flown
            if seq.times.size and rest.any():
                resting = ~before & rest[jj]
                riding = resting & (times < release[jj])
                released = resting & ~riding
                for k in np.flatnonzero(riding):
                    x[b, k], v[b, k], _ = self.trajectory.state(float(times[k]))
                for k in np.flatnonzero(released):
                    r = float(release[jj[k]])
                    xr, vr, _ = self.trajectory.state(r)
                    flown = times[k] - r
                    x[b, k], v[b, k] = xr + vr * flown - 0.5 * g * flown * flown, vr - g * flown
        return x, v
