"""The classifiers' options of a query (WAA's alpha, CA's thickness d, the margin radius) and method names.

The one home of their defaults and validation; :mod:`atlas.atlas_slice` hands them to the kernels.
"""

import collections.abc
import dataclasses

from ..kernels.errors import BasinAtlasError
from ..kernels.interpolate import MAX_MARGIN, METHOD_IDS
from ..kernels.params import check_int, check_range

#: Largest margin radius a query may ask: it needs margins of radius + 1 <= 127 (int8).
MAX_RADIUS = MAX_MARGIN - 1


#: Default CA thickness d as a fraction of a cell's diagonal.  Chosen with the reliability study on
#: the reference atlas (200 trials, atlas.evaluation): d = 0.5 diag made CA less reliable than NNA
#: for every orbit; 0.25 diag puts it between NNA and WAA, as in thesis Table 3.1.
CA_THICKNESS_FRACTION = 0.25


@dataclasses.dataclass(frozen=True)
class QueryOptions:
    """The classifiers' options, validated on construction: the one home of their defaults.

    Attributes:
        alpha: WAA threshold in [0, 1]; a state is a member when A(u) > alpha (the thesis uses 0.8-0.9).
        d: CA thickness (> 0) in the units of (x [m], v [m/s]), or None for
            :data:`CA_THICKNESS_FRACTION` of a cell's diagonal (see :meth:`thickness`).
        radius: margin radius in cells, an integer in [0, 126]; radius 1 equals RA's membership.

    Raises:
        BasinAtlasError: naming the option, its value and the valid range.

    >>> QueryOptions(alpha=0.9).thickness(cell_diagonal=0.04)
    0.01
    """

    alpha: float = 0.85
    d: float | None = None
    radius: int = 1

    def __post_init__(self):
        # Keep the validated values (float, float or None, int), so equal options compare equal.
        set_ = object.__setattr__
        set_(self, "alpha", check_range("alpha", self.alpha, 0.0, 1.0, low_open=False, high_open=False))
        if self.d is not None:
            set_(self, "d", check_range("d", self.d, 0.0, hint="; d is CA's thickness in the units of (x [m], v [m/s])"))
        set_(self, "radius", check_int("radius", self.radius, 0, MAX_RADIUS))

    def thickness(self, cell_diagonal):
        """CA's thickness on a grid whose cells have this diagonal: ``d``, or the default fraction of the diagonal."""
        return CA_THICKNESS_FRACTION * cell_diagonal if self.d is None else self.d


#: The options of every query that is given none.
DEFAULT_OPTIONS = QueryOptions()


def query_options(options):
    """``options`` as a :class:`QueryOptions`: ``None`` gives :data:`DEFAULT_OPTIONS`; a mapping is its fields.

    >>> query_options({"alpha": 0.9}) == QueryOptions(alpha=0.9)
    True
    """
    if options is None:
        return DEFAULT_OPTIONS
    if isinstance(options, QueryOptions):
        return options
    if isinstance(options, collections.abc.Mapping):
        unknown = sorted(set(options) - {field.name for field in dataclasses.fields(QueryOptions)})
        if unknown:
            raise BasinAtlasError(f"options has unknown key(s) {unknown}; valid keys are ['alpha', 'd', 'radius']")
        return QueryOptions(**options)
    raise BasinAtlasError(f"options={options!r} is not a QueryOptions or a mapping of alpha, d and radius")


def check_method(method):
    """The kernel id (:data:`kernels.interpolate.METHOD_IDS`) of a method name, case-insensitive.

    >>> check_method("WAA") == METHOD_IDS["waa"]
    True
    """
    method_id = METHOD_IDS.get(method.lower()) if isinstance(method, str) else None
    if method_id is None:
        raise BasinAtlasError(f"method={method!r} is not a known method; valid methods are {sorted(METHOD_IDS)}")
    return method_id
