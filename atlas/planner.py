"""The multi-ball pattern planner (thesis 3.3-3.4): chaos excitation, atlas look-up, switch, verify, retry.

One module over 500 lines: the steps of :func:`plan` share its private records and its ``_Run``.

Up to four balls (the cloverleaf paddle: balls do not interact) start in P11.  At ``chaos_start``
the paddle leaves the stabilizing trajectory at a bottom point for the chaos stroke (MODEL.md
2.3).  At every candidate switching instant (the chaos phase equals a phase the atlas holds) the
planner classifies every ball's *measured* state and looks for an assignment of balls to the
wanted multiset of orbits; which ball takes which orbit does not matter (thesis 3.4.1).  When one
exists it switches (transfer, then stabilizing), and verifies by simulating every ball's *true*
state with the ball's own restitution.  On failure it waits until the failure shows (the slowest
ball's deciding impact), leaves for chaos again at the next stabilizing bottom and retries
("trial and error", 3.4.1), until ``give_up`` seconds of chaos have passed.

Symmetry breaking needs the balls to differ: each ball has its own seeded restitution
perturbation, and its start state a tiny seeded perturbation of the P11 fixed point.
"""

import collections
import dataclasses
import itertools
import logging
import math

import numpy as np

from .. import kernels
from ..kernels import StabilizingDesign
from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_CODES, LABEL_NAMES, ORBIT_NAMES, P13_UNION, P13_UNION_NAME
from ..kernels.params import check_int, check_range
from .model import atlas_model
from .options import query_options
from .schema import selection_index
from .switching import SwitchPoint, acceptance, check_decision_method, switch_candidates

logger = logging.getLogger(__name__)

#: Orbit names a pattern may hold: the catalogue orbits with the three P13 phases merged into "P13"
#: (their union, as in the thesis), in catalogue order.
PATTERN_ORBITS = tuple(dict.fromkeys(P13_UNION_NAME if LABEL_CODES[name] in P13_UNION else name for name in ORBIT_NAMES))
MAX_BALLS = 4
#: Candidates sampled and classified per batch.
_CHUNK = 256
#: Standard deviation of the start-state perturbation [m] around the P11 fixed point.
START_PERTURBATION = 1e-6
DEFAULT_RESTITUTION_NOISE = 0.005
#: Largest ``chaos_start`` and ``give_up`` [s]: an hour of simulated juggling (about 12,600
#: stabilizing periods) keeps a plan's run time and its candidate arrays bounded (seconds, MBs).
MAX_PLAN_TIME = 3600.0


def orbit_name(code):
    """Pattern name of a label code: P13A/B/C -> "P13"; other codes keep their MODEL.md name."""
    return P13_UNION_NAME if int(code) in P13_UNION else LABEL_NAMES[int(code)]


def parse_pattern(pattern):
    """A tuple of orbit names from "P11,P12A" or a sequence; ValueError naming a bad entry."""
    if not isinstance(pattern, (str, list, tuple)):
        raise BasinAtlasError(f"pattern={pattern!r} must be orbit names, e.g. 'P11,P12A' or ['P11', 'P12A'], "
                              f"from {list(PATTERN_ORBITS)}")
    names = [p.strip() for p in pattern.split(",")] if isinstance(pattern, str) else list(pattern)
    if not names or any(not isinstance(n, str) for n in names):
        raise BasinAtlasError(f"pattern={pattern!r} must be a non-empty list of orbit names from {list(PATTERN_ORBITS)}")
    for name in names:
        if name not in PATTERN_ORBITS:
            raise BasinAtlasError(f"pattern entry {name!r} is not an orbit; valid names are {list(PATTERN_ORBITS)}")
    if len(names) > MAX_BALLS:
        raise BasinAtlasError(f"pattern={pattern!r} has {len(names)} balls; the cloverleaf paddle juggles at most {MAX_BALLS}")
    return tuple(names)


def assignments(pattern):
    """Distinct assignments ball -> orbit realising the multiset ``pattern`` (permutations without repeats)."""
    return sorted(set(itertools.permutations(pattern)))


def find_assignment(member, pattern):
    """First candidate at which some assignment of balls to ``pattern`` is accepted.

    Args:
        member: dict orbit name -> bool array (balls, candidates), the method accepts ball b in
            the orbit at candidate c.
    Returns:
        ``(candidate index, assignment tuple)`` or ``(None, None)``.
    """
    any_member = next(iter(member.values()))
    n_candidates = any_member.shape[1]
    best = n_candidates
    chosen = None
    for assignment in assignments(pattern):
        ok = np.ones(n_candidates, dtype=bool)
        for ball, orbit in enumerate(assignment):
            ok &= member[orbit][ball]
        hits = np.flatnonzero(ok)
        if hits.size and hits[0] < best:
            best, chosen = int(hits[0]), assignment
    return (best, chosen) if chosen is not None else (None, None)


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


@dataclasses.dataclass(frozen=True)
class Attempt:
    """One switch: time [s], phase, predicted and verified orbits per ball, success."""

    switch_time: float
    phase: float
    predicted: tuple
    verified: tuple
    success: bool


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
            "attempts": [dataclasses.asdict(a) | {"predicted": list(a.predicted), "verified": list(a.verified)} for a in self.attempts],
            "balls": [
                {
                    "ball": b.ball,
                    "restitution": b.restitution,
                    "switch_state": {"x_m": b.switch_position, "v_m_per_s": b.switch_velocity},
                    "measured_state": {"x_m": b.measured_position, "v_m_per_s": b.measured_velocity},
                    "predicted_orbit": b.predicted,
                    "verified_orbit": b.verified,
                }
                for b in self.balls
            ],
        }


def _finite_or_none(value):
    return float(value) if math.isfinite(value) else None


def initial_balls(design, n_balls, seed, *, restitution_noise, start_perturbation):
    """Seeded start of ``n_balls`` balls: states at t = 0 (a stabilizing bottom) near the P11 orbit, and restitutions.

    Each ball's position is the nominal P11 one plus ``start_perturbation`` [m] times a standard
    normal draw, and its restitution the model's plus ``restitution_noise`` times one.

    Returns:
        ``(x [m], v [m/s], restitution)`` arrays of length ``n_balls``.
    """
    rng = np.random.default_rng(seed)
    params = design.params
    restitution = params.restitution + restitution_noise * rng.standard_normal(n_balls)
    if np.any((restitution <= 0) | (restitution >= 1)):
        raise BasinAtlasError(f"restitution_noise={restitution_noise!r} drew restitutions {restitution} outside (0, 1)")
    g = params.gravity
    to_impact = design.period - design.bottom_time  # the nominal impact (x = 0) follows the bottom
    v_impact = -g * design.period / 2
    x = -v_impact * to_impact - 0.5 * g * to_impact**2
    v = v_impact + g * to_impact
    return x + start_perturbation * rng.standard_normal(n_balls), np.full(n_balls, v), restitution


def _phase_list(phases, available):
    """The candidate phases given to :func:`plan` as a non-empty list (each is matched to the atlas later)."""
    if isinstance(phases, np.ndarray) and phases.ndim != 1:
        values = [phases.item()] if phases.ndim == 0 else None
        if values is None:
            raise BasinAtlasError(f"phases={phases!r} must be a 1-D list of phases the atlas holds, from {available}")
    else:
        values = list(phases) if isinstance(phases, (list, tuple, np.ndarray)) else [phases]
    if not values:
        raise BasinAtlasError(f"phases={phases!r} is empty; give phases the atlas holds, from {available}, or None for all")
    return values


def plan(
    atlas,
    pattern,
    *,
    method="ra",
    seed=0,
    balls=None,
    restitution_noise=DEFAULT_RESTITUTION_NOISE,
    measurement_noise=0.0,
    start_perturbation=START_PERTURBATION,
    chaos_start=3.0,
    give_up=300.0,
    retries=20,
    options=None,
    phases=None,
    **parameters,
):
    """Plan a juggling pattern: switch from chaos when every ball's state leads to its wanted orbit.

    Args:
        atlas: an opened :class:`atlas.Atlas`.
        pattern: orbit names (multiset), e.g. ``"P11,P12A,P12B,P13"``; one per ball.
        method: "nna", "waa", "ca", "ra", "margin" (atlas look-ups), "thesis" (RA, but WAA for
            P21, thesis 3.2.5) or "direct" (simulate each candidate: the shifting window, 3.4.2).
        seed: seeds the start perturbations, the restitution perturbations and the measurement noise.
        balls: number of balls; must equal ``len(pattern)`` (default).
        restitution_noise: standard deviation of each ball's restitution around the atlas's e.
        measurement_noise: standard deviation [m and m/s] of the noise on the state the method sees.
        start_perturbation: standard deviation [m] of each ball's start position around P11.
        chaos_start: the paddle leaves for chaos at the first stabilizing bottom at or after it [s].
        give_up: total chaos time [s] after which the planner stops trying.
        retries: how many failed switches are retried (trial and error).
        options: the classifier options, a :class:`atlas.query.QueryOptions` (None: the defaults).
        phases: candidate switching phases (default: every phase in the atlas).
        **parameters: exact parameter coordinates selecting the atlas slice when swept.

    Returns:
        :class:`PlanResult`.
    """
    # Checked in this order (the first bad argument is the one reported), all before any simulation;
    # the phases and the slice parameters are checked against the atlas by _atlas_stage.
    request = _Request(
        pattern=_checked_pattern(pattern, balls),
        method=check_decision_method(method),
        restitution_noise=_standard_deviation("restitution_noise", restitution_noise),
        measurement_noise=_standard_deviation("measurement_noise", measurement_noise),
        start_perturbation=_standard_deviation("start_perturbation", start_perturbation),
        chaos_start=check_range("chaos_start", chaos_start, 0.0, MAX_PLAN_TIME, low_open=False, high_open=False),
        give_up=check_range("give_up", give_up, 0.0, MAX_PLAN_TIME, high_open=False),
        retries=check_int("retries", retries, 0),
        seed=check_int("seed", seed, 0),
        options=query_options(options),
    )
    stage = _atlas_stage(atlas, phases, parameters)
    run = _Run(stage, request)
    return _result(request, stage, run, _trial_and_error(request, stage, run))


@dataclasses.dataclass(frozen=True)
class _Request:
    """The checked arguments of :func:`plan`; the three noises are standard deviations, kept as given."""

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


def _checked_pattern(pattern, balls):
    """The pattern as a tuple of orbit names, checked against ``balls`` (one orbit per ball)."""
    pattern = parse_pattern(pattern)
    n_balls = len(pattern) if balls is None else check_int("balls", balls, 1, MAX_BALLS)
    if n_balls != len(pattern):
        raise BasinAtlasError(f"balls={balls!r} must equal the pattern's length {len(pattern)} (one orbit per ball)")
    return pattern


def _standard_deviation(name, value):
    """``value`` itself once it is checked to be a standard deviation (finite, >= 0)."""
    check_range(name, value, 0.0, low_open=False, hint="; it is a standard deviation")
    return value


@dataclasses.dataclass(frozen=True)
class _Stage:
    """The atlas side of a plan: the candidate phases (the atlas's own values), their slices and
    switch points, and the model parameters and simulation settings of the selected slice."""

    phases: list
    slices: list
    switches: list
    params: object
    settings: object


def _atlas_stage(atlas, phases, parameters):
    """The :class:`_Stage` of ``phases`` (None: every phase in the atlas) at the slice ``parameters`` select."""
    available = atlas.selection_values("phase")
    # The one selection rule (atlas.schema.selection_index); the planner then uses the atlas's own values.
    phases = available if phases is None else [available[selection_index("phase", available, p)]
                                               for p in _phase_list(phases, available)]
    slices = [atlas.slice(phase=p, **parameters) for p in phases]
    params, settings = atlas_model(atlas, slices[0].selection)
    return _Stage(phases, slices, [SwitchPoint(params, settings, p) for p in phases], params, settings)


@dataclasses.dataclass(frozen=True)
class _Switch:
    """A candidate switch the method accepts: its time [s] and index into the stage's phases, the
    assignment ball -> orbit, and every ball's true and measured state there [m, m/s]."""

    time: float
    phase_index: int
    assignment: tuple
    true_x: np.ndarray
    true_v: np.ndarray
    seen_x: np.ndarray
    seen_v: np.ndarray


@dataclasses.dataclass(frozen=True)
class _Trials:
    """What trial and error gave: every switch, the last one (None: none) and its verified orbits,
    and when chaos first began [s]."""

    attempts: tuple
    last: _Switch | None
    verified: tuple
    first_chaos: float


def _trial_and_error(request, stage, run):
    """Leave for chaos, switch at the first accepted candidate, verify; retry until the pattern
    holds, ``retries`` failed switches are spent or ``give_up`` seconds of chaos have passed."""
    period = run.design.period
    t_leave = math.ceil(request.chaos_start / period - 1e-9) * period
    wanted = collections.Counter(request.pattern)
    first_chaos, attempts, last, verified = None, [], None, ()
    while True:
        chaos_begin = run.leave_for_chaos(t_leave)
        first_chaos = chaos_begin if first_chaos is None else first_chaos
        deadline = first_chaos + request.give_up
        candidates = switch_candidates(chaos_begin, run.chaos_period, stage.phases, deadline)
        found = _first_switch(request, stage, run, candidates)
        if found is None:
            logger.info("plan %s: gave up after %.0f s of chaos", ",".join(request.pattern), request.give_up)
            break
        switch = stage.switches[found.phase_index]
        # Verification simulates every ball's true state with the ball's own restitution.
        labels, steps = switch.outcome(found.true_x, found.true_v, restitution=run.restitution)
        last, verified = found, tuple(orbit_name(c) for c in labels)
        success = collections.Counter(verified) == wanted
        attempts.append(Attempt(float(found.time), stage.phases[found.phase_index], tuple(found.assignment), verified,
                                bool(success)))  # fmt: skip
        run.switch(found.time, switch)
        logger.info("plan %s: switch at %.2f s -> %s (%s)", ",".join(request.pattern), found.time, verified,
                    "ok" if success else "retry")  # fmt: skip
        if success or len(attempts) > request.retries:
            break
        t_leave = _next_leave(found, switch, steps, run)
        if t_leave >= deadline:
            break
    return _Trials(tuple(attempts), last, verified, first_chaos)


def _first_switch(request, stage, run, candidates):
    """The first of ``candidates`` ``(times [s], phase indices)`` at which some assignment of the
    balls to the pattern is accepted, as a :class:`_Switch`; None if there is none.

    The candidates are sampled and classified in batches of ``_CHUNK``; on a hit the balls are
    rewound to the start of its batch, so that :meth:`_Run.switch` restarts them at the switch.
    """
    times, phase_index = candidates
    distinct = sorted(set(request.pattern))
    for start in range(0, times.size, _CHUNK):
        batch_times, batch_phases = times[start:start + _CHUNK], phase_index[start:start + _CHUNK]
        snapshot = run.balls.copy()  # to rewind to the switch, which may fall inside this batch
        true_x, true_v = run.sample(batch_times)
        seen_x, seen_v = run.measure(true_x, true_v, request.measurement_noise)
        member = acceptance(request.method, distinct, stage.slices, stage.switches, seen_x, seen_v, batch_phases,
                            options=request.options)  # fmt: skip
        index, assignment = find_assignment(member, request.pattern)
        if index is not None:
            run.balls = snapshot
            return _Switch(batch_times[index], batch_phases[index], assignment, true_x[:, index], true_v[:, index],
                           seen_x[:, index], seen_v[:, index])  # fmt: skip
    return None


def _next_leave(found, switch, steps, run):
    """The stabilizing bottom [s] at which the paddle leaves for chaos again after the failed switch ``found``.

    The failure shows at the slowest ball's deciding impact (``steps`` impacts after the switch);
    the paddle leaves at the first stabilizing bottom at or after it.
    """
    known = found.time + switch.outcome_times(found.true_x, found.true_v, steps, run.restitution).max()
    first_bottom = found.time + switch.paddle.join_time
    period = run.design.period
    return first_bottom + math.ceil(max(0.0, known - first_bottom) / period - 1e-9) * period


def _result(request, stage, run, trials):
    """The :class:`PlanResult` of a finished run: a success only if the last switch verified."""
    success = bool(trials.attempts and trials.attempts[-1].success)
    switch_time = trials.attempts[-1].switch_time if success else math.nan
    outcomes = []
    if trials.last is not None:
        last, verified = trials.last, trials.verified
        outcomes = [
            BallOutcome(b, float(run.restitution[b]), float(last.true_x[b]), float(last.true_v[b]),
                        float(last.seen_x[b]), float(last.seen_v[b]), last.assignment[b], verified[b])  # fmt: skip
            for b in range(len(request.pattern))
        ]
    return PlanResult(
        pattern=request.pattern,
        method=request.method,
        seed=int(request.seed),
        success=success,
        switch_time=switch_time,
        time_to_pattern=switch_time - trials.first_chaos if success else math.nan,
        chaos_start=trials.first_chaos,
        retries=max(0, len(trials.attempts) - 1),
        attempts=list(trials.attempts),
        balls=outcomes,
        give_up=request.give_up,
        segments=run.segments,
        initial_state=run.initial_state,
        params=stage.params,
        settings=stage.settings,
    )


class _Run:
    """The balls, the paddle's segments and the measurement noise's generator as a plan unfolds.

    The balls start at t = 0 (a stabilizing bottom) from :func:`initial_balls`, seeded by the
    request's seed; the measurement noise has its own generator, seeded by ``[seed, 1]``.
    """

    def __init__(self, stage, request):
        self.params, self.settings = stage.params, stage.settings
        self.design = StabilizingDesign(stage.params)
        x0, v0, self.restitution = initial_balls(
            self.design, len(request.pattern), request.seed,
            restitution_noise=request.restitution_noise, start_perturbation=request.start_perturbation,
        )  # fmt: skip
        self.initial_state = (x0, v0, self.restitution)
        self.noise_rng = np.random.default_rng([request.seed, 1])
        self.segments = [(0.0, "stabilizing", self.design.from_bottom(0.0))]
        self.balls = kernels.BallStates(0.0, x0, v0, self.restitution)
        self.chaos_period = kernels.chaos_trajectory(self.params.stroke, self.params.chaos_acceleration).period

    @property
    def paddle(self):
        return self.segments[-1][2]

    def sample(self, times):
        x, v, _ = self.balls.sample(self.paddle, times, gravity=self.params.gravity, rest_interval=self.settings.rest_interval)
        return x, v

    def measure(self, x, v, noise):
        """The states (x [m], v [m/s]) the method sees: the true ones plus ``noise`` times standard normal draws."""
        seen_x = x + noise * self.noise_rng.standard_normal(x.shape)
        seen_v = v + noise * self.noise_rng.standard_normal(v.shape)
        return seen_x, seen_v

    def _restart(self, t, kind, trajectory):
        x, v = self.sample(np.array([t]))
        self.balls = kernels.BallStates(t, x[:, 0], v[:, 0], self.restitution)
        self.segments.append((t, kind, trajectory))

    def leave_for_chaos(self, t):
        """Transfer from the stabilizing bottom at ``t`` to chaos; returns when chaos starts at its bottom [s]."""
        trajectory, chaos_begin = kernels.chaos_paddle(self.params, t)
        self._restart(t, "chaos", trajectory)
        return chaos_begin

    def switch(self, t, switch):
        self._restart(t, "stabilizing", switch.paddle.trajectory.shifted(t))


def replay(result, times):
    """Ball heights and paddle positions [m] at ascending ``times`` [s] of a planned run (for figures).

    Re-simulates the run from its initial state through its segments, restarting the balls at each
    segment boundary exactly as :func:`plan` did, so the replay is the planned run itself.
    """
    x0, v0, restitution = result.initial_state
    times = np.asarray(times, dtype=float)
    heights = np.full((len(x0), times.size), np.nan)
    paddle = np.full(times.size, np.nan)
    balls = kernels.BallStates(0.0, x0, v0, restitution)
    bounds = [s[0] for s in result.segments[1:]] + [math.inf]
    for (start, _, trajectory), end in zip(result.segments, bounds):
        inside = np.flatnonzero((times >= start) & (times < end))
        sample_times = np.concatenate([times[inside], [end]]) if math.isfinite(end) else times[inside]
        if sample_times.size == 0:
            continue
        x, v, _ = balls.sample(trajectory, sample_times, gravity=result.params.gravity, rest_interval=result.settings.rest_interval)
        heights[:, inside] = x[:, : inside.size]
        paddle[inside] = trajectory.position(times[inside])
        if math.isfinite(end):
            balls = kernels.BallStates(end, x[:, -1], v[:, -1], restitution)
    return heights, paddle
