"""The multi-ball pattern planner (thesis 3.3-3.4): chaos excitation, atlas look-up, switch, verify, retry.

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
    pattern = parse_pattern(pattern)
    n_balls = len(pattern) if balls is None else check_int("balls", balls, 1, MAX_BALLS)
    if n_balls != len(pattern):
        raise BasinAtlasError(f"balls={balls!r} must equal the pattern's length {len(pattern)} (one orbit per ball)")
    method = check_decision_method(method)
    noises = (("restitution_noise", restitution_noise), ("measurement_noise", measurement_noise),
              ("start_perturbation", start_perturbation))  # fmt: skip
    for name, value in noises:
        check_range(name, value, 0.0, low_open=False, hint="; it is a standard deviation")
    chaos_start = check_range("chaos_start", chaos_start, 0.0, MAX_PLAN_TIME, low_open=False, high_open=False)
    give_up = check_range("give_up", give_up, 0.0, MAX_PLAN_TIME, high_open=False)
    retries = check_int("retries", retries, 0)
    seed = check_int("seed", seed, 0)
    options = query_options(options)  # validated before any simulation
    available = atlas.selection_values("phase")
    # The one selection rule (atlas.schema.selection_index); the planner then uses the atlas's own values.
    phases = available if phases is None else [available[selection_index("phase", available, p)]
                                               for p in _phase_list(phases, available)]
    slices = [atlas.slice(phase=p, **parameters) for p in phases]
    params, settings = atlas_model(atlas, slices[0].selection)
    switches = [SwitchPoint(params, settings, p) for p in phases]

    design = StabilizingDesign(params)
    x0, v0, restitution = initial_balls(
        design, n_balls, seed, restitution_noise=restitution_noise, start_perturbation=start_perturbation
    )
    noise_rng = np.random.default_rng([seed, 1])
    run = _Run(params, settings, restitution, x0, v0, design)

    wanted = collections.Counter(pattern)
    distinct = sorted(set(pattern))
    t_leave = math.ceil(chaos_start / design.period - 1e-9) * design.period
    first_chaos = None
    attempts = []
    final = None
    while True:
        chaos_begin = run.leave_for_chaos(t_leave)
        first_chaos = chaos_begin if first_chaos is None else first_chaos
        deadline = first_chaos + give_up
        found = None
        candidates, candidate_phases = switch_candidates(chaos_begin, run.chaos_period, phases, deadline)
        for start in range(0, candidates.size, _CHUNK):
            times, phase_index = candidates[start:start + _CHUNK], candidate_phases[start:start + _CHUNK]
            snapshot = run.balls.copy()  # to rewind to the switch, which may fall inside this batch
            true_x, true_v = run.sample(times)
            seen_x = true_x + measurement_noise * noise_rng.standard_normal(true_x.shape)
            seen_v = true_v + measurement_noise * noise_rng.standard_normal(true_v.shape)
            member = acceptance(method, distinct, slices, switches, seen_x, seen_v, phase_index, options=options)
            index, assignment = find_assignment(member, pattern)
            if index is not None:
                run.balls = snapshot
                found = (times[index], phase_index[index], assignment, true_x[:, index], true_v[:, index],
                         seen_x[:, index], seen_v[:, index])  # fmt: skip
                break
        if found is None:
            logger.info("plan %s: gave up after %.0f s of chaos", ",".join(pattern), give_up)
            break
        t_switch, p, assignment, true_x, true_v, seen_x, seen_v = found
        switch = switches[p]
        labels, steps = switch.outcome(true_x, true_v, restitution=restitution)
        verified = tuple(orbit_name(c) for c in labels)
        success = collections.Counter(verified) == wanted
        attempts.append(Attempt(float(t_switch), phases[p], tuple(assignment), verified, bool(success)))
        final = (t_switch, assignment, verified, true_x, true_v, seen_x, seen_v)
        run.switch(t_switch, switch)
        logger.info("plan %s: switch at %.2f s -> %s (%s)", ",".join(pattern), t_switch, verified, "ok" if success else "retry")
        if success or len(attempts) > retries:
            break
        # The failure shows at the slowest ball's deciding impact; leave at the next stabilizing bottom.
        known = t_switch + switch.outcome_times(true_x, true_v, steps, restitution).max()
        first_bottom = t_switch + switch.paddle.join_time
        t_leave = first_bottom + math.ceil(max(0.0, known - first_bottom) / design.period - 1e-9) * design.period
        if t_leave >= deadline:
            break

    success = bool(attempts and attempts[-1].success)
    outcomes = []
    if final is not None:
        t_switch, assignment, verified, true_x, true_v, seen_x, seen_v = final
        outcomes = [
            BallOutcome(b, float(restitution[b]), float(true_x[b]), float(true_v[b]), float(seen_x[b]), float(seen_v[b]),
                        assignment[b], verified[b])  # fmt: skip
            for b in range(n_balls)
        ]
    switch_time = attempts[-1].switch_time if success else math.nan
    return PlanResult(
        pattern=pattern,
        method=method,
        seed=int(seed),
        success=success,
        switch_time=switch_time,
        time_to_pattern=switch_time - first_chaos if success else math.nan,
        chaos_start=first_chaos,
        retries=max(0, len(attempts) - 1),
        attempts=attempts,
        balls=outcomes,
        give_up=give_up,
        segments=run.segments,
        initial_state=(x0, v0, restitution),
        params=params,
        settings=settings,
    )


class _Run:
    """The paddle's segments and the balls' states as the plan unfolds."""

    def __init__(self, params, settings, restitution, x0, v0, design):
        self.params, self.settings, self.restitution = params, settings, restitution
        self.segments = [(0.0, "stabilizing", design.from_bottom(0.0))]
        self.balls = kernels.BallStates(0.0, x0, v0, restitution)
        self.chaos_period = kernels.chaos_trajectory(params.stroke, params.chaos_acceleration).period

    @property
    def paddle(self):
        return self.segments[-1][2]

    def sample(self, times):
        x, v, _ = self.balls.sample(self.paddle, times, gravity=self.params.gravity, rest_interval=self.settings.rest_interval)
        return x, v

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
