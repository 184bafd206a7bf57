"""Pattern vocabulary shared by the online planner and the batch planner: orbit names, patterns, assignments."""

import itertools

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.labels import LABEL_CODES, LABEL_NAMES, ORBIT_NAMES, P13_UNION, P13_UNION_NAME

__all__ = ["MAX_BALLS", "PATTERN_ORBITS", "assignments", "find_assignment", "orbit_name", "parse_pattern"]

#: Orbit names a pattern may hold: the catalogue orbits with the three P13 phases merged into "P13"
#: (their union, as in the thesis), in catalogue order.
PATTERN_ORBITS = tuple(dict.fromkeys(P13_UNION_NAME if LABEL_CODES[name] in P13_UNION else name for name in ORBIT_NAMES))
MAX_BALLS = 4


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
