"""Switching from chaos to the stabilizing trajectory, and helpers the studies and the planner share.

* :data:`CLASSIFIER_METHODS` and :data:`DECISION_METHODS`: the method names a decision may use.
* :func:`switch_candidates` lists the candidate switching instants under chaos: every instant at
  which the chaos phase equals a phase the atlas holds (thesis 3.4: the bottom points).
* :class:`SwitchPoint` simulates a switch at one phase: the true outcome of balls' states
  (verification), or the "direct" decision of the shifting window (thesis 3.4.2), which simulates
  the measured state instead of looking it up.
* :class:`TrialSet` holds seeded trials' candidate instants and true states, and :func:`verify_switches`
  switches each trial at its first accepted candidate and checks the orbit it really reaches
  (:class:`SwitchOutcome`: the reliability study and the Chapter 3 vs 4 comparison count alike).
* :func:`progress_bar` wraps the long loops of the studies (reliability, patterns, attractor) in an
  optional ``tqdm.auto`` bar.
"""

import dataclasses
import functools
import logging
import math
from collections.abc import Sequence

import numpy as np

from .. import kernels
from ..kernels import CHAOS_BOTTOM_PHASE
from ..kernels.errors import BasinAtlasError
from ..kernels.interpolate import METHOD_IDS
from .progress import tqdm_class

__all__ = [
    "CLASSIFIER_METHODS",
    "DECISION_METHODS",
    "DEFAULT_PLANNER_METHOD",
    "PLANNER_METHODS",
    "SwitchOutcome",
    "SwitchPoint",
    "TrialSet",
    "acceptance",
    "accepts",
    "chaos_from_bottom",
    "check_decision_method",
    "method_for",
    "progress_bar",
    "switch_candidates",
    "verify_switches",
]

logger = logging.getLogger(__name__)

#: The interpolation classifiers of MODEL.md section 6 (the kernel methods but the margin look-up).
CLASSIFIER_METHODS = tuple(name for name in METHOD_IDS if name != "margin")
#: Methods a switching decision can use: the atlas classifiers, "margin" (the basin-margin look-up),
#: "thesis" (RA, but WAA for P21, as thesis 3.2.5 does: no 4x4 neighbourhood fits in the P21 basin)
#: and "direct" simulation.
DECISION_METHODS = (*CLASSIFIER_METHODS, "margin", "thesis", "direct")
#: Methods of the pattern planner (:mod:`atlas.online`): the decision methods and "predicted" (predicted
#: success from margins, slices, noise and restitution uncertainty), its default.
PLANNER_METHODS = (*DECISION_METHODS, "predicted")
DEFAULT_PLANNER_METHOD = "predicted"


def chaos_from_bottom(params, start_time):
    """The chaos trajectory passing its bottom point (phase 0.75) at ``start_time`` [s]."""
    chaos = kernels.chaos_trajectory(params.stroke, params.chaos_acceleration)
    bottom = CHAOS_BOTTOM_PHASE * chaos.period
    return chaos.starting_at(bottom).shifted(start_time - bottom)


def switch_candidates(chaos_start, chaos_period, phases, until):
    """Candidate switching instants after ``chaos_start`` (a bottom point) up to ``until`` [s].

    Returns:
        ``(times [s], phase_index)``: ascending instants at which the chaos phase equals
        ``phases[phase_index]``.
    """
    phases = np.asarray(phases, dtype=float)
    offsets = np.mod(phases - CHAOS_BOTTOM_PHASE, 1.0) * chaos_period
    periods = int(math.ceil((until - chaos_start) / chaos_period)) + 1
    times = chaos_start + offsets[None, :] + chaos_period * np.arange(periods)[:, None]
    index = np.broadcast_to(np.arange(phases.size), times.shape)
    times, index = times.ravel(), index.ravel()
    keep = (times > chaos_start + 1e-12) & (times <= until)
    order = np.argsort(times[keep], kind="stable")
    return times[keep][order], index[keep][order]


class SwitchPoint:
    """A switch from chaos at ``phase`` to the stabilizing trajectory, for one parameter set.

    Time 0 of its simulations is the switching instant, as in the atlas.
    """

    def __init__(self, params, settings, phase):
        self.params, self.settings, self.phase = params, settings, float(phase)
        self.paddle = _switched(params, self.phase)

    def outcome(self, x, v, restitution=None):
        """Label codes (and deciding impact indices) of balls at (x [m], v [m/s]) at the switch.

        ``restitution`` may give each ball its own coefficient (the truth of a real ball);
        by default the model's.
        """
        return kernels.classify_states(
            x,
            v,
            trajectory=self.paddle.trajectory,
            join_time=self.paddle.join_time,
            stabilizing_period=self.paddle.design.period,
            params=self.params,
            settings=self.settings,
            restitution=restitution,
        )

    def outcome_times(self, x, v, steps, restitution):
        """Time [s after the switch] of each ball's deciding impact (when its outcome becomes known)."""
        times = np.zeros(len(x))
        for b in range(len(x)):
            if steps[b] <= 0:
                continue
            seq = kernels.impact_sequence(
                self.paddle.trajectory,
                float(x[b]),
                float(v[b]),
                t0=0.0,
                restitution=float(restitution[b]),
                gravity=self.params.gravity,
                max_impacts=int(steps[b]),
                rest_interval=0.0,
            )
            times[b] = seq.times[-1] if seq.times.size else 0.0
        return times


@functools.lru_cache(maxsize=64)
def _switched(params, phase):
    return kernels.switched_paddle(params, phase)


def acceptance(method, orbits, slices, switches, seen_x, seen_v, phase_index, *, options=None, restitution=None):
    """Per orbit, whether ``method`` accepts each measured state at its candidate's phase.

    Args:
        slices, switches: the :class:`atlas.AtlasSlice` and :class:`SwitchPoint` of each phase.
        seen_x, seen_v: measured states [m, m/s], (balls or trials) x candidates.
        phase_index: (candidates,) index into ``slices`` of each candidate's phase.
        options: the classifier options (:class:`atlas.query.QueryOptions`; None: the defaults).
        restitution: (balls or trials,) each ball's own e for ``direct``'s simulation (None: the switch's).
    Returns:
        dict orbit -> bool array shaped like ``seen_x``; "unknown" never counts as accepted.
    """
    accepted = {orbit: np.zeros(seen_x.shape, dtype=bool) for orbit in orbits}
    for p, (atlas_slice, switch) in enumerate(zip(slices, switches)):
        cols = np.flatnonzero(phase_index == p)
        if cols.size == 0:
            continue
        xs, vs = seen_x[:, cols], seen_v[:, cols]
        own = None if restitution is None else np.broadcast_to(np.asarray(restitution)[:, None], xs.shape)
        labels = switch.outcome(xs, vs, restitution=own)[0] if method == "direct" else None  # serves every orbit
        for orbit in orbits:
            if labels is not None:
                accepted[orbit][:, cols] = accepts(labels, orbit)
            else:
                member, unknown = atlas_slice.classify(
                    xs, vs, orbit=orbit, method=method_for(method, orbit), options=options
                )
                accepted[orbit][:, cols] = member & ~unknown
    return accepted


def accepts(labels, orbit):
    """Whether simulated labels count as ``orbit`` ("P13" is the union of its three phases)."""
    return np.isin(labels, kernels.orbit_codes(orbit))


@dataclasses.dataclass(frozen=True)
class TrialSet:
    """Seeded trials at their candidate switching instants: candidate ``k`` is at ``times[k]`` [s], at the switch
    point ``switches[phase_index[k]]``, where trial ``i``'s true state is ``x[i, k]`` [m], ``v[i, k]`` [m/s]."""

    times: np.ndarray
    phase_index: np.ndarray
    x: np.ndarray
    v: np.ndarray
    switches: Sequence[SwitchPoint]
    #: (trials,) each trial ball's own restitution, or None (the switch points' e).
    restitution: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class SwitchOutcome:
    """Of ``trials`` trials, ``switched`` switched and ``verified`` of those reached the wanted orbit;
    ``switch_times`` [s] are the switched trials' switching instants, in trial order."""

    trials: int
    switched: int
    verified: int
    switch_times: np.ndarray

    @property
    def reliability(self) -> float:
        """``verified / trials`` (a trial that never switched counts as a failure)."""
        return self.verified / self.trials

    @property
    def mean_switch_time(self) -> float:
        """Mean switching time [s] of the switched trials (NaN if none switched)."""
        return float(self.switch_times.mean()) if self.switched else math.nan

    @property
    def median_switch_time(self) -> float:
        """Median switching time [s] of the switched trials (NaN if none switched)."""
        return float(np.median(self.switch_times)) if self.switched else math.nan


def verify_switches(trials: TrialSet, accepted, codes) -> SwitchOutcome:
    """Switch every trial at its first accepted candidate and simulate its true state from there.

    ``accepted`` is (trials, candidates) bool over the candidates of ``trials``; a switched trial is verified
    when its true state ends in one of the label ``codes``.
    """
    switched = accepted.any(axis=1)
    first = np.argmax(accepted, axis=1)
    trial_ids = np.flatnonzero(switched)
    verified = 0
    for p, switch in enumerate(trials.switches):
        chosen = trial_ids[trials.phase_index[first[trial_ids]] == p]
        if chosen.size:
            own = None if trials.restitution is None else trials.restitution[chosen]
            labels, _ = switch.outcome(trials.x[chosen, first[chosen]], trials.v[chosen, first[chosen]], restitution=own)
            verified += int(np.isin(labels, codes).sum())
    return SwitchOutcome(accepted.shape[0], int(trial_ids.size), verified, trials.times[first[trial_ids]])


def method_for(method, orbit):
    """The atlas classifier that ``method`` uses for ``orbit`` ("thesis" is RA, but WAA for P21)."""
    if method == "thesis":
        return "waa" if orbit == "P21" else "ra"
    return method


def check_decision_method(method):
    """Lower-cased method name, or a ValueError listing the valid ones."""
    name = method.lower() if isinstance(method, str) else None  # an array would make `in` ambiguous
    if name not in DECISION_METHODS:
        raise BasinAtlasError(f"method={method!r} is not a known method; valid methods are {list(DECISION_METHODS)}")
    return name


def progress_bar(iterable, *, progress, total=None, description=None, unit="it"):
    """``iterable``, wrapped in a ``tqdm.auto`` progress bar when ``progress`` is true.

    ``tqdm.auto`` draws a widget in Jupyter and a text bar (on stderr) elsewhere.  tqdm is an
    optional dependency (the ``[build]`` extra): without it the loop runs without a bar, and a
    debug message says why.

    Args:
        progress: draw a bar (True) or not (False: ``iterable`` is returned as it is).
        total: number of items, for iterables without ``len``.
        description, unit: the bar's label and the name of one item.
    """
    if not progress:
        return iterable
    try:
        tqdm = tqdm_class()  # tqdm.auto's choice, without its warning where ipywidgets is missing
    except ImportError:
        logger.debug("progress bar requested but tqdm is not installed (pip install 'basin-atlas[build]'); "
                     "running without one")
        return iterable
    return tqdm(iterable, total=total, desc=description, unit=unit)
