"""Label codes of the atlas (MODEL.md section 4). They are part of the published dataset."""

from .errors import BasinAtlasError

OUTSIDE = -1
UNRESOLVED = 0
P11 = 1
P12A = 2
P12B = 3
P13A = 4
P13B = 5
P13C = 6
P21 = 7
OTHER = 8
REST = 9
TOO_HIGH = 10

#: code -> name, in code order.
LABEL_NAMES = {
    OUTSIDE: "OUTSIDE",
    UNRESOLVED: "UNRESOLVED",
    P11: "P11",
    P12A: "P12A",
    P12B: "P12B",
    P13A: "P13A",
    P13B: "P13B",
    P13C: "P13C",
    P21: "P21",
    OTHER: "OTHER",
    REST: "REST",
    TOO_HIGH: "TOO_HIGH",
}
#: name -> code.
LABEL_CODES = {name: code for code, name in LABEL_NAMES.items()}

#: The periodic orbits of the atlas's ``orbit`` dimension, in order.
ORBIT_NAMES = ("P11", "P12A", "P12B", "P13A", "P13B", "P13C", "P21")

#: The codes of the three phases of P13, which queries, metrics and figures may merge into one "P13".
P13_UNION = (P13A, P13B, P13C)
#: The name of the P13 union (:data:`P13_UNION`) among query orbits, orbit families, patterns and metric outcomes.
P13_UNION_NAME = "P13"

#: The query orbits in the order of the thesis's figures and tables (Fig. 3.3 panels (a)-(e), Table 3.1).
THESIS_ORBITS = (P13_UNION_NAME, "P12A", "P12B", "P11", "P21")

#: Orbit families, the phases of an orbit merged: P12A/B are one P12, P13A/B/C one P13.
ORBIT_FAMILIES = {"P11": (P11,), "P12": (P12A, P12B), P13_UNION_NAME: P13_UNION, "P21": (P21,)}

#: The label codes that are outcomes of a simulated ball (every code but OUTSIDE), in code order.
OUTCOME_CODES = tuple(code for code in LABEL_NAMES if code != OUTSIDE)
#: The names of :data:`OUTCOME_CODES`, in the same order.
OUTCOME_NAMES = tuple(LABEL_NAMES[code] for code in OUTCOME_CODES)

#: Orbit names a query may ask for: the catalogue orbits plus "P13", the union of the three P13 phases.
QUERY_ORBITS = {
    "P11": (P11,),
    "P12A": (P12A,),
    "P12B": (P12B,),
    "P13A": (P13A,),
    "P13B": (P13B,),
    "P13C": (P13C,),
    P13_UNION_NAME: P13_UNION,
    "P21": (P21,),
}

#: CF flag attributes for the ``label`` variable.
FLAG_VALUES = tuple(LABEL_NAMES)
FLAG_MEANINGS = " ".join(name.lower() for name in LABEL_NAMES.values())


def orbit_codes(orbit):
    """Label codes that count as membership of the query orbit ``orbit`` (e.g. "P13" -> (4, 5, 6)).

    Raises:
        ValueError: if ``orbit`` is not one of :data:`QUERY_ORBITS`.
    """
    try:
        return QUERY_ORBITS[orbit]
    except (KeyError, TypeError):
        raise BasinAtlasError(
            f"orbit={orbit!r} is not a known orbit; valid orbits are {sorted(QUERY_ORBITS)}"
        ) from None


def orbit_family(code):
    """The :data:`ORBIT_FAMILIES` name of an orbit's label code (P12A -> "P12", P21 -> "P21").

    Raises:
        BasinAtlasError: ``code`` is not the code of an orbit (1..7).
    """
    for family, codes in ORBIT_FAMILIES.items():
        if code in codes:
            return family
    raise BasinAtlasError(f"code={code!r} is not an orbit code; orbit codes are {[LABEL_CODES[n] for n in ORBIT_NAMES]}")
