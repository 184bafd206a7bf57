"""Validated parameter bundles of the model (MODEL.md) and of the simulation (MODEL.md section 3).

These are the boundary where names and units become numbers: everything below them
(the numba kernels) takes plain floats and arrays and trusts them.
"""

import math
import numbers

import numpy as np

from .errors import BasinAtlasError

GRAVITY = 9.81
#: Default coefficient of restitution e (MODEL.md section 1).
DEFAULT_RESTITUTION = 0.8
#: Default rest interval [s]: two impacts closer than this mean the ball rests (MODEL.md section 3).
DEFAULT_REST_INTERVAL = 1e-3
#: Classification modes: MODEL.md section 4 exactly, or with certified early decisions (section 9).
CLASSIFICATIONS = ("model", "certified")


def check_finite(name, value):
    """Return ``float(value)``; raise ``BasinAtlasError`` naming ``name`` if it is not a finite real.

    Strict: a real number (a Python or numpy int or float, or a 0-d real array), never a bool, a
    string or a complex number, which ``float()`` would silently accept or crash on.  An integer
    too large for a float (``10**400``) is refused as not finite.
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise BasinAtlasError(
            f"{name}={short_repr(value)} is not a real number (got {type(value).__name__}); expected a finite float"
        )
    try:
        number = float(value)
    except (OverflowError, TypeError, ValueError):
        raise BasinAtlasError(f"{name}={short_repr(value)} is too large for a float; expected a finite float") from None
    if not math.isfinite(number):
        raise BasinAtlasError(f"{name}={value!r} is not finite; expected a finite float")
    return number


def short_repr(value, limit=80):
    """``repr(value)``, shortened to ``limit`` characters (a 400-digit integer stays readable)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit // 2]}...{text[-limit // 4:]} ({len(text)} characters)"


def check_range(name, value, low=None, high=None, *, low_open=True, high_open=True, hint=""):
    """Check that ``value`` is finite and inside the interval; return it as a float.

    The interval is ``(low, high)`` by default; ``low_open=False`` or ``high_open=False`` closes an end.
    """
    number = check_finite(name, value)
    too_low = low is not None and (number <= low if low_open else number < low)
    too_high = high is not None and (number >= high if high_open else number > high)
    if too_low or too_high:
        left = "(" if low_open else "["
        right = ")" if high_open else "]"
        lo = "-inf" if low is None else repr(low)
        hi = "inf" if high is None else repr(high)
        raise BasinAtlasError(f"{name}={value!r} is outside the valid range {left}{lo}, {hi}{right}{hint}")
    return number


def check_int(name, value, low, high=None):
    """Check that ``value`` is an integer in ``[low, high]``; return it as an ``int``.

    An ``int``, a numpy integer or a 0-d integer array; never a bool, a float or a longer array.
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise BasinAtlasError(f"{name}={short_repr(value)} is not an integer (got {type(value).__name__})")
    number = int(value)
    if number < low or (high is not None and number > high):
        raise BasinAtlasError(
            f"{name}={short_repr(value)} is outside the valid range [{low}, {'inf' if high is None else high}]"
        )
    return number


def real_array(name, values):
    """``values`` as a contiguous float64 array, refusing anything that is not an array of real numbers."""
    try:
        array = np.asarray(values)
    except (TypeError, ValueError) as error:  # ragged nested lists
        raise BasinAtlasError(f"{name}={short_repr(values)} is not an array of real numbers ({error})") from None
    if array.dtype.kind not in "iuf":
        raise BasinAtlasError(
            f"{name}={short_repr(values)} is not an array of real numbers (dtype {array.dtype}); "
            "give ints or floats"
        )
    array = np.asarray(array, dtype=np.float64)  # keeps a 0-d array 0-d (ascontiguousarray would not)
    return array if array.flags.c_contiguous else np.ascontiguousarray(array)


class _Bundle:
    """An immutable, validated, hashable bundle of named numbers (the subclasses' ``__slots__``)."""

    __slots__ = ()

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is immutable; use .replace(...)")

    def replace(self, **changes):
        """A copy with some fields changed (and validated again)."""
        return type(self)(**{**self.as_dict(), **changes})

    def as_dict(self):
        return {name: getattr(self, name) for name in self.__slots__}

    def __reduce__(self):
        # Immutable with __slots__: pickle (dask, multiprocessing) through the validating constructor.
        return _rebuild, (type(self), self.as_dict())

    def __eq__(self, other):
        return type(other) is type(self) and self.as_dict() == other.as_dict()

    def __hash__(self):
        return hash(tuple(self.as_dict().values()))

    def __repr__(self):
        return f"{type(self).__name__}(" + ", ".join(f"{k}={v!r}" for k, v in self.as_dict().items()) + ")"


class ModelParameters(_Bundle):
    """Physical parameters of ball, stabilizing design, chaos stroke and transfer, in SI units.

    Attributes:
        gravity: g [m/s^2], > 0.
        restitution: e, coefficient of restitution, in (0, 1).
        apex_height: h1 [m], apex of the P11 orbit above the nominal impact, > 0.
        impact_acceleration: a_p [m/s^2], paddle acceleration on the impact piece, < 0.
        start_velocity_factor: c, the impact piece starts at c times the nominal impact velocity, > 1.
        stroke: A [m], amplitude of the chaos stroke, > 0.
        chaos_acceleration: a_c [m/s^2], > 0.
        transition_acceleration: a_t [m/s^2], bound of the time-optimal transfers, > 0.
        design_restitution: e_design, the restitution the stabilizing design is made for (its v1),
            in (0, 1); ``None`` (default) means the ball's ``restitution`` (design and ball move
            together).  Pinned, ``restitution`` is the ball's own e_ball (MODEL.md 2.1).

    >>> ModelParameters(restitution=0.75).restitution
    0.75
    >>> ModelParameters(restitution=0.79, design_restitution=0.8).stabilizing_restitution
    0.8
    """

    __slots__ = (
        "gravity",
        "restitution",
        "apex_height",
        "impact_acceleration",
        "start_velocity_factor",
        "stroke",
        "chaos_acceleration",
        "transition_acceleration",
        "design_restitution",
    )

    def __init__(
        self,
        *,
        gravity=GRAVITY,
        restitution=DEFAULT_RESTITUTION,
        apex_height=0.1,
        impact_acceleration=-GRAVITY / 2,
        start_velocity_factor=3.5,
        stroke=0.03,
        chaos_acceleration=2 * GRAVITY,
        transition_acceleration=2 * GRAVITY,
        design_restitution=None,
    ):
        set_ = object.__setattr__
        set_(self, "gravity", check_range("gravity", gravity, 0.0))
        set_(self, "restitution", check_range("restitution", restitution, 0.0, 1.0))
        set_(self, "apex_height", check_range("apex_height", apex_height, 0.0))
        set_(
            self,
            "impact_acceleration",
            check_range(
                "impact_acceleration",
                impact_acceleration,
                None,
                0.0,
                hint="; the stabilizing design needs a negative paddle acceleration at impact",
            ),
        )
        set_(self, "start_velocity_factor", check_range("start_velocity_factor", start_velocity_factor, 1.0))
        set_(self, "stroke", check_range("stroke", stroke, 0.0))
        set_(self, "chaos_acceleration", check_range("chaos_acceleration", chaos_acceleration, 0.0))
        set_(self, "transition_acceleration", check_range("transition_acceleration", transition_acceleration, 0.0))
        set_(self, "design_restitution", None if design_restitution is None
             else check_range("design_restitution", design_restitution, 0.0, 1.0))

    @property
    def stabilizing_restitution(self):
        """The design restitution e_design: the one the stabilizing design's v1 uses (the ball's unless pinned)."""
        return self.restitution if self.design_restitution is None else self.design_restitution



class SimulationSettings(_Bundle):
    """Settings of one ball simulation (MODEL.md section 3).

    Attributes:
        max_impacts: impact budget; a ball unclassified after it is UNRESOLVED. In [1, 32767].
        rest_interval: [s] two consecutive impacts closer than this mean REST. >= 0.
        height_limit: [m] a flight whose apex exceeds it is TOO_HIGH; also h_max of the set R. > 0.
        orbit_tolerance: relative tolerance of the periodic-orbit test, in (0, 1).
        classification: ``"model"`` (MODEL.md section 4 exactly, the default) or ``"certified"``
            (also decide at the first impact inside a proven trapping region, MODEL.md section 9).
    """

    __slots__ = ("max_impacts", "rest_interval", "height_limit", "orbit_tolerance", "classification")

    def __init__(self, *, max_impacts=100, rest_interval=DEFAULT_REST_INTERVAL, height_limit=2.0, orbit_tolerance=1e-5,
                 classification="model"):
        set_ = object.__setattr__
        # steps is stored as int16, so the budget must fit.
        set_(self, "max_impacts", check_int("max_impacts", max_impacts, 1, 32767))
        set_(self, "rest_interval", check_range("rest_interval", rest_interval, 0.0, low_open=False))
        set_(self, "height_limit", check_range("height_limit", height_limit, 0.0))
        set_(self, "orbit_tolerance", check_range("orbit_tolerance", orbit_tolerance, 0.0, 1.0))
        if not isinstance(classification, str) or classification not in CLASSIFICATIONS:
            raise BasinAtlasError(f"classification={classification!r} is not valid; valid modes are {list(CLASSIFICATIONS)}")
        set_(self, "classification", classification)

    def kernel_args(self):
        """``(max_impacts, rest_interval, height_limit, orbit_tolerance)`` for the numba kernels."""
        return self.max_impacts, self.rest_interval, self.height_limit, self.orbit_tolerance



def _rebuild(cls, fields):
    """Unpickle an immutable parameter bundle."""
    return cls(**fields)
