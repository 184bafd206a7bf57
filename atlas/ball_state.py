"""Each ball's state at a switching instant, estimated from its observed impact times and the paddle's known motion.

The robot is blind: its best sensor is the impact times.  Between impacts a ball flies freely,
and an impact happens on the paddle, whose position the robot knows at every instant.  So two
consecutive observed impacts of a ball, at t0 < t1 with the paddle at x_P(t0), x_P(t1), fix the
flight between them (MODEL.md 1):

* it left t0 at w0 = (x_P(t1) - x_P(t0)) / tau + g tau / 2 and arrived at t1 at v- = w0 - g tau
  (tau = t1 - t0);
* with the ball's restitution estimate e and the paddle's velocity u1 at t1, Newton's law gives the
  velocity after t1, v+ = -e v- + (1 + e) u1;
* that flight, propagated to a candidate instant t (s = t - t1), is the state x = x_P(t1) + v+ s -
  g s^2 / 2, v = v+ - g s, in the frame of the atlas's grid (MODEL.md 5: the ball's position and
  velocity at the switching instant).

Its error comes from the impact-time noise (t0 and t1 move x_P, u1 and v-; under chaos the paddle
accelerates at 2g, so v+ moves by about (1 + e) 2g per second of t1 error) and from e's
uncertainty; the covariance is linearised exactly in (t0, t1, e).  The planner fuses it with the
measured state (a Kalman update of (x, v, e); :func:`kernels.screen.fuse_impact_states`) and
hands the fused mean to its screen and the fused covariance to its predicted-success draws.

The estimate is refused for a ball (the measured state alone is used) where the flight into t1
did not start at t0 (the first flight after a rest starts from a release, MODEL.md 3), within
``guard_after`` of t1 (the observed t1 may lie on either side of the true one), and from
``guard_before`` before the flight's predicted next impact on (an impact the robot has not
observed yet: the flight no longer applies).  The next impact is found by the exact solver on the
paddle segments the planner commanded, flying across a segment change.
"""

import bisect
import math

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.params import GRAVITY, check_range
from ..kernels.screen import FLIGHT_COLUMNS, FLIGHT_SUMS, fuse_impact_states
from ..kernels.simulate import locate_piece, next_impact
from .restitution import checked_impact_time_noise

__all__ = ["BallStateEstimator", "cholesky_covariance", "flight_terms", "predicted_next_impact"]

#: Index of each column of a flight row.
_COLUMN = {name: i for i, name in enumerate(FLIGHT_COLUMNS)}


def flight_terms(first, second, gravity=GRAVITY):
    """The flight between two impacts ``(t [s], x [m], u [m/s], a [m/s^2])`` (paddle state at each):
    ``(v_minus [m/s], d v_minus / d t0, d v_minus / d t1 [m/s^2])``, the arrival velocity at the
    second impact and its derivatives in the two impact times."""
    (t0, x0, u0, _), (t1, x1, u1, _) = first, second
    tau = t1 - t0
    w0 = (x1 - x0) / tau + gravity * tau / 2
    dw0 = (-u0 / tau + (x1 - x0) / tau**2 - gravity / 2, u1 / tau - (x1 - x0) / tau**2 + gravity / 2)
    return w0 - gravity * tau, dw0[0] + gravity, dw0[1] - gravity


def predicted_next_impact(segments, t1, x1, v_plus, gravity=GRAVITY):
    """Time [s] of the next impact of a ball leaving the paddle at ``t1`` [s] from ``x1`` [m] at
    ``v_plus`` [m/s], on the paddle ``segments`` ``[(start [s], kind, Trajectory), ...]`` (inf: none)."""
    starts = [s[0] for s in segments]
    i = max(0, bisect.bisect_right(starts, t1) - 1)
    t0, x0, v0, contact = t1, x1, v_plus, True
    while True:
        paddle = segments[i][2].kernel_args()
        end = starts[i + 1] if i + 1 < len(segments) else math.inf
        piece, offset = locate_piece(paddle, t0)
        t_hit, _, _, found = next_impact(paddle, gravity, t0, x0, v0, contact, piece, offset)
        if found and t_hit < end:
            return t_hit
        if not math.isfinite(end):
            return math.inf
        d = end - t0  # fly on to the segment change
        t0, x0, v0, contact = end, x0 + v0 * d - 0.5 * gravity * d * d, v0 - gravity * d, False
        i += 1


class BallStateEstimator:
    """The balls' last observed flights, and their states at candidate instants (module docstring).

    Args:
        n_balls: number of balls.
        time_noise: standard deviation [s] of an observed impact time, > 0.
        gravity: g [m/s^2].
        rest_interval: [s] impacts closer than this mean the ball rests; the flight after its release is refused.
        guard_after, guard_before: [s] see the module docstring (defaults: 5 and 10 impact-time sds).
    """

    def __init__(self, n_balls, time_noise, *, gravity=GRAVITY, rest_interval=1e-3, guard_after=None,
                 guard_before=None):
        self.n_balls = int(n_balls)
        self.time_noise = checked_impact_time_noise("time_noise", time_noise)
        self.gravity = check_range("gravity", gravity, 0.0)
        self.rest_interval = check_range("rest_interval", rest_interval, 0.0, low_open=False)
        self.guard_after = 5.0 * self.time_noise if guard_after is None else check_range(
            "guard_after", guard_after, 0.0, low_open=False)
        self.guard_before = 10.0 * self.time_noise if guard_before is None else check_range(
            "guard_before", guard_before, 0.0, low_open=False)
        self.reset()

    def reset(self):
        """Forget every impact."""
        n = self.n_balls
        self._impacts = [[] for _ in range(n)]  # the last two impacts (t, x, u, a) of each ball
        self._after_rest = [False] * n  # the ball's next flight starts from a release
        self._rows = np.zeros((n, len(FLIGHT_COLUMNS)))
        self._sums = np.zeros((n, len(FLIGHT_SUMS)))  # the current flight's measurements (fuse_impact_states)
        self._keys = [None] * n  # what each row's next impact and e were computed for

    def observe(self, ball, time, position, velocity, acceleration):
        """Feed one impact of ``ball``: its time [s] and the paddle's position [m], velocity [m/s] and
        acceleration [m/s^2] then (the caller has checked it)."""
        impact = (float(time), float(position), float(velocity), float(acceleration))
        previous = self._impacts[ball][-1] if self._impacts[ball] else None
        if previous is not None and impact[0] - previous[0] < self.rest_interval:
            self._after_rest[ball] = True  # a rest: the flight into the next impact starts from a release
            self._impacts[ball] = [impact]
        elif self._after_rest[ball] or previous is None:
            self._after_rest[ball] = False
            self._impacts[ball] = [impact]
        else:
            self._impacts[ball] = [previous, impact]
        self._keys[ball] = None
        self._sums[ball] = 0.0  # a new flight: its measurements start afresh
        row = self._rows[ball]
        row[:] = 0.0
        if len(self._impacts[ball]) == 2:
            v_minus, d0, d1 = flight_terms(*self._impacts[ball], gravity=self.gravity)
            row[[_COLUMN["valid"], _COLUMN["v_minus"], _COLUMN["dv_minus_dt0"], _COLUMN["dv_minus_dt1"]]] = (
                1.0, v_minus, d0, d1)
        row[_COLUMN["t1"]:_COLUMN["a1"] + 1] = impact

    def rows(self, segments, estimates):
        """(balls, 11) flight rows (:data:`kernels.screen.FLIGHT_COLUMNS`) for the paddle ``segments``
        and the restitution ``estimates`` (each with ``mean`` and ``std``)."""
        for b, est in enumerate(estimates):
            key = (len(segments), est.mean, est.std)
            if self._keys[b] == key:
                continue
            row = self._rows[b]
            row[_COLUMN["e_mean"]], row[_COLUMN["e_var"]] = est.mean, est.std**2
            row[_COLUMN["t_next"]] = math.inf
            if row[_COLUMN["valid"]]:
                t1, x1, u1 = row[_COLUMN["t1"]], row[_COLUMN["x1"]], row[_COLUMN["u1"]]
                v_plus = -est.mean * row[_COLUMN["v_minus"]] + (1.0 + est.mean) * u1
                row[_COLUMN["t_next"]] = predicted_next_impact(segments, t1, x1, v_plus, self.gravity)
            self._keys[b] = key
        return self._rows

    def fused(self, segments, estimates, times, x, v, measurement_var, *, use_impacts=True, accumulate=False,
              average=True):
        """The states (x [m], v [m/s], e) at ``times`` (n,) given measured ``x``, ``v`` (balls, n) of variance
        ``measurement_var`` [m^2, m^2/s^2] (inf: no measurement): ``(mean (balls, n, 3), Cholesky factor
        (balls, n, 6), used (balls, n))`` (:func:`kernels.screen.fuse_impact_states`).  ``use_impacts``
        False gives the measured state alone.  Each estimate uses every measurement of the ball's
        current flight up to its instant: the earlier ones this estimator kept (``accumulate`` True
        keeps these too, as the planner's decisions do) and ``times``' own; ``average`` False uses
        the instant's measurement alone."""
        rows = self.rows(segments, estimates)
        if not use_impacts:
            rows = rows.copy()
            rows[:, _COLUMN["valid"]] = 0.0
        n = times.shape[0]
        mean, chol = np.empty((self.n_balls, n, 3)), np.empty((self.n_balls, n, 6))
        used = np.empty((self.n_balls, n), dtype=np.bool_)
        fuse_impact_states(rows, times, x, v, float(measurement_var), self.time_noise**2, self.guard_after,
                           self.guard_before, self.gravity, mean, chol, used, self._sums, bool(accumulate),
                           bool(average))
        return mean, chol, used

    def state(self):
        """JSON-ready state (see :meth:`restore`)."""
        return {"impacts": [[list(i) for i in impacts] for impacts in self._impacts],
                "after_rest": list(self._after_rest), "flight_sums": self._sums.tolist()}

    def restore(self, state):
        """Set the state saved by :meth:`state`."""
        try:
            impacts = [[tuple(float(v) for v in i) for i in ball] for ball in state["impacts"]]
            after_rest = [bool(f) for f in state["after_rest"]]
            if len(impacts) != self.n_balls or len(after_rest) != self.n_balls or any(len(i) > 2 for i in impacts):
                raise ValueError(f"{len(impacts)} balls' impacts, {self.n_balls} expected")
            sums = np.array(state.get("flight_sums", np.zeros((self.n_balls, len(FLIGHT_SUMS)))), dtype=float)
            if sums.shape != (self.n_balls, len(FLIGHT_SUMS)) or not np.isfinite(sums).all():
                raise ValueError(f"flight_sums of shape {sums.shape}, ({self.n_balls}, {len(FLIGHT_SUMS)}) expected")
        except (KeyError, TypeError, ValueError) as error:
            raise BasinAtlasError(f"state={state!r} is not a BallStateEstimator state ({error!r})") from None
        self.reset()
        for b, ball in enumerate(impacts):
            for impact in ball:  # a saved pair is a flight (never a rest), a lone impact none
                self.observe(b, *impact)
            self._after_rest[b] = after_rest[b]
        self._sums[:] = sums


def cholesky_covariance(chol):
    """(..., 3, 3) covariances from the (..., 6) lower Cholesky factors of :meth:`BallStateEstimator.fused`."""
    chol = np.asarray(chol)
    lower = np.zeros(chol.shape[:-1] + (3, 3))
    lower[..., 0, 0], lower[..., 1, 0], lower[..., 1, 1] = chol[..., 0], chol[..., 1], chol[..., 2]
    lower[..., 2, 0], lower[..., 2, 1], lower[..., 2, 2] = chol[..., 3], chol[..., 4], chol[..., 5]
    return lower @ np.swapaxes(lower, -1, -2)
