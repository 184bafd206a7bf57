"""Numba kernels of basin-atlas: trajectories, the exact impact solver, simulation and classification.

Imports numpy, numba and math only (plus the standard library); no I/O, no dask, no xarray.
"""

from .labels import FLAG_MEANINGS, FLAG_VALUES, LABEL_CODES, LABEL_NAMES, ORBIT_NAMES, QUERY_ORBITS, orbit_codes
from .params import ModelParameters, SimulationSettings
from .trajectory import Trajectory
from .designs import (
    CHAOS_BOTTOM_PHASE,
    StabilizingDesign,
    SwitchedPaddle,
    chaos_paddle,
    chaos_trajectory,
    stabilizing_design,
    switched_paddle,
    transfer_trajectory,
)
from .tile import classify_states, default_grid, simulate_tile
from .balls import BallStates, ImpactSequence, impact_sequence
from .catalogue import OrbitInfo, impact_map, orbit_catalogue
from .fingerprint import kernels_fingerprint

__all__ = [
    "BallStates",
    "ImpactSequence",
    "OrbitInfo",
    "classify_states",
    "default_grid",
    "impact_map",
    "impact_sequence",
    "kernels_fingerprint",
    "orbit_catalogue",
    "simulate_tile",
    "CHAOS_BOTTOM_PHASE",
    "FLAG_MEANINGS",
    "FLAG_VALUES",
    "LABEL_CODES",
    "LABEL_NAMES",
    "ORBIT_NAMES",
    "QUERY_ORBITS",
    "ModelParameters",
    "SimulationSettings",
    "StabilizingDesign",
    "SwitchedPaddle",
    "Trajectory",
    "chaos_paddle",
    "chaos_trajectory",
    "orbit_codes",
    "stabilizing_design",
    "switched_paddle",
    "transfer_trajectory",
]

# Interpolation classifiers and the robust margin (MODEL.md section 6).
from .interpolate import (
    METHOD_IDS,
    basin_margin,
    classify_batch,
    classify_one,
    membership_table,
    predict_batch,
    predict_one,
)

__all__ += [
    "METHOD_IDS",
    "basin_margin",
    "classify_batch",
    "classify_one",
    "membership_table",
    "predict_batch",
    "predict_one",
]

# The chaos stroke's impact map: exact Jacobian, Lyapunov exponents, bottom-point states, Proposition 1.
from .chaos import BottomPointStates, LyapunovEstimate, bottom_point_states, height_bound, impact_step, lyapunov_exponents

__all__ += ["BottomPointStates", "LyapunovEstimate", "bottom_point_states", "height_bound", "impact_step", "lyapunov_exponents"]
