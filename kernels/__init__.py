"""Numba kernels of basin-atlas: trajectories, the exact impact solver, simulation and classification.

Imports numpy, numba and math only (plus the standard library); no I/O, no dask, no xarray.

Every name is imported on first use (:mod:`.lazy`).
"""

from .lazy import attach

#: Public name -> (module, attribute).
_LAZY = {
    "BallStates": ("balls", "BallStates"),
    "ImpactSequence": ("balls", "ImpactSequence"),
    "impact_sequence": ("balls", "impact_sequence"),
    "OrbitInfo": ("catalogue", "OrbitInfo"),
    "impact_map": ("catalogue", "impact_map"),
    "orbit_catalogue": ("catalogue", "orbit_catalogue"),
    "Certificate": ("certificate", "Certificate"),
    "check_certificate": ("certify", "check_certificate"),
    "orbit_certificates": ("certify", "orbit_certificates"),
    "CHAOS_BOTTOM_PHASE": ("designs", "CHAOS_BOTTOM_PHASE"),
    "StabilizingDesign": ("designs", "StabilizingDesign"),
    "SwitchedPaddle": ("designs", "SwitchedPaddle"),
    "chaos_paddle": ("designs", "chaos_paddle"),
    "chaos_trajectory": ("designs", "chaos_trajectory"),
    "stabilizing_design": ("designs", "stabilizing_design"),
    "switched_paddle": ("designs", "switched_paddle"),
    "transfer_trajectory": ("designs", "transfer_trajectory"),
    "kernels_fingerprint": ("fingerprint", "kernels_fingerprint"),
    "FLAG_MEANINGS": ("labels", "FLAG_MEANINGS"),
    "FLAG_VALUES": ("labels", "FLAG_VALUES"),
    "LABEL_CODES": ("labels", "LABEL_CODES"),
    "LABEL_NAMES": ("labels", "LABEL_NAMES"),
    "ORBIT_NAMES": ("labels", "ORBIT_NAMES"),
    "QUERY_ORBITS": ("labels", "QUERY_ORBITS"),
    "orbit_codes": ("labels", "orbit_codes"),
    "ModelParameters": ("params", "ModelParameters"),
    "SimulationSettings": ("params", "SimulationSettings"),
    "classify_states": ("states", "classify_states"),
    "default_grid": ("tile", "default_grid"),
    "simulate_tile": ("tile", "simulate_tile"),
    "Trajectory": ("trajectory", "Trajectory"),
    "METHOD_IDS": ("interpolate", "METHOD_IDS"),
    "basin_margin": ("interpolate", "basin_margin"),
    "orbit_margins": ("interpolate", "orbit_margins"),
    "own_basin_margin": ("interpolate", "own_basin_margin"),
    "own_basin_margin_in_bands": ("interpolate", "own_basin_margin_in_bands"),
    "classify_batch": ("interpolate", "classify_batch"),
    "classify_one": ("interpolate", "classify_one"),
    "membership_table": ("interpolate", "membership_table"),
    "predict_batch": ("interpolate", "predict_batch"),
    "predict_one": ("interpolate", "predict_one"),
    "BottomPointStates": ("chaos", "BottomPointStates"),
    "LyapunovEstimate": ("chaos", "LyapunovEstimate"),
    "bottom_point_states": ("chaos", "bottom_point_states"),
    "height_bound": ("chaos", "height_bound"),
    "stability_limit": ("chaos", "stability_limit"),
    "impact_step": ("chaos", "impact_step"),
    "lyapunov_exponents": ("chaos", "lyapunov_exponents"),
    "Branch": ("continuation", "Branch"),
    "FixedPoint": ("continuation", "FixedPoint"),
    "OrbitNotFound": ("continuation", "OrbitNotFound"),
    "continue_orbit": ("continuation", "continue_orbit"),
    "orbit_fixed_point": ("continuation", "orbit_fixed_point"),
    "solve_fixed_point": ("continuation", "solve_fixed_point"),
    "drop_balls": ("feasibility", "drop_balls"),
    "Harmonics": ("excitation", "Harmonics"),
    "find_orbits": ("orbit_search", "find_orbits"),
    "sweep_branches": ("orbit_search", "sweep_branches"),
}

__all__ = sorted(_LAZY)
__getattr__, __dir__ = attach(__name__, _LAZY)
