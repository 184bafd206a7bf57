"""Online estimate of one ball's coefficient of restitution from its impact times and the paddle's known motion.

The robot is blind: what it observes of a ball are its impacts (their times; the position of an
impact is the paddle's, which the robot knows).  Three consecutive impacts at t0 < t1 < t2, with
the paddle at x_P(t_i), moving at u_i, give one sample of the ball's e (MODEL.md 1):

* the flight t0 -> t1 is free, so the ball left t0 at w0 = (x_P(t1) - x_P(t0) + g tau0^2 / 2) / tau0
  and arrives at t1 at v- = w0 - g tau0 (tau0 = t1 - t0);
* likewise it leaves t1 at v+ = (x_P(t2) - x_P(t1) + g tau1^2 / 2) / tau1;
* Newton's law v+ = -e v- + (1 + e) u1 gives e = (v+ - u1) / (u1 - v-).

Each sample's sensitivity to the three times is exact (chain rule through the paddle's velocity
and acceleration).  With impact-time noise sigma_t, sample i has variance sigma_t^2 |J_i|^2; the
estimate is the inverse-variance weighted mean of the samples and a Gaussian prior (the spread of
the balls' restitutions), and its standard deviation propagates the time noise linearly through
that mean, *including* the correlation of neighbouring samples (they share two of their three
times): var = (1/sigma_p^2 + sigma_t^2 sum_k G_k^2) / W^2, G_k = sum_i w_i dJ_i/dt_k.  It is
updated in O(1) per impact.

A flight that did not start at an impact breaks the formula: the first flight after a rest (two
impacts closer than ``rest_interval``; the ball then rides the paddle and is released, MODEL.md 3)
is skipped, and so is a sample farther than ``outlier`` from the prior mean (a missed impact).
"""

import dataclasses
import math

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.params import DEFAULT_REST_INTERVAL, GRAVITY, check_range

__all__ = ["DEFAULT_IMPACT_TIME_NOISE", "IMPACT_TIME_NOISE_RANGE", "RESTITUTION_SPREAD_RANGE", "RestitutionEstimate",
           "RestitutionEstimator", "checked_impact_time_noise", "checked_restitution_spread", "restitution_sample"]

#: Default standard deviation [s] of an observed impact time (the planner's simulated impact detector).
DEFAULT_IMPACT_TIME_NOISE = 1e-4
#: Valid impact-time noise [s]: the estimators weigh by 1 / sd^2, which must stay a finite float (a 1e-300 s
#: sd squares to 0), and a detector worse than 0.1 s (half a chaos period) cannot time an impact at all.
IMPACT_TIME_NOISE_RANGE = (1e-12, 0.1)
#: Valid prior spread of a ball's e: its inverse square weighs the prior (so > 0 and not denormal), and e
#: lies in (0, 1), so a spread beyond 1 says nothing.
RESTITUTION_SPREAD_RANGE = (1e-9, 1.0)


def checked_impact_time_noise(name, value):
    """``value`` as a float once it is a valid impact-time noise [s] (:data:`IMPACT_TIME_NOISE_RANGE`), else a
    ``BasinAtlasError`` naming ``name``."""
    low, high = IMPACT_TIME_NOISE_RANGE
    return check_range(name, value, low, high, low_open=False, high_open=False,
                       hint=" s; it is the standard deviation of an observed impact time")


def checked_restitution_spread(name, value):
    """``value`` as a float once it is a valid prior spread of e (:data:`RESTITUTION_SPREAD_RANGE`), else a
    ``BasinAtlasError`` naming ``name``."""
    low, high = RESTITUTION_SPREAD_RANGE
    return check_range(name, value, low, high, low_open=False, high_open=False,
                       hint="; it is the standard deviation of the prior on e")


@dataclasses.dataclass(frozen=True)
class RestitutionEstimate:
    """An estimate of e with its standard deviation, from ``samples`` impact triples (0: the prior alone)."""

    mean: float
    std: float
    samples: int


def restitution_sample(t, x, u, a, gravity=GRAVITY):
    """One sample of e from three consecutive impacts, and its gradient in the three times.

    Args:
        t: the impact times (t0, t1, t2) [s].
        x, u, a: the paddle's position [m], velocity [m/s] and acceleration [m/s^2] at those times.

    Returns:
        ``(e, gradient (3,) [1/s])``; e is NaN where the triple cannot give one (a zero flight or
        no relative velocity at t1).
    """
    g = gravity
    tau0, tau1 = t[1] - t[0], t[2] - t[1]
    if not (tau0 > 0 and tau1 > 0):
        return math.nan, np.zeros(3)
    w0 = (x[1] - x[0]) / tau0 + g * tau0 / 2
    v_minus = w0 - g * tau0
    v_plus = (x[2] - x[1]) / tau1 + g * tau1 / 2
    numerator, denominator = v_plus - u[1], u[1] - v_minus
    if not abs(denominator) > 1e-9:
        return math.nan, np.zeros(3)
    e = numerator / denominator
    # d(w0)/dt0, d(w0)/dt1 (tau0 = t1 - t0; d x_P / dt = u) and likewise v_plus in t1, t2.
    dw0 = (-u[0] / tau0 + (x[1] - x[0]) / tau0**2 - g / 2, u[1] / tau0 - (x[1] - x[0]) / tau0**2 + g / 2)
    dvm = (dw0[0] + g, dw0[1] - g)
    dvp = (-u[1] / tau1 + (x[2] - x[1]) / tau1**2 - g / 2, u[2] / tau1 - (x[2] - x[1]) / tau1**2 + g / 2)
    d_num = np.array([0.0, dvp[0] - a[1], dvp[1]])
    d_den = np.array([-dvm[0], a[1] - dvm[1], 0.0])
    return e, (d_num * denominator - numerator * d_den) / denominator**2


class RestitutionEstimator:
    """Running estimate of one ball's e from its observed impacts (see the module docstring).

    Args:
        prior_mean, prior_std: the prior (the balls' nominal e and its spread), prior_std > 0.
        time_noise: standard deviation [s] of an observed impact time, > 0.
        gravity: g [m/s^2].
        rest_interval: [s] impacts closer than this mean the ball rests (its next flight is skipped).
        outlier: samples farther than this from ``prior_mean`` are dropped.

    >>> est = RestitutionEstimator(0.8, 0.005, 1e-4)
    >>> est.estimate().mean, est.estimate().samples
    (0.8, 0)
    """

    def __init__(self, prior_mean, prior_std, time_noise=DEFAULT_IMPACT_TIME_NOISE, *, gravity=GRAVITY,
                 rest_interval=DEFAULT_REST_INTERVAL, outlier=0.1):
        self.prior_mean = check_range("prior_mean", prior_mean, 0.0, 1.0)
        self.prior_std = checked_restitution_spread("prior_std", prior_std)
        self.time_noise = checked_impact_time_noise("time_noise", time_noise)
        self.gravity = check_range("gravity", gravity, 0.0)
        self.rest_interval = check_range("rest_interval", rest_interval, 0.0, low_open=False)
        self.outlier = check_range("outlier", outlier, 0.0)
        self.reset()

    def reset(self):
        """Forget every impact (the prior alone)."""
        self._recent = []  # the last (t, x, u, a) impacts, at most 3
        self._skip_until = 0  # impacts still to arrive before a flight counts again (after a rest)
        self._weight = 1.0 / self.prior_std**2
        self._weighted = self.prior_mean / self.prior_std**2
        self._closed = 0.0  # sum of G_k^2 over the times no later sample touches
        self._open = [0.0, 0.0]  # G of the last two impact times
        self._samples = 0

    def observe(self, time, position, velocity, acceleration):
        """Feed one impact: its time [s] and the paddle's position [m], velocity [m/s], acceleration [m/s^2] then."""
        impact = (float(time), float(position), float(velocity), float(acceleration))
        if self._recent and impact[0] - self._recent[-1][0] < self.rest_interval:
            # A rest: the flight after the next impact starts from a release, not from an impact.
            self._recent, self._skip_until = [], 2
            self._close_open()
            return
        self._recent = [*self._recent[-2:], impact]
        if self._skip_until:
            self._skip_until -= 1
            self._recent = self._recent[-1:]
            self._close_open()
            return
        if len(self._recent) < 3:
            if len(self._recent) == 1:
                self._close_open()
            return
        t, x, u, a = (np.array(column) for column in zip(*self._recent))
        e, gradient = restitution_sample(t, x, u, a, self.gravity)
        spread = float(np.dot(gradient, gradient))
        if not math.isfinite(e) or abs(e - self.prior_mean) > self.outlier or spread <= 0:
            self._close_open()
            self._recent = self._recent[-2:]
            self._open = [0.0, 0.0]
            return
        w = 1.0 / (self.time_noise**2 * spread)
        self._weight += w
        self._weighted += w * e
        self._samples += 1
        # G of t0 is final now (no later sample touches it); t1, t2 stay open.
        self._closed += (self._open[0] + w * gradient[0]) ** 2
        self._open = [self._open[1] + w * gradient[1], w * gradient[2]]

    def _close_open(self):
        self._closed += self._open[0] ** 2 + self._open[1] ** 2
        self._open = [0.0, 0.0]

    def estimate(self):
        """The current :class:`RestitutionEstimate` (mean, standard deviation, samples used)."""
        total = self._closed + self._open[0] ** 2 + self._open[1] ** 2
        variance = (1.0 / self.prior_std**2 + self.time_noise**2 * total) / self._weight**2
        return RestitutionEstimate(self._weighted / self._weight, math.sqrt(variance), self._samples)

    def state(self):
        """The estimator's state as JSON-ready values (see :meth:`restore`)."""
        return {"recent": [list(i) for i in self._recent], "skip_until": self._skip_until, "weight": self._weight,
                "weighted": self._weighted, "closed": self._closed, "open": list(self._open),
                "samples": self._samples}

    def restore(self, state):
        """Set the state saved by :meth:`state` (same prior and noise)."""
        try:
            self._recent = [tuple(float(v) for v in i) for i in state["recent"]]
            self._skip_until = int(state["skip_until"])
            self._weight, self._weighted = float(state["weight"]), float(state["weighted"])
            self._closed, self._open = float(state["closed"]), [float(v) for v in state["open"]]
            self._samples = int(state["samples"])
        except (KeyError, TypeError, ValueError) as error:
            raise BasinAtlasError(f"state={state!r} is not a RestitutionEstimator state ({error!r})") from None
