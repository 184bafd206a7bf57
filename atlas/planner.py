"""The multi-ball pattern planner as a simulation (thesis 3.3-3.4): the truth side of a planned run.

One module over 500 lines: the simulation's steps (feed impacts, ask, measure, execute, verify) share
its private records and its ``_Run``.

Up to four balls (the cloverleaf paddle: balls do not interact) start in P11, each with its own
seeded restitution and a tiny seeded perturbation of the P11 state (symmetry breaking).  The robot's
side is an :class:`atlas.online.OnlinePlanner`, driven as a control loop drives it: every simulated
impact is fed (with impact-time noise), the candidate switching instants of the chaos run are
measured (true state plus measurement noise) and decided, and its commands (leave for chaos at a
stabilizing bottom, switch at an instant) are executed on the truth.  Every switch is verified by
simulating each ball's *true* state with its *true* restitution for up to ``VERIFY_MAX_IMPACTS`` (1000)
impacts, so a slowly converging P21 ball is judged by where it goes; the planner itself sees only its
observations, estimates each ball's restitution from them, detects a failed try from the impacts
and retries ("trial and error", 3.4.1) until ``give_up`` seconds of chaos have passed.
"""

import collections
import dataclasses
import logging
import math

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.params import check_int, check_range
from .model import require_switching
from .online import (
    CHAOS,
    DEFAULT_MEASUREMENT_NOISE,
    DEFAULT_METHOD,
    DEFAULT_SAMPLES,
    DEFAULT_THRESHOLD,
    PLANNER_METHODS,
    SWITCH,
    VERIFY_MAX_IMPACTS,
    OnlinePlanner,
    checked_flag,
    checked_standard_deviation,
)
from .options import query_options
from .pattern_names import MAX_BALLS, PATTERN_ORBITS, assignments, find_assignment, orbit_name, parse_pattern
from .restitution import DEFAULT_IMPACT_TIME_NOISE, RESTITUTION_SPREAD_RANGE, checked_impact_time_noise
from .truth import SegmentTruth

__all__ = ["Attempt", "BallOutcome", "MAX_BALLS", "PATTERN_ORBITS", "PlanResult", "assignments", "find_assignment",
           "initial_balls", "orbit_name", "parse_pattern", "plan", "replay"]

logger = logging.getLogger(__name__)

#: Standard deviation of the start-state perturbation [m] around the P11 fixed point.
START_PERTURBATION = 1e-6
DEFAULT_RESTITUTION_NOISE = 0.005
#: Largest ``chaos_start`` and ``give_up`` [s]: an hour of simulated juggling (about 12,600
#: stabilizing periods) keeps a plan's run time and its candidate arrays bounded (seconds, MBs).
MAX_PLAN_TIME = 3600.0
#: Most candidate instants simulated and decided per batch; a batch also ends at the next observed impact, so
#: every instant is decided with the impacts observed before it.
BATCH = 64


@dataclasses.dataclass(frozen=True)
class BallOutcome:
    """One ball at the final switch: true and measured state [m, m/s], predicted and verified orbit."""

    ball: int
    restitution: float
    switch_position: float
    switch_velocity: float
    measured_position: float
    measured_velocity: float
    predicted: str
    verified: str
    estimated_restitution: float = math.nan
    restitution_std: float = math.nan


@dataclasses.dataclass(frozen=True)
class Attempt:
    """One switch: time [s], phase, predicted and verified (true) orbits per ball, success; the planner's
    ``predicted_success`` (NaN for methods without a score) and the orbits it ``observed`` from the
    impacts (None where undecided; an early failure shows here before the slowest ball's outcome)."""

    switch_time: float
    phase: float
    predicted: tuple
    verified: tuple
    success: bool
    predicted_success: float = math.nan
    observed: tuple | None = None


@dataclasses.dataclass
class PlanResult:
    """The outcome of :func:`plan`.

    ``switch_time`` is the final switch [s from the start of the run]; ``time_to_pattern`` is
    that minus the first chaos start (the thesis's switching time t_s).  ``segments`` are the
    paddle pieces of the run, ``(start time [s], kind, Trajectory)``, for replay and figures.
    """

    pattern: tuple
    method: str
    seed: int
    success: bool
    switch_time: float
    time_to_pattern: float
    chaos_start: float
    retries: int
    attempts: list
    balls: list
    give_up: float
    segments: list = dataclasses.field(repr=False)
    initial_state: tuple = dataclasses.field(repr=False)
    params: object = dataclasses.field(repr=False)
    settings: object = dataclasses.field(repr=False)
    #: Candidate instants the planner decided on, and the final planner state (``OnlinePlanner.state()``).
    decisions: int = 0
    planner_state: dict = dataclasses.field(default=None, repr=False)

    @property
    def switch_times(self):
        return [a.switch_time for a in self.attempts]

    def to_dict(self):
        """Every field (but the replay data) as JSON-ready types, states in SI units."""
        return {
            "pattern": list(self.pattern),
            "method": self.method,
            "seed": self.seed,
            "success": self.success,
            "switch_time_s": _finite_or_none(self.switch_time),
            "time_to_pattern_s": _finite_or_none(self.time_to_pattern),
            "chaos_start_s": self.chaos_start,
            "retries": self.retries,
            "give_up_s": self.give_up,
            "switch_times_s": self.switch_times,
            "decisions": self.decisions,
            "attempts": [dataclasses.asdict(a) | {"predicted": list(a.predicted), "verified": list(a.verified),
                                                  "predicted_success": _finite_or_none(a.predicted_success),
                                                  "observed": None if a.observed is None else list(a.observed)}
                         for a in self.attempts],
            "balls": [
                {
                    "ball": b.ball,
                    "restitution": b.restitution,
                    "switch_state": {"x_m": b.switch_position, "v_m_per_s": b.switch_velocity},
                    "measured_state": {"x_m": b.measured_position, "v_m_per_s": b.measured_velocity},
                    "predicted_orbit": b.predicted,
                    "verified_orbit": b.verified,
                    "estimated_restitution": _finite_or_none(b.estimated_restitution),
                    "restitution_std": _finite_or_none(b.restitution_std),
                }
                for b in self.balls
            ],
        }


def _finite_or_none(value):
    return float(value) if math.isfinite(value) else None


def initial_balls(design, n_balls, seed, *, restitution_noise, start_perturbation, nominal=None):
    """Seeded start of ``n_balls`` balls: states at t = 0 (a stabilizing bottom) near the P11 orbit, and restitutions.

    Each ball's position is the nominal P11 one plus ``start_perturbation`` [m] times a standard
    normal draw, and its restitution ``nominal`` (default: the model's) plus ``restitution_noise`` times one.

    Returns:
        ``(x [m], v [m/s], restitution)`` arrays of length ``n_balls``.
    """
    rng = np.random.default_rng(seed)
    params = design.params
    restitution = (params.restitution if nominal is None else nominal) + restitution_noise * rng.standard_normal(n_balls)
    if np.any((restitution <= 0) | (restitution >= 1)):
        raise BasinAtlasError(f"restitution_noise={restitution_noise!r} drew restitutions {restitution} outside (0, 1)")
    g = params.gravity
    to_impact = design.period - design.bottom_time  # the nominal impact (x = 0) follows the bottom
    v_impact = -g * design.period / 2
    x = -v_impact * to_impact - 0.5 * g * to_impact**2
    v = v_impact + g * to_impact
    return x + start_perturbation * rng.standard_normal(n_balls), np.full(n_balls, v), restitution


def plan(
    atlas,
    pattern,
    *,
    method=DEFAULT_METHOD,
    seed=0,
    balls=None,
    restitution_noise=DEFAULT_RESTITUTION_NOISE,
    measurement_noise=DEFAULT_MEASUREMENT_NOISE,
    start_perturbation=START_PERTURBATION,
    chaos_start=3.0,
    give_up=300.0,
    retries=20,
    options=None,
    phases=None,
    impact_time_noise=DEFAULT_IMPACT_TIME_NOISE,
    threshold=DEFAULT_THRESHOLD,
    samples=DEFAULT_SAMPLES,
    ideal=False,
    fuse_impacts=True,
    average_measurements=True,
    **parameters,
):
    """Simulate a juggling pattern planned online: the robot's side is an :class:`atlas.online.OnlinePlanner`.

    The simulation holds the truth (each ball's state and own restitution) and drives the planner
    as a control loop would: it feeds every ball's impacts (times with ``impact_time_noise``), asks
    for the candidate instants, gives the balls' measured states there (true plus
    ``measurement_noise``) and executes the planner's commands.  Every switch is verified by
    simulating each ball's true state with its true restitution (up to 1000 impacts); the run succeeds when the
    planner holds the pattern and the last switch verified.

    Args:
        atlas: an opened :class:`atlas.Atlas` (the built-in spec "planner" sweeps the ball's e and 64 phases).
        pattern: orbit names (multiset), e.g. ``"P11,P12A,P12B,P13"``; one per ball.
        method: "predicted" (default: predicted success, :mod:`atlas.online`), "direct" (simulate the
            measured state with the estimated e), or an atlas classifier "nna", "waa", "ca", "ra",
            "margin", "thesis" (first accepted candidate, as the thesis).
        seed: seeds the start perturbations, the restitutions, the measurement and time noise and the score's draws.
        balls: number of balls; must equal ``len(pattern)`` (default).
        restitution_noise: standard deviation of each ball's restitution around the nominal e (also the
            estimates' prior spread).
        measurement_noise: standard deviation [m and m/s] of the noise on the states the planner sees.
        start_perturbation: standard deviation [m] of each ball's start position around P11.
        chaos_start: the paddle leaves for chaos at the first stabilizing bottom at or after it [s].
        give_up: total chaos time [s] after which the planner stops trying.
        retries: how many failed switches are retried (trial and error).
        options: the classifier options, a :class:`atlas.query.QueryOptions` (None: the defaults).
        phases: candidate switching phases (default: every phase in the atlas).
        impact_time_noise: standard deviation [s] of the observed impact times (> 0).
        threshold, samples: the "predicted" method's threshold (start, end) and draws per ball.
        ideal: the ideal planner: "direct" on the true states with the true restitutions (no noise), so
            it switches at the first instant whose true outcome matches.
        fuse_impacts: the planner estimates each ball's state from its observed impact times and fuses
            it with the measured state (:mod:`atlas.ball_state`); False: the measured state alone.
        average_measurements: the fused state uses every measurement of the ball's current flight
            (the simulated noise is independent between instants); False: the instant's alone.
        **parameters: exact parameter coordinates selecting the atlas slice when swept.

    Returns:
        :class:`PlanResult`.
    """
    # Checked in this order (the first bad argument is the one reported), all before any simulation;
    # the phases and the slice parameters are checked against the atlas by the planner.
    require_switching(atlas)  # an [excitation] atlas (MODEL.md 10) has nothing to switch
    request = _Request(
        pattern=_checked_pattern(pattern, balls),
        method=_checked_method(method),
        restitution_noise=check_range("restitution_noise", restitution_noise, 0.0, RESTITUTION_SPREAD_RANGE[1],
                                      low_open=False, high_open=False,
                                      hint="; it is the standard deviation of each ball's e, which lies in (0, 1)"),
        measurement_noise=checked_standard_deviation("measurement_noise", measurement_noise),
        start_perturbation=checked_standard_deviation("start_perturbation", start_perturbation),
        chaos_start=check_range("chaos_start", chaos_start, 0.0, MAX_PLAN_TIME, low_open=False, high_open=False),
        give_up=check_range("give_up", give_up, 0.0, MAX_PLAN_TIME, high_open=False),
        retries=check_int("retries", retries, 0),
        seed=check_int("seed", seed, 0),
        options=query_options(options),
        impact_time_noise=checked_impact_time_noise("impact_time_noise", impact_time_noise),
        ideal=checked_flag("ideal", ideal),
        fuse_impacts=checked_flag("fuse_impacts", fuse_impacts),
        average_measurements=checked_flag("average_measurements", average_measurements),
    )
    planner = OnlinePlanner(
        atlas, request.pattern, method="direct" if request.ideal else request.method, phases=phases,
        measurement_noise=0.0 if request.ideal else request.measurement_noise,
        restitution_spread=max(request.restitution_noise, 1e-6), impact_time_noise=request.impact_time_noise,
        chaos_start=request.chaos_start, give_up=request.give_up, retries=request.retries, threshold=threshold,
        samples=samples, seed=request.seed, options=request.options, fuse_impacts=request.fuse_impacts,
        average_measurements=request.average_measurements, **parameters,
    )  # fmt: skip
    run = _Run(planner, request)
    if request.ideal:  # the ideal planner knows every ball's true e
        planner.config = dataclasses.replace(planner.config, known_restitution=tuple(float(e) for e in run.restitution))
    return _result(request, run, run.drive())


def _checked_method(method):
    name = method.lower() if isinstance(method, str) else None  # an array would make `in` ambiguous
    if name not in PLANNER_METHODS:
        raise BasinAtlasError(f"method={method!r} is not a known method; valid methods are {list(PLANNER_METHODS)}")
    return name


@dataclasses.dataclass(frozen=True)
class _Request:
    """The checked arguments of :func:`plan`; the noises are standard deviations, kept as given."""

    pattern: tuple
    method: str
    restitution_noise: float
    measurement_noise: float
    start_perturbation: float
    chaos_start: float
    give_up: float
    retries: int
    seed: int
    options: object
    impact_time_noise: float
    ideal: bool
    fuse_impacts: bool
    average_measurements: bool


def _checked_pattern(pattern, balls):
    """The pattern as a tuple of orbit names, checked against ``balls`` (one orbit per ball)."""
    pattern = parse_pattern(pattern)
    n_balls = len(pattern) if balls is None else check_int("balls", balls, 1, MAX_BALLS)
    if n_balls != len(pattern):
        raise BasinAtlasError(f"balls={balls!r} must equal the pattern's length {len(pattern)} (one orbit per ball)")
    return pattern


@dataclasses.dataclass(frozen=True)
class _Switch:
    """A switch the planner made: its time [s], phase index, assignment, predicted success, every ball's
    true and measured state there [m, m/s], and the verified (true) label codes."""

    time: float
    phase_index: int
    assignment: tuple
    predicted_success: float
    true_x: np.ndarray
    true_v: np.ndarray
    seen_x: np.ndarray
    seen_v: np.ndarray
    verified: tuple


class _Run:
    """The truth of a planned run: the balls, their restitutions, and the noise generators.

    The balls follow the paddle segments the planner commands (``planner.segments``), restarted at
    each segment start as :func:`replay` does.  The balls start at t = 0 (a stabilizing bottom)
    from :func:`initial_balls`; the measurement noise has the generator ``[seed, 1]``, the impact
    times' noise ``[seed, 3]``.
    """

    def __init__(self, planner, request):
        self.planner, self.request = planner, request
        self.params, self.settings = planner.params, planner.settings
        design = planner.design
        x0, v0, self.restitution = initial_balls(
            design, len(request.pattern), request.seed, restitution_noise=request.restitution_noise,
            start_perturbation=request.start_perturbation, nominal=planner.nominal,
        )  # fmt: skip
        self.initial_state = (x0, v0, self.restitution)
        self.noise_rng = np.random.default_rng([request.seed, 1])
        self.time_rng = np.random.default_rng([request.seed, 3])
        self.segment = 0  # index into planner.segments the balls follow
        self.impacts = self._impacts(0.0, x0, v0)
        self.switches = []

    @property
    def paddle(self):
        return self.planner.segments[self.segment][2]

    def sample(self, times):
        """The balls' true states [m, m/s] at ascending ``times`` [s] on the current segment."""
        return self.truth.states(times)

    def measure(self, x, v):
        """The states the planner sees: the true ones plus the measurement noise (none for the ideal planner)."""
        noise = 0.0 if self.request.ideal else self.request.measurement_noise
        return (x + noise * self.noise_rng.standard_normal(x.shape),
                v + noise * self.noise_rng.standard_normal(v.shape))

    def _impacts(self, t, x, v):
        """The balls' truth on the current segment from their states (x, v) at ``t`` (``self.truth``), and
        their observed impacts: a merged, time-ordered list of (time [s], ball), the times with the
        impact-time noise (kept in order per ball)."""
        start, kind, trajectory = self.planner.segments[self.segment]
        chaos = kind == "chaos"
        horizon = (self.planner.deadline if self.planner.deadline is not None else t + self.request.give_up)
        # Impacts per ball: chaos makes a few per second, plus chatter at its rests; a verification lasts at
        # most VERIFY_MAX_IMPACTS impacts of its slowest ball, during which a P21 ball makes up to 6 per P13 one.
        budget = (int(100 * max(0.0, horizon - t)) + 200 if chaos
                  else 6 * (VERIFY_MAX_IMPACTS + 5) if self.segment > 0
                  else int(self.request.chaos_start / self.planner.design.period) + 10)
        self.truth = SegmentTruth(trajectory, t, x, v, self.restitution, gravity=self.params.gravity,
                                  rest_interval=self.settings.rest_interval, release_at_rest=chaos,
                                  max_impacts=min(budget, 2**22))
        merged = []
        for b, seq in enumerate(self.truth.sequences):
            seen = seq.times + self.request.impact_time_noise * self.time_rng.standard_normal(seq.times.size)
            seen = np.maximum.accumulate(np.maximum(seen, t + 1e-9))
            seen = seen[np.concatenate([[True], np.diff(seen) > 0])] if seen.size else seen
            merged += [(float(s), b) for s in seen]
        merged.sort()
        return collections.deque(merged)

    def feed(self, until, *, while_verifying=False):
        """Feed the planner every observed impact before ``until`` [s] on the current segment (with
        ``while_verifying``, only until the planner's verdict: success, or an early failure)."""
        impacts = self.impacts
        while impacts and impacts[0][0] < until:
            if while_verifying:
                # The clock runs between impacts, as a control loop's does: a ball silent for longer than
                # any flight (resting) fails the try while the others still bounce.
                self.planner.observe_time(impacts[0][0])
                if self.planner.status != "verifying":
                    return
            t, b = impacts.popleft()
            self.planner.observe_impact(b, t)
            if while_verifying and self.planner.status != "verifying":
                return

    def restart(self):
        """Restart the balls on the planner's newest segment, at its start."""
        self.segment = len(self.planner.segments) - 1
        t = self.planner.segments[self.segment][0]
        x, v = self.truth.states(np.array([t]))  # the previous segment's truth
        self.impacts = self._impacts(t, x[:, 0], v[:, 0])
        return x[:, 0], v[:, 0]

    def drive(self):
        """Run the control loop until the planner holds the pattern or gives up; the switches made."""
        planner = self.planner
        while planner.status in ("chaos", "verifying"):
            if planner.status == "chaos":
                if self.segment != len(planner.segments) - 1:
                    self.feed(planner.segments[-1][0])  # impacts before the paddle leaves for chaos
                    self.restart()
                self._chaos()
            else:
                self._verify()
        return self.switches

    def _chaos(self):
        planner = self.planner
        while planner.status == "chaos":
            times, phase_index = planner.candidates(planner.decided_until + BATCH * planner.chaos_period
                                                    / len(planner.config.phases))
            if times.size == 0:
                return
            self.feed(times[0])
            if self.impacts:
                # Decide only the instants before the next impact: each is decided with every impact
                # observed before it, as a control loop decides (the impact-time state estimate needs it).
                keep = max(1, int(np.searchsorted(times, self.impacts[0][0])))
                times, phase_index = times[:keep], phase_index[:keep]
            true_x, true_v = self.sample(times)
            seen_x, seen_v = self.measure(true_x, true_v)
            command = planner.decide(times, phase_index, seen_x, seen_v)
            if command.action == SWITCH:
                k = int(np.flatnonzero(times == command.time)[0])
                self.feed(command.time)
                switch = planner.slices.switches[int(phase_index[k])]
                verified, _ = switch.outcome(true_x[:, k], true_v[:, k], restitution=self.restitution)
                self.switches.append(_Switch(command.time, int(phase_index[k]), command.assignment,
                                             command.predicted_success, true_x[:, k], true_v[:, k], seen_x[:, k],
                                             seen_v[:, k], tuple(orbit_name(c) for c in verified)))  # fmt: skip
                logger.info("plan %s: switch at %.2f s -> %s", ",".join(planner.config.pattern), command.time,
                            self.switches[-1].verified)  # fmt: skip
                self.restart()
                return
            if command.action != CHAOS:
                return

    def _verify(self):
        planner = self.planner
        self.feed(math.inf, while_verifying=True)
        if planner.status == "verifying":
            # No impact comes any more (a ball rests): the clock runs on, and the planner sees the silence.
            planner.observe_time(max(planner.last_impact) + planner.silence + 1e-6)
        if planner.status == "verifying":
            # Every impact fed and still undecided (cannot happen past VERIFY_MAX_IMPACTS + 1 impacts per ball).
            logger.warning("plan %s: verification ran out of impacts", ",".join(planner.config.pattern))
            planner.attempts[-1]["observed"] = [None] * planner.n_balls
            planner.status = "gave_up"


def _result(request, run, switches):
    """The :class:`PlanResult` of a finished run: a success only if the planner holds the pattern and
    the last switch verified."""
    planner = run.planner
    wanted = collections.Counter(request.pattern)
    attempts = []
    for switch, record in zip(switches, planner.attempts, strict=True):
        observed = record["observed"]
        attempts.append(Attempt(float(switch.time), planner.config.phases[switch.phase_index], tuple(switch.assignment),
                                switch.verified, collections.Counter(switch.verified) == wanted,
                                float(switch.predicted_success),
                                None if observed is None else tuple(observed)))  # fmt: skip
    success = bool(attempts and attempts[-1].success and planner.status == "done")
    switch_time = attempts[-1].switch_time if success else math.nan
    estimates = planner.estimates()
    outcomes = []
    if switches:
        last = switches[-1]
        outcomes = [
            BallOutcome(b, float(run.restitution[b]), float(last.true_x[b]), float(last.true_v[b]),
                        float(last.seen_x[b]), float(last.seen_v[b]), last.assignment[b], last.verified[b],
                        float(estimates[b].mean), float(estimates[b].std))  # fmt: skip
            for b in range(len(request.pattern))
        ]
    first_chaos = planner.first_chaos
    return PlanResult(
        pattern=request.pattern,
        method="ideal" if request.ideal else request.method,
        seed=int(request.seed),
        success=success,
        switch_time=switch_time,
        time_to_pattern=switch_time - first_chaos if success else math.nan,
        chaos_start=first_chaos,
        retries=max(0, len(attempts) - 1),
        attempts=attempts,
        balls=outcomes,
        give_up=request.give_up,
        segments=list(planner.segments),
        initial_state=run.initial_state,
        params=planner.params,
        settings=planner.settings,
        decisions=planner.decisions,
        planner_state=planner.state(),
    )


def replay(result, times):
    """Ball heights and paddle positions [m] at ascending ``times`` [s] of a planned run (for figures).

    Re-simulates the run from its initial state through its segments, restarting the balls at each
    segment boundary exactly as :func:`plan` did, so the replay is the planned run itself.
    """
    x0, v0, restitution = result.initial_state
    times = np.asarray(times, dtype=float)
    heights = np.full((len(x0), times.size), np.nan)
    paddle = np.full(times.size, np.nan)
    if times.size == 0:
        return heights, paddle
    last_time = float(times.max())
    x, v = np.asarray(x0, dtype=float), np.asarray(v0, dtype=float)
    bounds = [s[0] for s in result.segments[1:]] + [math.inf]
    for (start, kind, trajectory), end in zip(result.segments, bounds):
        if start > last_time:
            break
        span = min(end, last_time) - start
        # The truth of the segment as plan() simulated it (its impact budget only truncates, never changes it).
        truth = SegmentTruth(trajectory, start, x, v, restitution, gravity=result.params.gravity,
                             rest_interval=result.settings.rest_interval, release_at_rest=kind == "chaos",
                             max_impacts=int(100 * span) + 6 * (VERIFY_MAX_IMPACTS + 5))
        inside = np.flatnonzero((times >= start) & (times < end))
        if inside.size:
            order = inside[np.argsort(times[inside], kind="stable")]
            heights[:, order] = truth.states(times[order])[0]
            paddle[order] = trajectory.position(times[order])
        if math.isfinite(end) and end <= last_time:
            state = truth.states(np.array([end]))
            x, v = state[0][:, 0], state[1][:, 0]
    return heights, paddle
