"""The online pattern planner: an object a robot's control loop drives, one observation at a time.

One module over 500 lines: the planner's state machine, its decision rules and its saved state
share the private records below, and splitting them would spread one object over three files.

The loop feeds it what the robot observes and asks it what to do:

* :meth:`OnlinePlanner.observe_impact` takes each observed impact (ball, time, and the position
  where known) as it happens: it updates that ball's restitution estimate (:mod:`atlas.restitution`)
  and, after a switch, checks the ball's impacts against the orbit it was assigned (an early
  failure ends the try at the next stabilizing bottom, instead of after the slowest ball's outcome);
* :meth:`OnlinePlanner.candidates` lists the switching instants of the current chaos run (the
  chaos phase equals a phase of the atlas), and :meth:`OnlinePlanner.decide` takes the balls'
  measured states there and answers whether to switch;
* :attr:`OnlinePlanner.command` is always the next command: keep stabilizing, go to chaos at t,
  or switch at t (with the chosen phase, assignment of balls to orbits and predicted success).

Bad observations raise one :class:`ObservationError` and leave the state as it was.  The whole
state saves to JSON-ready values (:meth:`OnlinePlanner.state`) and restores against the same atlas
(:meth:`OnlinePlanner.restore`), so a controller can restart.  :func:`atlas.planner.plan` is a
simulation that drives this object, so the controller and the studies share one code path.

The decision methods (``method``):

* ``"predicted"`` (default): each candidate is scored by its predicted chance of success.  A
  screen interpolates each ball's saturated basin margin (in cells; the cap is 1 for P21, whose
  basin holds no 4x4 block, 2 for the others, so every orbit gets the rule that serves it) on
  every restitution slice the ball's estimate spans (mean +- 2 sd), and keeps the least of them,
  so slices must agree.  A candidate whose best assignment has every ball's screen score >=
  :data:`SCREEN_LEVEL` is then scored by simulation: ``samples`` draws per ball of the true state
  (measured state plus the measurement noise) and of e (the estimate and its sd) give each ball's
  chance of each orbit; the assignment with the largest product is chosen, and the planner
  switches when that product clears the threshold, which falls linearly in time from
  ``threshold[0]`` at the first chaos start to ``threshold[1]`` at ``give_up``.
* ``"direct"``: simulate each measured state with the estimated e (the shifting window, 3.4.2).
  With the true states and e (``known_restitution``, no noise) it is the *ideal* planner: it
  switches at the first instant whose true outcome matches.
* ``"nna"``, ``"waa"``, ``"ca"``, ``"ra"``, ``"margin"``, ``"thesis"``: the atlas classifiers on the
  slice at the nominal restitution, first accepted candidate (the thesis planner).
"""

import bisect
import collections
import dataclasses
import math
import weakref

import numpy as np

from .. import kernels
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import OTHER, P11, P12A, P12B, P13A, P21, REST, TOO_HIGH, UNRESOLVED
from ..kernels.params import check_finite, check_int, check_range
from ..kernels.screen import accumulate_screen, best_assignment_scores
from .ball_state import BallStateEstimator, cholesky_covariance
from .model import atlas_model
from .options import query_options
from .pattern_names import assignments, find_assignment, orbit_name, parse_pattern
from .restitution import (
    DEFAULT_IMPACT_TIME_NOISE,
    RestitutionEstimate,
    RestitutionEstimator,
    checked_impact_time_noise,
    checked_restitution_spread,
)
from .schema import selection_index
from .switching import DEFAULT_PLANNER_METHOD, PLANNER_METHODS, SwitchPoint, acceptance, accepts, switch_candidates

__all__ = [
    "DEFAULT_MEASUREMENT_NOISE",
    "DEFAULT_METHOD",
    "DEFAULT_RESTITUTION_SPREAD",
    "DEFAULT_SAMPLES",
    "DEFAULT_THRESHOLD",
    "PLANNER_METHODS",
    "SCREEN_LEVEL",
    "VERIFY_MAX_IMPACTS",
    "OBSERVED_HOLD_IMPACTS",
    "Command",
    "ObservationError",
    "ObservedOrbitTest",
    "OnlinePlanner",
]

DEFAULT_METHOD = DEFAULT_PLANNER_METHOD
#: Default standard deviation [m and m/s] of a measured ball state (issue 20's default).
DEFAULT_MEASUREMENT_NOISE = 1e-3
#: Default spread (standard deviation) of the balls' restitutions around the nominal e: the prior.
DEFAULT_RESTITUTION_SPREAD = 0.005
#: Predicted-success threshold at the first chaos start and at ``give_up`` (linear in between).
DEFAULT_THRESHOLD = (0.5, 0.25)
#: Simulated draws per ball of the predicted-success score (24 left the hardest pattern's scores optimistic: the best of many noisy candidates).
DEFAULT_SAMPLES = 48
#: Screen: every ball's interpolated saturated margin (0..1) at least this under the best assignment.
SCREEN_LEVEL = 0.01
#: Margin cap [cells] of the screen per orbit: P21 holds no 4x4 block of cells, so RA's 2 cannot serve it.
MARGIN_CAP = {"P21": 1}
DEFAULT_MARGIN_CAP = 2
#: Largest distance [m] between a reported impact position and the paddle's position then.
POSITION_TOLERANCE = 0.01
#: Observed-orbit test tolerance in units of the impact-time noise (the section 4 test, loosened).
OBSERVED_TOLERANCE_SIGMAS = 10.0
#: Consecutive impacts on which the observed-orbit test must name the same orbit before it is the ball's
#: verdict: at the loosened tolerance a passing transient matches the section 4 test's 2l pairs for a few
#: impacts (issue 20: a ball leaving at P13's take-off for 6 impacts, then settling on P11, was accepted).
OBSERVED_HOLD_IMPACTS = 12
#: How far [estimate sds] a restitution slice may lie from the estimate and still be consulted.
SLICE_SPAN_SIGMAS = 2.0
#: Impacts after a switch within which a ball must settle on its orbit (the planner's own verdict from the
#: observed impacts, the simulated outcomes it decides by, and the truth re-simulation that confirms a
#: success): a P21 ball still converging at the atlas's 100 impacts is not yet a failure.
VERIFY_MAX_IMPACTS = 1000
#: Label codes the screen counts as P21's basin: P21 and the points undecided at the atlas's budget.
P21_SCREEN_MEMBERS = kernels.membership_table(np.array([P21, UNRESOLVED]))

STABILIZE, CHAOS, SWITCH = "stabilize", "chaos", "switch"
#: Capped margins kept per atlas: (orbit, restitution slice) entries of (phases, nx, nv) int8 (16 MiB each
#: for the planner atlas's 64 phases of 512 x 512, so at most 640 MiB).
MARGIN_CACHE_SIZE = 40
_MARGIN_CACHE = weakref.WeakKeyDictionary()


class ObservationError(BasinAtlasError):
    """An observation the planner refuses (out of time order, unknown ball, non-finite, off the paddle)."""


@dataclasses.dataclass(frozen=True)
class Command:
    """What the paddle does next: ``action`` "stabilize" (keep the stabilizing trajectory), "chaos" (go to
    chaos at ``time`` [s], or stay in it) or "switch" (switch at ``time`` at ``phase``), with the switch's
    ``assignment`` (ball -> orbit) and ``predicted_success`` (NaN where the method has no score)."""

    action: str
    time: float
    phase: float | None = None
    assignment: tuple | None = None
    predicted_success: float = math.nan


def _method(method):
    name = method.lower() if isinstance(method, str) else None
    if name not in PLANNER_METHODS:
        raise BasinAtlasError(f"method={method!r} is not a known method; valid methods are {list(PLANNER_METHODS)}")
    return name


def _phase_list(phases, available):
    """The candidate phases as a non-empty list (each is matched to the atlas later)."""
    if isinstance(phases, np.ndarray) and phases.ndim != 1:
        if phases.ndim != 0:
            raise BasinAtlasError(f"phases={phases!r} must be a 1-D list of phases the atlas holds, from {available}")
        return [phases.item()]
    values = list(phases) if isinstance(phases, (list, tuple, np.ndarray)) else [phases]
    if not values:
        raise BasinAtlasError(f"phases={phases!r} is empty; give phases the atlas holds, from {available}, or None for all")
    return values


def checked_flag(name, value):
    """``value`` as a bool once it is checked to be True or False, else a ``BasinAtlasError`` naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise BasinAtlasError(f"{name}={value!r} must be True or False")
    return bool(value)


#: Largest standard deviation the planner takes [m, m/s, or of e]: far beyond any physical noise of a ball
#: a paddle juggles, and small enough that its square and the sums of squares stay finite floats.
MAX_STANDARD_DEVIATION = 1e6


def checked_standard_deviation(name, value):
    """``value`` itself once it is checked to be a standard deviation (finite, in [0, 1e6]), else a
    ``BasinAtlasError`` naming ``name``."""
    check_range(name, value, 0.0, MAX_STANDARD_DEVIATION, low_open=False, high_open=False,
                hint="; it is a standard deviation")
    return value


@dataclasses.dataclass(frozen=True)
class _Config:
    """The planner's checked arguments (JSON-ready: :meth:`OnlinePlanner.state` saves them)."""

    pattern: tuple
    method: str
    phases: tuple
    measurement_noise: float
    restitution_spread: float
    impact_time_noise: float
    chaos_start: float
    give_up: float
    retries: int
    threshold: tuple
    samples: int
    seed: int
    known_restitution: tuple | None
    parameters: dict
    options: object = None
    fuse_impacts: bool = True
    average_measurements: bool = True


class ObservedOrbitTest:
    """One ball after a switch: its observed impacts tested against its assigned ``orbit`` (MODEL.md 4, loosened).

    The post-impact velocity of impact n follows from the times of impacts n and n+1 [s] and the
    paddle's positions then [m] (free flight).  An orbit is the verdict only once the section 4 test has
    named it on ``hold`` consecutive impacts; a rest or a flight over the height limit is a verdict at once.
    ``verdict`` is None (undecided), the observed code (when it is the assigned orbit) or a failure code
    (another orbit, REST, TOO_HIGH, UNRESOLVED); ``ok`` says whether it is the assigned orbit.
    ``join_time`` [s] is the stabilizing trajectory's first bottom, ``period`` [s] its period,
    ``tol_t``/``tol_v`` the test's tolerances (fractions of the period and of g times the period).
    """

    def __init__(self, orbit, join_time, period, settings, gravity, tol_t, tol_v, hold=OBSERVED_HOLD_IMPACTS):
        self.orbit, self.join_time, self.period = orbit, join_time, period
        self.settings, self.gravity, self.tol_t, self.tol_v = settings, gravity, tol_t, tol_v
        self.hold = int(hold)
        self.times, self.positions, self.velocities = [], [], []
        self.verdict, self.ok = None, None
        self.candidate, self.streak = None, 0  # the code the test names now, and on how many impacts in a row

    def add(self, t, x_paddle):
        """Add the ball's next observed impact at time ``t`` [s], the paddle then at ``x_paddle`` [m]."""
        if self.verdict is not None:
            return
        if self.times:
            tau = t - self.times[-1]
            if tau < self.settings.rest_interval:
                return self.decide(REST)
            v_post = (x_paddle - self.positions[-1] + 0.5 * self.gravity * tau * tau) / tau
            if self.positions[-1] + max(v_post, 0.0) ** 2 / (2 * self.gravity) > self.settings.height_limit:
                return self.decide(TOO_HIGH)
            self.velocities.append(v_post)
        self.times.append(t)
        self.positions.append(x_paddle)
        code = self._classified()
        if code is None:
            self.candidate, self.streak = None, 0
        elif code == self.candidate:
            self.streak += 1
        else:
            self.candidate, self.streak = code, 1
        if code is not None and self.streak >= self.hold:
            return self.decide(code)
        if len(self.times) > VERIFY_MAX_IMPACTS:
            self.decide(UNRESOLVED)

    def decide(self, code):
        """Record the ball's verdict ``code`` (whether it is the assigned orbit goes to ``ok``)."""
        self.verdict = int(code)
        self.ok = bool(accepts(np.array([code]), self.orbit)[0])

    def _classified(self):
        """The section 4 test on the impacts whose post-impact velocity is known; a code or None."""
        n = len(self.velocities)
        g_xi = self.gravity * self.period
        for l in (1, 2):
            if n < 3 * l:
                continue
            ks = set()
            for j in range(n - 2 * l, n):
                ratio = (self.times[j] - self.times[j - l]) / self.period
                k = round(ratio)
                if k < 1 or abs(ratio - k) >= self.tol_t or abs(self.velocities[j] - self.velocities[j - l]) / g_xi >= self.tol_v:
                    break
                ks.add(k)
            else:
                if len(ks) == 1:
                    return _code(l, ks.pop(), math.floor((self.times[n - 1] - self.join_time) / self.period))
        return None

    def state(self):
        return {"times": self.times, "positions": self.positions, "velocities": self.velocities,
                "verdict": self.verdict, "ok": self.ok, "candidate": self.candidate, "streak": self.streak}

    def restore(self, state):
        self.times, self.positions = list(state["times"]), list(state["positions"])
        self.velocities, self.verdict, self.ok = list(state["velocities"]), state["verdict"], state["ok"]
        self.candidate, self.streak = state["candidate"], int(state["streak"])


def _code(l, k, m):
    if l == 1 and k == 1:
        return P11
    if l == 1 and k == 2:
        return P12A if m % 2 == 0 else P12B
    if l == 1 and k == 3:
        return P13A + m % 3
    if l == 2 and k == 1:
        return P21
    return OTHER


class _Slices:
    """The atlas side: switch points per phase, and per (phase, restitution slice) the stacked
    margins of the pattern's orbits (loaded on first use) for the screen."""

    def __init__(self, atlas, phases, e_values, parameters, params, settings, orbits):
        self.atlas, self.phases, self.e_values, self.parameters = atlas, phases, np.asarray(e_values), parameters
        self.params, self.settings, self.orbits = params, settings, orbits
        # Outcomes are simulated up to VERIFY_MAX_IMPACTS, the budget the truth re-simulation gives a ball.
        long_settings = settings.replace(max_impacts=max(settings.max_impacts, VERIFY_MAX_IMPACTS))
        self.switches = [SwitchPoint(params, long_settings, p) for p in phases]
        self.caps = np.array([MARGIN_CAP.get(o, DEFAULT_MARGIN_CAP) for o in orbits], dtype=float)[:, None]
        self.flat_caps = np.ascontiguousarray(self.caps[:, 0])
        self._margins = {}
        self._legacy = None
        self.nominal_index = 0

    def slice(self, p, s):
        return self.atlas.slice(phase=self.phases[p], **{**self.parameters, "restitution": float(self.e_values[s])})

    def margins(self, s):
        """(phases, orbits, nx, nv) int8 margins of restitution slice ``s`` and the grid (x0, dx, v0, dv)."""
        found = self._margins.get(s)
        if found is None:
            parts = [self._orbit_margins(s, o, int(c)) for o, c in zip(self.orbits, self.caps[:, 0])]
            found = self._margins[s] = (np.stack([part[0] for part in parts], axis=1), parts[0][1])
        return found

    def _orbit_margins(self, s, orbit, cap):
        """(phases, nx, nv) int8 margins of ``orbit`` capped at ``cap``, shared by the planners of one atlas
        (a pattern study plans thousands of runs on the same slices)."""
        cache = _MARGIN_CACHE.setdefault(self.atlas, collections.OrderedDict())
        key = (tuple(self.phases), tuple(sorted(self.parameters.items())), float(self.e_values[s]), orbit, cap)
        found = cache.get(key)
        if found is None:
            stacks, grid = [], None
            for p in range(len(self.phases)):
                atlas_slice = self.slice(p, s)
                grid = atlas_slice.grid  # one (x, v) grid for every phase of the atlas
                if orbit == "P21":
                    # Near P21's threshold (e ~ 0.795-0.8) most of its basin converges too slowly to be
                    # decided in the atlas's 100 impacts (UNRESOLVED even when certified), so the screen
                    # counts those points too; the simulated score, run to VERIFY_MAX_IMPACTS, judges them.
                    margin = kernels.basin_margin(atlas_slice.labels, P21_SCREEN_MEMBERS, cap + 1)
                else:
                    margin = atlas_slice.margin(orbit, radius=cap)
                stacks.append(np.minimum(margin, cap).astype(np.int8))
            found = cache[key] = (np.stack(stacks), grid)
            while len(cache) > MARGIN_CACHE_SIZE:
                cache.popitem(last=False)
        cache.move_to_end(key)
        return found

    def legacy(self):
        """One slice per phase at the nominal restitution (the thesis's classifiers)."""
        if self._legacy is None:
            self._legacy = [self.slice(p, self.nominal_index) for p in range(len(self.phases))]
        return self._legacy

    def screen(self, s, p, x, v):
        """(orbits, n) interpolated saturated margins (0..1) of states ``x``, ``v`` [m, m/s] (n,) at phases ``p`` (n,)."""
        stack, (x0, dx, v0, dv) = self.margins(s)
        fx, fv = (x - x0) / dx, (v - v0) / dv
        i, j = np.floor(fx).astype(np.int64), np.floor(fv).astype(np.int64)
        inside = (i >= 0) & (j >= 0) & (i < stack.shape[2] - 1) & (j < stack.shape[3] - 1)
        i, j = np.where(inside, i, 0), np.where(inside, j, 0)
        wx, wv = fx - i, fv - j
        m = stack[p, :, i, j] * ((1 - wx) * (1 - wv))[:, None]
        m += stack[p, :, i + 1, j] * (wx * (1 - wv))[:, None]
        m += stack[p, :, i, j + 1] * ((1 - wx) * wv)[:, None]
        m += stack[p, :, i + 1, j + 1] * (wx * wv)[:, None]
        return np.where(inside[None, :], m.T / self.caps, 0.0)


class OnlinePlanner:
    """Plan a juggling pattern online; see the module docstring for the protocol and the methods.

    Args:
        atlas: an opened :class:`atlas.Atlas`.  An atlas that sweeps the ball's restitution (design
            held, ``[model] design_restitution``) is consulted at the slices each ball's estimate spans.
        pattern: orbit names (multiset), one per ball, e.g. ``"P11,P12A,P12B,P13"``.
        method: a decision method (module docstring), default "predicted".
        phases: candidate switching phases (default: every phase of the atlas).
        measurement_noise: standard deviation [m and m/s] of the measured states given to :meth:`decide`.
        restitution_spread: standard deviation of the balls' e around the nominal e (the estimates' prior).
        impact_time_noise: standard deviation [s] of the observed impact times.
        chaos_start: the paddle leaves for chaos at the first stabilizing bottom at or after it [s].
        give_up: chaos time [s] after which the planner stops trying.
        retries: how many failed switches are retried.
        threshold: (start, end) of the predicted-success threshold ("predicted").
        samples: simulated draws per ball of the predicted-success score.
        seed: seeds the score's draws.
        known_restitution: each ball's e, known exactly (the ideal planner); None: estimated.
        fuse_impacts: the "predicted" and "direct" methods judge each ball by its state estimated
            from its last observed flight (impact times and the paddle's motion,
            :mod:`atlas.ball_state`) fused with the measured state; False: the measured state alone.
        average_measurements: the fused state uses every measurement of the ball's current flight
            (their noise independent between instants, it averages down); False: the instant's alone.
        options: classifier options of the atlas methods (:class:`atlas.query.QueryOptions`).
        **parameters: exact parameter coordinates of the atlas slice when swept (a given
            ``restitution`` pins every look-up to that slice).
    """

    def __init__(self, atlas, pattern, *, method=DEFAULT_METHOD, phases=None, measurement_noise=DEFAULT_MEASUREMENT_NOISE,
                 restitution_spread=DEFAULT_RESTITUTION_SPREAD, impact_time_noise=DEFAULT_IMPACT_TIME_NOISE,
                 chaos_start=3.0, give_up=300.0, retries=1000, threshold=DEFAULT_THRESHOLD, samples=DEFAULT_SAMPLES,
                 seed=0, known_restitution=None, options=None, fuse_impacts=True, average_measurements=True,
                 **parameters):
        pattern = parse_pattern(pattern)
        method = _method(method)
        threshold = tuple(check_range("threshold", t, 0.0, 1.0, low_open=False, high_open=False)
                          for t in (threshold if isinstance(threshold, (list, tuple)) else (threshold, threshold)))
        if len(threshold) != 2:
            raise BasinAtlasError(f"threshold={threshold!r} must be one value or (start, end) in [0, 1]")
        known = None
        if known_restitution is not None:
            known = tuple(check_range("known_restitution", e, 0.0, 1.0) for e in np.atleast_1d(known_restitution))
            if len(known) != len(pattern):
                raise BasinAtlasError(f"known_restitution={known_restitution!r} must give one e per ball ({len(pattern)})")
        config = _Config(
            pattern=pattern, method=method, phases=(),
            measurement_noise=checked_standard_deviation("measurement_noise", measurement_noise),
            restitution_spread=checked_restitution_spread("restitution_spread", restitution_spread),
            impact_time_noise=checked_impact_time_noise("impact_time_noise", impact_time_noise),
            chaos_start=check_range("chaos_start", chaos_start, 0.0, 3600.0, low_open=False, high_open=False),
            give_up=check_range("give_up", give_up, 0.0, 3600.0, high_open=False),
            retries=check_int("retries", retries, 0), threshold=threshold,
            samples=check_int("samples", samples, 1, 4096), seed=check_int("seed", seed, 0),
            known_restitution=known, parameters=dict(parameters), options=query_options(options),
            fuse_impacts=checked_flag("fuse_impacts", fuse_impacts),
            average_measurements=checked_flag("average_measurements", average_measurements),
        )
        self._setup(atlas, config, phases)

    def _setup(self, atlas, config, phases):
        available = atlas.selection_values("phase")
        phases = available if phases is None else [available[selection_index("phase", available, p)]
                                                   for p in _phase_list(phases, available)]
        parameters = dict(config.parameters)
        e_axis = atlas.selection_values("restitution")
        design = atlas.dataset.attrs.get("design_restitution")
        if "restitution" in parameters:
            e_values = [e_axis[selection_index("restitution", e_axis, parameters.pop("restitution"))]]
        elif len(e_axis) > 1 and design is None:
            raise BasinAtlasError(f"the atlas sweeps restitution over {e_axis} with the stabilizing design moving "
                                  "along; the planner needs one paddle: build it with [model] design_restitution "
                                  "(the built-in spec 'planner'), or pass restitution= to pick one slice")
        else:
            e_values = list(e_axis)
        params, settings = atlas_model(atlas, {**parameters, "phase": phases[0], "restitution": e_values[0]})
        # The balls' nominal e (the estimates' prior mean): the design's on a ball-restitution axis, else the slice's.
        self.nominal = float(design) if len(e_values) > 1 else params.restitution
        self.config = dataclasses.replace(config, phases=tuple(float(p) for p in phases))
        self.atlas = atlas
        self.params, self.settings = params, settings
        self.design = kernels.StabilizingDesign(params)
        self.chaos_period = kernels.chaos_trajectory(params.stroke, params.chaos_acceleration).period
        self.distinct = tuple(sorted(set(config.pattern)))
        self.slices = _Slices(atlas, list(phases), e_values, parameters, params, settings, self.distinct)
        self.slices.nominal_index = int(np.argmin(np.abs(np.asarray(e_values) - self.nominal)))
        # Label code (-1..10) + 1 -> whether it counts as each of the pattern's orbits (accepts(), as a table).
        self._member = np.stack([accepts(np.arange(-1, 11), o) for o in self.distinct])
        self._assignments = assignments(config.pattern)
        self._assignment_index = np.array([[self.distinct.index(o) for o in a] for a in self._assignments])
        n = len(config.pattern)
        time_noise = config.impact_time_noise
        self.estimators = [RestitutionEstimator(self.nominal, config.restitution_spread, time_noise,
                                                gravity=params.gravity, rest_interval=settings.rest_interval)
                           for _ in range(n)]
        self.ball_states = BallStateEstimator(n, time_noise, gravity=params.gravity,
                                              rest_interval=settings.rest_interval)
        self._estimates = None  # estimates() until the next impact
        # Longest flight under the height limit (apex height_limit above the paddle), and a half second more.
        self.silence = 2.0 * math.sqrt(2.0 * settings.height_limit / params.gravity) + 0.5
        self._tol_t = max(settings.orbit_tolerance, OBSERVED_TOLERANCE_SIGMAS * time_noise / self.design.period)
        self._tol_v = max(settings.orbit_tolerance, OBSERVED_TOLERANCE_SIGMAS * time_noise * 4.0 / self.design.period)
        self.rng = np.random.default_rng([config.seed, 2])
        self.last_impact = [-math.inf] * n
        self.segments = [(0.0, "stabilizing", self.design.from_bottom(0.0))]
        self.commands = []  # (action, time, phase index) that built the segments after the first
        self.status, self.first_chaos, self.chaos_begin, self.deadline = "waiting", None, None, None
        self.decided_until = -math.inf
        self.attempts, self.verifiers, self._command = [], None, None
        self.decisions = 0
        self._plan = None  # the screen's slice weights, see _screen_plan
        self._ball_weights = [None] * n  # each ball's {slice: weight}, kept until its estimate changes
        period = self.design.period
        self._go_chaos(math.ceil(config.chaos_start / period - 1e-9) * period)

    # --- the protocol ----------------------------------------------------------------------------

    @property
    def command(self):
        """The next :class:`Command`."""
        return self._command

    @property
    def n_balls(self):
        return len(self.config.pattern)

    def estimates(self):
        """Each ball's current :class:`atlas.restitution.RestitutionEstimate` (exact when known)."""
        known = self.config.known_restitution
        if self._estimates is None or self._estimates[0] != known:
            self._estimates = (known, [RestitutionEstimate(e, 0.0, 0) for e in known] if known is not None
                               else [est.estimate() for est in self.estimators])
        return list(self._estimates[1])

    def paddle_state(self, t):
        """The commanded paddle's position [m], velocity [m/s] and acceleration [m/s^2] at ``t`` [s]."""
        index = bisect.bisect_right([s[0] for s in self.segments], t) - 1
        return self.segments[max(index, 0)][2].state(t)

    def observe_impact(self, ball, time, position=None):
        """Feed one observed impact: ``ball`` index, ``time`` [s], impact ``position`` [m] where known.

        Returns the next :class:`Command`.  Raises :class:`ObservationError` (state unchanged) for
        an unknown ball, a non-finite value, an impact at or before that ball's previous one, or a
        position farther than :data:`POSITION_TOLERANCE` from the paddle's position then.
        """
        try:
            ball = check_int("ball", ball, 0, self.n_balls - 1)
            time = check_finite("time", time)
            position = None if position is None else check_finite("position", position)
        except BasinAtlasError as error:
            raise ObservationError(f"impact refused: {error} (balls are 0..{self.n_balls - 1})") from None
        if time <= self.last_impact[ball] or time < 0:
            raise ObservationError(f"impact refused: time={time!r} s of ball {ball} is out of time order; its previous "
                                   f"impact was at {self.last_impact[ball]!r} s (impacts of a ball must come in order, "
                                   "at t >= 0)")
        x_paddle, u, a = self.paddle_state(time)
        if position is not None and abs(position - x_paddle) > POSITION_TOLERANCE:
            raise ObservationError(f"impact refused: position={position!r} m of ball {ball} at {time!r} s is off the "
                                   f"paddle, which is at {x_paddle!r} m then (tolerance {POSITION_TOLERANCE} m)")
        self.last_impact[ball] = time
        self.estimators[ball].observe(time, x_paddle, u, a)
        self.ball_states.observe(ball, time, x_paddle, u, a)
        # The screen's slices follow the estimate (only this ball's changed).
        self._plan, self._estimates, self._ball_weights[ball] = None, None, None
        if self.status == "verifying" and time > self.commands[-1][1]:  # impacts after the switch only
            self.verifiers[ball].add(time, x_paddle)
            self._check_verdicts(time)
        return self._command

    def observe_time(self, time):
        """Tell the planner the clock reads ``time`` [s] with no impact since the last one fed.

        After a switch, a ball silent for longer than ``silence`` [s] (longer than any flight under
        the height limit) is resting on the paddle or lost: the try has failed.  Returns the next
        :class:`Command`; raises :class:`ObservationError` (state unchanged) for a non-finite time.
        """
        try:
            time = check_finite("time", time)
        except BasinAtlasError as error:
            raise ObservationError(f"clock refused: {error}") from None
        if self.status == "verifying":
            switched = self.commands[-1][1]
            for verifier in self.verifiers:
                last = verifier.times[-1] if verifier.times else switched
                if verifier.verdict is None and time - last > self.silence:
                    verifier.decide(REST)
            self._check_verdicts(time)
        return self._command

    def candidates(self, until):
        """Switching instants ``(times [s], phase indices)`` of the current chaos run not yet decided, up to ``until``."""
        if self.status != "chaos":
            return np.empty(0), np.empty(0, dtype=np.int64)
        until = min(check_finite("until", until), self.deadline)
        times, index = switch_candidates(self.chaos_begin, self.chaos_period, self.config.phases, until)
        keep = times > self.decided_until
        if not keep.any() and until >= self.deadline:
            self._give_up()  # no instant is left before give_up
        return times[keep], index[keep]

    def decide(self, times, phase_index, x, v):
        """Decide at candidate instants, given the balls' measured states there.

        Args:
            times: (n,) ascending candidate instants [s] from :meth:`candidates` (a scalar for one).
            phase_index: (n,) their phase indices into the planner's phases.
            x, v: (balls, n) measured positions [m] and velocities [m/s] (or (balls,) for one instant).

        Returns:
            The next :class:`Command`: "switch" at the first instant the method accepts, else "chaos"
            (keep going) or, past ``give_up``, "stabilize" (gave up).
        """
        times, phase_index, x, v = self._checked_decision(times, phase_index, x, v)
        if times.size == 0:
            return self._command
        self.decisions += times.size
        found = self._decide(times, phase_index, x, v)
        if found is None:
            self.decided_until = float(times[-1])
            if self.decided_until >= self.deadline - 1e-12:
                self._give_up()
            return self._command
        k, assignment, score = found
        self._switch(float(times[k]), int(phase_index[k]), assignment, score)
        return self._command

    # --- the state machine ---------------------------------------------------------------------

    def _go_chaos(self, t_leave):
        """Leave for chaos at the stabilizing bottom ``t_leave`` [s] (or give up past the deadline)."""
        if self.deadline is not None and t_leave >= self.deadline:
            return self._give_up()
        trajectory, chaos_begin = kernels.chaos_paddle(self.params, t_leave)
        self.segments.append((t_leave, "chaos", trajectory))
        self.commands.append((CHAOS, t_leave, None))
        self.chaos_begin = chaos_begin
        if self.first_chaos is None:
            self.first_chaos = chaos_begin
            self.deadline = chaos_begin + self.config.give_up
        self.status, self.verifiers = "chaos", None
        self.decided_until = chaos_begin
        self._command = Command(CHAOS, t_leave)

    def _switch(self, t, p, assignment, score):
        switch = self.slices.switches[p]
        self.segments.append((t, "stabilizing", switch.paddle.trajectory.shifted(t)))
        self.commands.append((SWITCH, t, p))
        self.attempts.append({"time": t, "phase": self.config.phases[p], "assignment": list(assignment),
                              "predicted_success": score, "observed": None})
        join = t + switch.paddle.join_time
        self.verifiers = [ObservedOrbitTest(o, join, self.design.period, self.settings, self.params.gravity, self._tol_t,
                                    self._tol_v) for o in assignment]
        self.status, self.decided_until = "verifying", t
        self._command = Command(SWITCH, t, self.config.phases[p], tuple(assignment), score)

    def _check_verdicts(self, now):
        verdicts = [vf.ok for vf in self.verifiers]
        if any(ok is False for ok in verdicts):
            self.attempts[-1]["observed"] = [orbit_name(vf.verdict) if vf.verdict is not None else None
                                             for vf in self.verifiers]
            if len(self.attempts) > self.config.retries:
                return self._give_up()
            # Early failure: the first wrong ball ends the try; leave at the next stabilizing bottom.
            first_bottom = self.segments[-1][0] + self.slices.switches[self.commands[-1][2]].paddle.join_time
            period = self.design.period
            self._go_chaos(first_bottom + math.ceil(max(0.0, now - first_bottom) / period - 1e-9) * period)
        elif all(verdicts):
            self.attempts[-1]["observed"] = [orbit_name(vf.verdict) for vf in self.verifiers]
            self.status = "done"
            self._command = Command(STABILIZE, now)

    def _give_up(self):
        self.status, self.verifiers = "gave_up", None
        self._command = Command(STABILIZE, self.deadline if self.deadline is not None else 0.0)

    # --- decisions --------------------------------------------------------------------------------

    def _checked_decision(self, times, phase_index, x, v):
        if isinstance(times, (float, np.floating)) and isinstance(phase_index, (int, np.integer)):
            checked = self._checked_one(float(times), int(phase_index), x, v)
            if checked is not None:
                return checked
        try:
            times = np.atleast_1d(np.asarray(times, dtype=float))
            phase_index = np.atleast_1d(np.asarray(phase_index, dtype=np.int64))
            x, v = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
        except (TypeError, ValueError) as error:
            raise ObservationError(f"decision refused: times, phase_index, x and v must be numbers ({error})") from None
        if x.ndim == 1:
            x, v = x[:, None], v[:, None] if v.ndim == 1 else v
        shape = (self.n_balls, times.size)
        if times.ndim != 1 or phase_index.shape != times.shape or x.shape != shape or v.shape != shape:
            raise ObservationError(f"decision refused: times {times.shape}, phase_index {phase_index.shape}, x {x.shape} "
                                   f"and v {v.shape} must be (n,), (n,), {shape} and {shape}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            raise ObservationError("decision refused: times, x and v must be finite")
        if self.status != "chaos":
            raise ObservationError(f"decision refused: the planner is {self.status!r}, not in chaos; ask for "
                                   "candidates only while its command is 'chaos'")
        if times.size and (times[0] <= self.decided_until or np.any(np.diff(times) <= 0)):
            raise ObservationError(f"decision refused: times must be ascending and after {self.decided_until!r} s "
                                   "(the last instant decided)")
        if np.any((phase_index < 0) | (phase_index >= len(self.config.phases))):
            raise ObservationError(f"decision refused: phase_index must index the planner's {len(self.config.phases)} phases")
        return times, phase_index, x, v

    def _checked_one(self, t, p, x, v):
        """The common case of one candidate (a control loop's call), checked without numpy's per-call
        overhead; None where it is not plainly valid (the general check then names the fault)."""
        n = len(self.config.pattern)
        try:
            x, v = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            return None
        if (x.shape != (n,) or v.shape != (n,) or self.status != "chaos" or not math.isfinite(t)
                or t <= self.decided_until or not 0 <= p < len(self.config.phases)
                or not (np.isfinite(x).all() and np.isfinite(v).all())):
            return None
        return np.array([t]), np.array([p], dtype=np.int64), x[:, None], v[:, None]

    def _decide(self, times, phase_index, x, v):
        """``(candidate index, assignment, score)`` of the first accepted candidate, or None."""
        method = self.config.method
        if method == "predicted":
            return self._predicted(times, phase_index, *self.state_estimates(times, x, v, covariance=False,
                                                                             accumulate=True))
        if method == "direct":
            mean, _, _ = self.state_estimates(times, x, v, covariance=False, accumulate=True)
            x, v, e = mean[..., 0], mean[..., 1], mean[..., 2]
            member = {o: np.zeros(x.shape, dtype=bool) for o in self.distinct}
            for p, switch in enumerate(self.slices.switches):
                cols = np.flatnonzero(phase_index == p)
                if cols.size:
                    labels, _ = switch.outcome(x[:, cols], v[:, cols], restitution=e[:, cols])
                    for o, table in zip(self.distinct, self._member):
                        member[o][:, cols] = table[labels + 1]
        else:
            member = acceptance(method, self.distinct, self.slices.legacy(), self.slices.switches, x, v, phase_index,
                                options=self.config.options)
        index, assignment = find_assignment(member, self.config.pattern)
        return None if index is None else (index, assignment, math.nan)

    def threshold(self, t):
        """The predicted-success threshold at time ``t`` [s]: linear from start to end over ``give_up``."""
        start, end = self.config.threshold
        elapsed = 0.0 if self.first_chaos is None else max(0.0, t - self.first_chaos)
        return start + (end - start) * min(1.0, elapsed / self.config.give_up)

    def _screen_plan(self):
        """Per consulted slice ``(s, balls, weights)`` (weight NaN: the least over the spanned slices),
        and which balls take the least; kept until an estimate changes (:meth:`observe_impact`)."""
        if self._plan is not None:
            return self._plan
        e_values = self.slices.e_values
        weights = self._ball_weights  # per ball: {slice: weight} (weight NaN: take the least)
        for b, est in enumerate(self.estimates()):
            if weights[b] is not None:
                continue
            span = np.flatnonzero(np.abs(e_values - est.mean) <= SLICE_SPAN_SIGMAS * est.std + 1e-12)
            if span.size > 2:
                weights[b] = dict.fromkeys(span.tolist(), math.nan)
                continue
            hi = int(np.searchsorted(e_values, est.mean))
            if hi == 0 or hi == e_values.size:
                weights[b] = {min(hi, e_values.size - 1): 1.0}
                continue
            w = (est.mean - e_values[hi - 1]) / (e_values[hi] - e_values[hi - 1])
            weights[b] = {hi - 1: 1.0 - w, hi: w}
        plan = []
        for s in sorted(set().union(*weights)):
            balls = [b for b in range(self.n_balls) if s in weights[b]]
            stack, (x0, dx, v0, dv) = self.slices.margins(s)
            plan.append((stack, float(x0), float(dx), float(v0), float(dv), np.array(balls, dtype=np.int64),
                         np.array([weights[b][s] for b in balls])))
        agree = np.array([any(math.isnan(w) for w in weights[b].values()) for b in range(self.n_balls)])
        self._plan = (plan, agree, bool(agree.any()))
        return self._plan

    def screen(self, times, phase_index, x, v):
        """(balls, orbits, n) screen scores from the restitution slices each ball's estimate spans.

        Where the estimate's mean +- 2 sd spans more than the two slices around the mean (a fresh
        estimate), the score is the least over the spanned slices (they must agree); otherwise it
        is the linear interpolation in e between the two slices around the mean (they are weighed).
        Compiled (:func:`kernels.screen.accumulate_screen`): one candidate per call stays in the
        real-time budget.
        """
        plan, agree, any_agree = self._screen_plan()
        phase_index = np.ascontiguousarray(phase_index, dtype=np.int64)
        x, v = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(v, dtype=float)
        shape = (self.n_balls, len(self.distinct), phase_index.size)
        scores, least = np.zeros(shape), np.full(shape, np.inf)
        caps = self.slices.flat_caps
        for stack, x0, dx, v0, dv, balls, weights in plan:
            accumulate_screen(stack, x0, dx, v0, dv, caps, phase_index, x, v, balls, weights, scores, least)
        if any_agree:
            scores[agree] = least[agree]
        return scores

    def screen_passes(self, times, phase_index, x, v):
        """(n,) bool: the candidates whose best assignment has every ball's screen score >= :data:`SCREEN_LEVEL`."""
        scores = self.screen(times, phase_index, x, v)  # (balls, orbits, n)
        best = np.empty(scores.shape[2])
        best_assignment_scores(scores, self._assignment_index, best)
        return best >= SCREEN_LEVEL

    def state_estimates(self, times, x, v, *, covariance=True, accumulate=False):
        """Each ball's state (x [m], v [m/s], e) at ``times`` (n,) given its measured ``x``, ``v`` (balls, n).

        With ``fuse_impacts`` (default) the state follows from the ball's last observed flight
        (:mod:`atlas.ball_state`) fused with the measurement; otherwise, and where the flight does
        not apply, it is the measurement (variance ``measurement_noise``^2) and e's estimate.

        With ``average_measurements`` (default) the measurement is every one of the ball's current
        flight up to the instant: those the planner's decisions saw, and ``times``' own
        (``accumulate`` True keeps ``times``' measurements for later instants, as :meth:`decide` does).

        Returns:
            ``(mean (balls, n, 3), covariance (balls, n, 3, 3), used (balls, n) bool)``; with
            ``covariance=False`` the covariance's lower Cholesky factor (balls, n, 6) instead.
        """
        times = np.ascontiguousarray(times, dtype=float)
        x, v = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(v, dtype=float)
        mean, chol, used = self.ball_states.fused(self.segments, self.estimates(), times, x, v,
                                                  self.config.measurement_noise**2,
                                                  use_impacts=self.config.fuse_impacts, accumulate=accumulate,
                                                  average=self.config.average_measurements)
        return (mean, cholesky_covariance(chol) if covariance else chol, used)

    def _predicted(self, times, phase_index, mean, chol, used):
        balls = np.arange(self.n_balls)[None, :]
        x, v = np.ascontiguousarray(mean[..., 0]), np.ascontiguousarray(mean[..., 1])
        for k in np.flatnonzero(self.screen_passes(times, phase_index, x, v)):
            # The estimated state itself, simulated with the estimated e, must realise the pattern first.
            labels, _ = self.slices.switches[int(phase_index[k])].outcome(x[:, k], v[:, k], restitution=mean[:, k, 2])
            if not self._member[self._assignment_index, labels[balls] + 1].all(axis=1).any():
                continue
            chances = self.success_chances(int(phase_index[k]), x[:, k], v[:, k], mean[:, k, 2], chol[:, k])
            joint = np.prod(chances[balls, self._assignment_index], axis=1)  # (assignments,)
            best = int(np.argmax(joint))
            if joint[best] >= self.threshold(float(times[k])):
                return int(k), self._assignments[best], float(joint[best])
        return None

    def success_chances(self, p, x, v, e=None, chol=None):
        """(balls, orbits): each ball's simulated chance of each of the pattern's orbits if switched now.

        ``samples`` draws per ball of its true state and e are simulated through the switch at phase
        ``p``: Gaussian around ``x``, ``v`` [m, m/s] and ``e`` (balls,) with the covariance whose lower
        Cholesky factor is ``chol`` (balls, 6) (:meth:`state_estimates`); without them, the measured
        state with the measurement noise and e's estimate with its sd.
        """
        n, k = self.n_balls, self.config.samples
        if chol is None:
            noise = self.config.measurement_noise
            estimates = self.estimates()
            e = np.array([est.mean for est in estimates])
            chol = np.zeros((n, 6))
            chol[:, 0] = chol[:, 2] = noise
            chol[:, 5] = [est.std for est in estimates]
        z = self.rng.standard_normal((3, n, k))
        c = np.asarray(chol)[:, :, None]
        xs = x[:, None] + c[:, 0] * z[0]
        vs = v[:, None] + c[:, 1] * z[0] + c[:, 2] * z[1]
        es = np.clip(np.asarray(e)[:, None] + c[:, 3] * z[0] + c[:, 4] * z[1] + c[:, 5] * z[2], 1e-6, 1 - 1e-6)
        labels, _ = self.slices.switches[p].outcome(xs, vs, restitution=es)
        return self._member[:, labels + 1].mean(axis=2).T

    # --- saved state ------------------------------------------------------------------------------

    def state(self):
        """The planner's whole state as JSON-ready values; :meth:`restore` rebuilds it against the same atlas."""
        config = dataclasses.asdict(self.config) | {"options": None if self.config.options is None else
                                                    dataclasses.asdict(self.config.options)}
        return {
            "config": config,
            "commands": [list(c) for c in self.commands],
            "status": self.status, "first_chaos": self.first_chaos, "chaos_begin": self.chaos_begin,
            "deadline": self.deadline, "decided_until": self.decided_until, "decisions": self.decisions,
            "attempts": self.attempts, "last_impact": self.last_impact,
            "estimators": [est.state() for est in self.estimators],
            "ball_states": self.ball_states.state(),
            "verifiers": None if self.verifiers is None else [vf.state() for vf in self.verifiers],
            "command": dataclasses.asdict(self._command),
            "rng": self.rng.bit_generator.state,
        }

    @classmethod
    def restore(cls, atlas, state):
        """A planner in the state saved by :meth:`state` (JSON round trip allowed), against ``atlas``."""
        try:
            config = dict(state["config"])
            options = config.pop("options")
            config = _Config(**{**config, "pattern": tuple(config["pattern"]), "threshold": tuple(config["threshold"]),
                                "known_restitution": None if config["known_restitution"] is None
                                else tuple(config["known_restitution"]),
                                "options": query_options(None if options is None else options)})
            planner = cls.__new__(cls)
            planner._setup(atlas, config, list(config.phases))
            planner.segments, planner.commands = planner.segments[:1], []
            for action, t, p in state["commands"]:
                if action == CHAOS:
                    planner.segments.append((t, "chaos", kernels.chaos_paddle(planner.params, t)[0]))
                else:
                    planner.segments.append((t, "stabilizing", planner.slices.switches[p].paddle.trajectory.shifted(t)))
                planner.commands.append((action, t, p))
            for name in ("status", "first_chaos", "chaos_begin", "deadline", "decided_until", "decisions"):
                setattr(planner, name, state[name])
            planner.attempts = [dict(a) for a in state["attempts"]]
            planner.last_impact = [float(t) for t in state["last_impact"]]
            for est, saved in zip(planner.estimators, state["estimators"], strict=True):
                est.restore(saved)
            planner.ball_states.restore(state["ball_states"])
            planner._plan = None
            planner._ball_weights = [None] * planner.n_balls
            planner.verifiers = None
            if state["verifiers"] is not None:
                last = planner.attempts[-1]
                join = planner.commands[-1][1] + planner.slices.switches[planner.commands[-1][2]].paddle.join_time
                planner.verifiers = []
                for orbit, saved in zip(last["assignment"], state["verifiers"], strict=True):
                    verifier = ObservedOrbitTest(orbit, join, planner.design.period, planner.settings, planner.params.gravity,
                                         planner._tol_t, planner._tol_v)
                    verifier.restore(saved)
                    planner.verifiers.append(verifier)
            command = dict(state["command"])
            command["assignment"] = None if command["assignment"] is None else tuple(command["assignment"])
            planner._command = Command(**command)
            planner.rng.bit_generator.state = state["rng"]
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise BasinAtlasError(f"state is not a saved OnlinePlanner state ({error!r})") from None
        return planner

