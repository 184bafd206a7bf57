"""A certificate of a stable orbit's trapping region (MODEL.md section 9), as the atlas stores it.

Kept apart from the prover (:mod:`kernels.certify`), which loads the kernels, so that reading stored
certificates (:func:`atlas.schema.stored_certificates`) imports nothing heavy.
"""

from typing import NamedTuple

#: What each classification mode (``SimulationSettings.classification``, the atlas attribute) means, as
#: ``basin-atlas info`` and the data card say it.
CLASSIFICATION_MEANINGS = {
    "model": "MODEL.md section 4 exactly: an orbit is declared when the last 2l impact pairs repeat within tol",
    "certified": "MODEL.md section 4, plus certified early decisions (section 9): a ball is also declared at its "
                 "first impact inside a proven trapping region of a stable orbit",
}

#: Certificate status codes (stored in the atlas's ``orbit_certificate_status``).
NOT_CERTIFIED, PROVEN, FAILED = 0, 1, 2
STATUS_NAMES = {NOT_CERTIFIED: "not_certified", PROVEN: "proven", FAILED: "failed"}


class Certificate(NamedTuple):
    """A trapping region of one fixed point of an orbit's l-impact return map.

    Attributes:
        orbit: the orbit family (:data:`kernels.labels.ORBIT_FAMILIES`): ``"P11"``, ``"P12"`` (P12A/B share
            it), ``"P13"`` or ``"P21"``.
        l, k: impacts and paddle periods per cycle.  impact: which impact of the cycle (0..l-1).
        center_time: s* [s], impact time in the phase-0 frame of the stabilizing trajectory.
        center_velocity: w* [m/s], post-impact ball velocity.
        shape: C, 2x2 row-major tuple of floats [[1/s, s/m], ...]: the region is |C (z - z*)| <= radius.
        radius: r (dimensionless); 0 when nothing was proven.
        rho: proven Lipschitz bound of the return map on the region in the C-norm (for l > 1 the
            product of the flights' bounds along the chain of ellipses, see :mod:`kernels.certify`).
        defect: proven bound of |C (F(z*) - z*)|.
        status: PROVEN or FAILED.
        agreement: proven bound that makes the region's label MODEL.md section 4's wherever section 4
            decides (:func:`kernels.certify.prove`): for l = 1 the bound q < 1 of
            |lag-1 deviation|_inf <= q |lag-2 deviation|_inf over the region; 0 for l = 2 (no lag-1 pair
            passes there); NaN when not recorded (a certificate read back from an atlas).
    """

    orbit: str
    l: int
    k: int
    impact: int
    center_time: float
    center_velocity: float
    shape: tuple
    radius: float
    rho: float
    defect: float
    status: int
    agreement: float = float("nan")
