"""Periodic paddle excitations other than the thesis designs (MODEL.md section 10).

* :class:`Harmonics` - a sinusoid ``x_p(t) = A sin(omega t + phi0)`` or a sum of harmonics
  ``sum_j A_j sin(n_j omega t + phi_j)``; :func:`sinusoid` builds one from (A, f) or (Gamma, f).
* :class:`PiecewiseExcitation` - an explicit piecewise parabola (durations, accelerations), continuous
  by construction and checked to close (periodic) to 1e-9, as every :class:`Trajectory` is.

These are the boundary where names and units become numbers for :mod:`kernels.sinusoid`:
:meth:`Harmonics.kernel_args` gives the term table and the derivative bounds the solver's proof uses.
Bad values are refused here, naming the argument, the value and what is valid.
"""

import math

import numpy as np

from .errors import BasinAtlasError
from .params import GRAVITY, check_int, check_range, real_array, short_repr
from .trajectory import Trajectory

__all__ = [
    "EXCITATION_KEYS",
    "EXCITATION_KINDS",
    "excitation_from_mapping",
    "periodic_roots",
    "Harmonics",
    "PiecewiseExcitation",
    "gamma_of",
    "piecewise_excitation",
    "sinusoid",
]

#: The excitation kinds a spec may name (``[excitation] kind = ...``).
EXCITATION_KINDS = ("sinusoid", "harmonics", "piecewise")

#: Columns of the term table: amplitude [m], angular frequency n_j omega [rad/s], phase [rad].
TERM_COLUMNS = 3


def periodic_roots(function, derivative, slope_bound, curvature_bound, period, *, pieces=64):
    """Every root of a smooth T-periodic ``function`` on [0, period), each with the sign of its slope.

    The scan is a proof, not a sample: with |f'| <= ``slope_bound``, an interval of length dt whose
    ends have one sign and |f| > slope_bound dt / 2 holds no root; with |f''| <= ``curvature_bound``,
    an interval whose ends have opposite signs and |f'| > curvature_bound dt / 2 at both is monotone
    and holds exactly one, which is bisected to 1e-15 of the period.  Other intervals are halved.
    Roots closer than 1e-13 periods to a double root (a tangency) are reported once.

    Returns:
        list of ``(t [s], slope sign +1 or -1)``, sorted by t.
    """
    roots = []
    edges = np.linspace(0.0, period, pieces + 1)
    stack = [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:])][::-1]
    while stack:
        a, b = stack.pop()
        fa, fb = function(a), function(b)
        if fa * fb > 0 and min(abs(fa), abs(fb)) > slope_bound * (b - a) / 2:
            continue
        bound = curvature_bound * (b - a) / 2
        da, db = derivative(a), derivative(b)
        monotone = (da > bound and db > bound) or (da < -bound and db < -bound)
        if monotone or b - a < 1e-13 * period:
            if monotone and fa * fb > 0:
                continue
            if (fa <= 0) == (fb <= 0) and not monotone:
                continue  # a tangency below resolution with no sign change: no crossing
            rising = fb > fa
            while b - a > 1e-15 * period:
                mid = 0.5 * (a + b)
                if (function(mid) < 0) == rising:
                    a = mid
                else:
                    b = mid
            roots.append((b % period, 1 if rising else -1))
            continue
        mid = 0.5 * (a + b)
        stack.extend([(mid, b), (a, mid)])
    roots.sort()
    unique = []
    for t, sign in roots:
        if not unique or abs(t - unique[-1][0]) > 1e-13 * period:
            unique.append((t, sign))
    return unique


def gamma_of(amplitude, frequency, gravity=GRAVITY):
    """Gamma = A omega^2 / g, the peak acceleration of x_p = A sin(omega t) in units of g (omega = 2 pi f)."""
    omega = 2.0 * math.pi * frequency
    return amplitude * omega * omega / gravity


class Harmonics:
    """``x_p(t) = sum_j A_j sin(n_j omega t + phi_j)`` [m], omega = 2 pi f; a sinusoid is one term with n = 1.

    Args:
        amplitudes: A_j [m], each finite and > 0 (a sign is a phase of pi).
        frequency: f [Hz] of the fundamental, finite and > 0; the excitation period is T = 1/f.
        harmonics: integers n_j >= 1 (default all 1 for one term, else required).
        phases: phi_j [rad], finite (default 0).
        gravity: g [m/s^2], > 0 (for Gamma and the release rule).

    Attributes:
        period: T [s].  omega: 2 pi f [rad/s].
        acceleration_bound: sum_j A_j (n_j omega)^2 [m/s^2], the bound on |x_p''| of the solver's proof.
        jerk_bound, snap_bound: the same for |x_p'''| and |x_p''''| [m/s^3], [m/s^4].
        gamma: A omega^2 / g of a single sinusoid; for a sum, ``acceleration_bound / g``.
        release_times: the instants in [0, T) where x_p'' falls below -g (ride-and-release); empty
            when it never does (Gamma <= 1 for a sinusoid: a ball at rest never leaves).

    >>> round(Harmonics([0.01], 10.0).gamma, 6)
    4.024304
    """

    def __init__(self, amplitudes, frequency, harmonics=None, phases=None, *, gravity=GRAVITY):
        amplitudes = np.atleast_1d(real_array("amplitudes", amplitudes))
        if amplitudes.ndim != 1 or amplitudes.size == 0:
            raise BasinAtlasError(f"amplitudes={short_repr(amplitudes.tolist())} must be one number or a 1-D list")
        for j, value in enumerate(amplitudes.tolist()):
            label = "amplitudes" if amplitudes.size == 1 else f"amplitudes[{j}]"
            check_range(label, value, 0.0, hint=" m; an amplitude must be finite and > 0 (use the phase for a sign)")
        self.frequency = check_range("frequency", frequency, 0.0, hint=" Hz; the frequency must be finite and > 0")
        self.gravity = check_range("gravity", gravity, 0.0)
        n_terms = amplitudes.size
        if harmonics is None:
            if n_terms > 1:
                raise BasinAtlasError(
                    f"harmonics=None with {n_terms} amplitudes: give one harmonic number n_j >= 1 per amplitude"
                )
            harmonics = [1]
        try:
            harmonics = list(np.atleast_1d(np.asarray(harmonics)).tolist())
        except (TypeError, ValueError) as error:  # ragged nested lists
            raise BasinAtlasError(f"harmonics={short_repr(harmonics)} is not a list of harmonic numbers ({error}); "
                                  "give one integer n_j >= 1 per amplitude") from None
        if len(harmonics) != n_terms:
            raise BasinAtlasError(f"harmonics={harmonics!r} has {len(harmonics)} entries; give one per amplitude ({n_terms})")
        harmonics = [check_int(f"harmonics[{j}]", n, 1, 1000) for j, n in enumerate(harmonics)]
        if phases is None:
            phases = [0.0] * n_terms
        phases = np.atleast_1d(real_array("phases", phases)).tolist()
        if len(phases) != n_terms:
            raise BasinAtlasError(f"phases={phases!r} has {len(phases)} entries; give one per amplitude ({n_terms})")
        phases = [check_range(f"phases[{j}]" if n_terms > 1 else "phases", p) for j, p in enumerate(phases)]
        self.amplitudes = amplitudes.copy()
        self.harmonics = tuple(harmonics)
        self.phases = tuple(phases)
        self.omega = 2.0 * math.pi * self.frequency
        self.period = 1.0 / self.frequency
        table = np.empty((n_terms, TERM_COLUMNS))
        for j in range(n_terms):
            table[j] = (amplitudes[j], harmonics[j] * self.omega, phases[j])
        table.setflags(write=False)
        self.table = table
        rates = table[:, 1]
        self.max_position = float(np.sum(amplitudes))
        self.velocity_bound = float(np.sum(amplitudes * rates))
        self.acceleration_bound = float(np.sum(amplitudes * rates**2))
        self.jerk_bound = float(np.sum(amplitudes * rates**3))
        self.snap_bound = float(np.sum(amplitudes * rates**4))
        self.is_sinusoid = n_terms == 1 and harmonics[0] == 1
        self.gamma = self.acceleration_bound / self.gravity
        self.release_times = self._release_times()

    # ------------------------------------------------------------------ evaluation
    def state(self, t):
        """Paddle position [m], velocity [m/s] and acceleration [m/s^2] at ``t`` [s] (scalars or arrays)."""
        t = np.asarray(t, dtype=float)[..., None]
        amplitude, rate, phase = self.table[:, 0], self.table[:, 1], self.table[:, 2]
        angle = rate * t + phase
        s, c = np.sin(angle), np.cos(angle)
        return (
            np.sum(amplitude * s, axis=-1),
            np.sum(amplitude * rate * c, axis=-1),
            -np.sum(amplitude * rate**2 * s, axis=-1),
        )

    def _jerk(self, t):
        amplitude, rate, phase = self.table[:, 0], self.table[:, 1], self.table[:, 2]
        return float(-np.sum(amplitude * rate**3 * np.cos(rate * t + phase)))

    def _release_times(self):
        """Instants in [0, T) where x_p'' + g changes sign from >= 0 to < 0 (sorted)."""
        g = self.gravity
        if self.is_sinusoid:
            amplitude, omega, phase = self.table[0]
            gamma = amplitude * omega * omega / g
            if gamma <= 1.0:
                return np.empty(0)
            # x_p'' = -A omega^2 sin(theta) < -g  <=>  sin(theta) > 1/Gamma; it falls below -g at the
            # rising crossing theta_r = asin(1/Gamma) (cos > 0).
            theta = math.asin(1.0 / gamma)
            t = ((theta - phase) / omega) % self.period
            return np.array([t])
        # A sum of harmonics: every downward crossing of h(t) = x_p''(t) + g, by a proven scan.
        roots = periodic_roots(
            lambda t: float(self.state(t)[2]) + g, self._jerk, self.jerk_bound, self.snap_bound, self.period,
            pieces=64 * max(self.harmonics),
        )
        return np.array([t for t, slope in roots if slope < 0])

    def kernel_args(self):
        """``(terms (m, 3), period [s], acceleration_bound, jerk_bound, snap_bound, max_position, release_times)``."""
        return (
            self.table,
            self.period,
            self.acceleration_bound,
            self.jerk_bound,
            self.snap_bound,
            self.max_position,
            np.ascontiguousarray(self.release_times, dtype=np.float64),
        )

    def replace(self, *, gamma=None, amplitude=None, frequency=None):
        """A copy with the fundamental's amplitude set directly or through Gamma, or another frequency."""
        frequency = self.frequency if frequency is None else frequency
        amplitudes = self.amplitudes.copy()
        if gamma is not None and amplitude is not None:
            raise BasinAtlasError("give gamma or amplitude, not both")
        if gamma is not None:
            gamma = check_range("gamma", gamma, 0.0, hint="; Gamma = A omega^2 / g must be finite and > 0")
            if self.is_sinusoid:
                return sinusoid(gamma=gamma, frequency=frequency, phase=self.phases[0], gravity=self.gravity)
            amplitudes = amplitudes * (gamma / (self.acceleration_bound / self.gravity))
        elif amplitude is not None:
            amplitudes = amplitudes * (check_range("amplitude", amplitude, 0.0) / amplitudes[0])
        return Harmonics(amplitudes, frequency, self.harmonics, self.phases, gravity=self.gravity)

    def __eq__(self, other):
        return type(other) is Harmonics and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    def _key(self):
        return (tuple(self.amplitudes.tolist()), self.frequency, self.harmonics, self.phases, self.gravity)

    def __reduce__(self):
        return _rebuild_harmonics, self._key()

    def __repr__(self):
        if self.is_sinusoid:
            return (
                f"sinusoid(amplitude={float(self.amplitudes[0])!r}, frequency={self.frequency!r}, "
                f"phase={self.phases[0]!r}; Gamma={self.gamma:.6g})"
            )
        return f"Harmonics(amplitudes={self.amplitudes.tolist()!r}, frequency={self.frequency!r}, harmonics={self.harmonics!r})"


def sinusoid(*, frequency, amplitude=None, gamma=None, phase=0.0, gravity=GRAVITY):
    """``x_p = A sin(2 pi f t + phase)`` from (amplitude [m], frequency [Hz]) or (gamma, frequency).

    Gamma = A omega^2 / g may be below 1 (a ball at rest then never leaves the paddle: REST).

    >>> round(sinusoid(gamma=2.0, frequency=10.0).amplitude, 9)
    0.004969804
    """
    if (amplitude is None) == (gamma is None):
        raise BasinAtlasError(
            f"amplitude={amplitude!r}, gamma={gamma!r}: give exactly one of amplitude [m] or gamma (A omega^2 / g)"
        )
    frequency = check_range("frequency", frequency, 0.0, hint=" Hz; the frequency must be finite and > 0")
    if gamma is not None:
        gamma = check_range("gamma", gamma, 0.0, hint="; Gamma = A omega^2 / g must be finite and > 0")
        amplitude = gamma / gamma_of(1.0, frequency, gravity)
    amplitude = check_range("amplitude", amplitude, 0.0, hint=" m; the amplitude must be finite and > 0")
    phase = check_range("phase", phase)  # named as the caller named it, before Harmonics calls it phases
    excitation = Harmonics([amplitude], frequency, [1], [phase], gravity=gravity)
    if gamma is not None:
        excitation.gamma = gamma  # the value asked for, not its round trip through A (which may differ by an ulp)
    return excitation


def _rebuild_harmonics(amplitudes, frequency, harmonics, phases, gravity):
    """Unpickle a :class:`Harmonics` through its validating constructor."""
    return Harmonics(list(amplitudes), frequency, list(harmonics), list(phases), gravity=gravity)


# Convenience attribute of a sinusoid: its one amplitude [m].
Harmonics.amplitude = property(lambda self: float(self.amplitudes[0]), doc="A [m] of the fundamental (first term).")


class PiecewiseExcitation:
    """An explicit periodic piecewise parabola: ``durations`` [s] > 0 and ``accelerations`` [m/s^2].

    Position and velocity are continuous by construction; the cycle must close (end state equal
    to the start, 1e-9), else the pieces are refused naming the mismatch.  Attributes: ``trajectory``
    (periodic, starting at t = 0), ``period`` [s].
    """

    def __init__(self, durations, accelerations, start_position=0.0, start_velocity=0.0, *, gravity=GRAVITY):
        self.trajectory = Trajectory(
            durations, accelerations, start_position, start_velocity, 0.0, periodic=True, name="excitation pieces"
        )
        self.period = self.trajectory.period
        self.frequency = 1.0 / self.period
        self.gravity = check_range("gravity", gravity, 0.0)
        table = self.trajectory.table
        self.max_position = self.trajectory.max_position  # [m], the highest point of the cycle
        # |v_p| is piecewise linear: its largest value is at a piece end.
        ends = table[:, 3] + table[:, 4] * table[:, 1]
        self.velocity_bound = float(max(np.max(np.abs(table[:, 3])), np.max(np.abs(ends))))  # [m/s]
        self.acceleration_bound = float(np.max(np.abs(table[:, 4])))  # [m/s^2]
        self.min_position = float(min(_piece_min(row) for row in table))  # [m], the lowest point of the cycle
        self.gamma = self.acceleration_bound / self.gravity  # the peak acceleration in g, as for a sinusoid

    def kernel_args(self):
        """``(table, n_prefix, period, max_position)`` for ``kernels.piecewise`` (``kernels.simulate``'s form)."""
        return self.trajectory.kernel_args()

    def replace(self, *, gamma):
        """The same pieces scaled so that their peak acceleration is ``gamma`` g (the durations stay).

        Accelerations, start position and start velocity scale together, so the cycle still closes.
        """
        gamma = check_range("gamma", gamma, 0.0, hint="; Gamma = max |a_i| / g must be finite and > 0")
        scale = gamma / self.gamma
        trajectory = self.trajectory
        return PiecewiseExcitation(trajectory.durations, np.asarray(trajectory.accelerations) * scale,
                                   trajectory.start_position * scale, trajectory.start_velocity * scale,
                                   gravity=self.gravity)  # fmt: skip

    def state(self, t):
        """Paddle position [m], velocity [m/s] and acceleration [m/s^2] at ``t`` [s] (scalar)."""
        return self.trajectory.state(t)

    def __eq__(self, other):
        return (type(other) is PiecewiseExcitation and np.array_equal(self.trajectory.table, other.trajectory.table)
                and self.gravity == other.gravity)

    def __hash__(self):
        return hash(self.trajectory.table.tobytes())

    def __repr__(self):
        return f"PiecewiseExcitation(pieces={self.trajectory.n_pieces}, period={self.period!r})"


def _piece_min(row):
    """The lowest position [m] on one piece (T_START, DURATION, X_START, V_START, ACCEL): an end or the vertex."""
    _, duration, x, v, a = row
    low = min(x, x + v * duration + 0.5 * a * duration * duration)
    if a > 0.0 and 0.0 < -v / a < duration:
        low = min(low, x - 0.5 * v * v / a)
    return low


def piecewise_excitation(durations, accelerations, start_position=0.0, start_velocity=0.0, *, gravity=GRAVITY):
    """:class:`PiecewiseExcitation` (checked: finite pieces, durations > 0, a closing cycle)."""
    return PiecewiseExcitation(durations, accelerations, start_position, start_velocity, gravity=gravity)


#: Keys of an ``[excitation]`` section, per kind (``kind`` itself is always allowed).
EXCITATION_KEYS = {
    "sinusoid": ("gamma", "amplitude", "frequency", "phase"),
    "harmonics": ("amplitudes", "harmonics", "phases", "frequency"),
    "piecewise": ("durations", "accelerations", "start_position", "start_velocity"),
}


def excitation_from_mapping(section, gravity=GRAVITY, source="[excitation]"):
    """The excitation an ``[excitation]`` mapping describes (MODEL.md 10), every key checked.

    ``kind = "sinusoid"`` takes ``frequency`` [Hz] and ``gamma`` or ``amplitude`` [m] (and ``phase``
    [rad]); ``"harmonics"`` takes ``amplitudes`` [m], ``harmonics`` (integers), ``phases`` [rad] and
    ``frequency``; ``"piecewise"`` takes ``durations`` [s], ``accelerations`` [m/s^2] and optionally
    ``start_position`` [m] and ``start_velocity`` [m/s].  Unknown keys are refused, naming the valid ones.

    >>> round(excitation_from_mapping({"kind": "sinusoid", "gamma": 2.0, "frequency": 10.0}).gamma, 12)
    2.0
    """
    if not isinstance(section, dict):
        raise BasinAtlasError(f"{source} must be a table of keys; got {short_repr(section)}")
    kind = section.get("kind", "sinusoid")
    if kind not in EXCITATION_KINDS:
        raise BasinAtlasError(f"{source} kind={kind!r} is not an excitation kind; valid kinds are {list(EXCITATION_KINDS)}")
    unknown = sorted(set(section) - {"kind", *EXCITATION_KEYS[kind]})
    if unknown:
        raise BasinAtlasError(
            f"{source} has unknown key(s) {unknown} for kind={kind!r}; valid keys are {['kind', *EXCITATION_KEYS[kind]]}"
        )
    if "frequency" not in section and kind != "piecewise":
        raise BasinAtlasError(f"{source} kind={kind!r} needs frequency [Hz] (finite, > 0)")
    if kind == "sinusoid":
        return sinusoid(frequency=section["frequency"], amplitude=section.get("amplitude"), gamma=section.get("gamma"),
                        phase=section.get("phase", 0.0), gravity=gravity)  # fmt: skip
    if kind == "harmonics":
        if "amplitudes" not in section:
            raise BasinAtlasError(f"{source} kind='harmonics' needs amplitudes [m] (a list, each > 0)")
        return Harmonics(section["amplitudes"], section["frequency"], section.get("harmonics"), section.get("phases"),
                         gravity=gravity)  # fmt: skip
    for key in ("durations", "accelerations"):
        if key not in section:
            raise BasinAtlasError(f"{source} kind='piecewise' needs {key} (a list, one per piece)")
    return piecewise_excitation(section["durations"], section["accelerations"], section.get("start_position", 0.0),
                                section.get("start_velocity", 0.0), gravity=gravity)  # fmt: skip
