"""What an [excitation] atlas (MODEL.md 10) stores beyond the generic schema: its catalogue and root attributes.

The generic parts (``label``, ``steps``, ``margin``, the coordinates) are :mod:`atlas.schema`'s,
with the atlas's own dimensions, e.g. ``("restitution", "gamma", "phase", "x", "v")``, and its
own ``orbit`` dimension: one entry per phase copy of every orbit branch that is stable somewhere
in the sweep (``kernels.orbit_search.sweep_branches``), its code the label the tiles give it in
every slice. The per-slice catalogue variables carry the parameter dimensions and are NaN (and
``orbit_stable`` 0, ``orbit_exists`` 0) in a slice where the branch does not exist.

>>> variables = branch_catalogue_variables([], [], ("restitution", "gamma"), (1, 1))
>>> variables["orbit_code"][1].shape, variables["orbit_impact_time"][0]
((0,), ('orbit', 'impact', 'restitution', 'gamma'))
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..kernels.errors import BasinAtlasError

__all__ = ["BRANCH_CATALOGUE_VARIABLES", "EXCITATION_STATE_FRAME", "branch_catalogue_variables", "excitation_attributes",
           "orbit_meaning", "stored_excitation"]

#: Where an [excitation] atlas's state (x, v) is measured from (the data card's and the C header's words).
EXCITATION_STATE_FRAME = ("x [m] is the ball's position in the lab frame, the paddle's mean position being x = 0 (the "
                          "paddle moves as x_p(t) = sum_j A_j sin(n_j 2 pi f t + phi_j)); v [m/s] is the ball's "
                          "velocity, positive upward. Both are taken at the initial instant t0 = phase T.")


def orbit_meaning(name: str) -> str:
    """What an [excitation] atlas's orbit label means, in words (for a data card or a C header)."""
    return (f"{name}: the orbit branch {name} of the excitation's own catalogue (found by Newton on the exact "
            "impact map, one code = one branch in every slice of the sweep; MODEL.md 10)")

#: Catalogue variables of an [excitation] atlas: name -> (dims before the parameter dims, long_name, units).
BRANCH_CATALOGUE_VARIABLES: dict[str, tuple[tuple[str, ...], str, str | None]] = {
    "orbit_code": (("orbit",), "label code of the orbit branch", None),
    "orbit_l": (("orbit",), "impacts per repetition l of the P_l^k orbit", "1"),
    "orbit_k": (("orbit",), "paddle periods per repetition k of the P_l^k orbit", "1"),
    "orbit_phase_index": (("orbit",), "phase copy of the orbit among its shifts by whole periods (A=0, B=1, ...)", "1"),
    "orbit_impact_time": (("orbit", "impact"), "fixed-point impact time modulo k T (the copy's)", "s"),
    "orbit_impact_position": (("orbit", "impact"), "fixed-point impact position", "m"),
    "orbit_impact_velocity": (("orbit", "impact"), "fixed-point pre-impact ball velocity", "m s-1"),
    "orbit_apex_height": (("orbit", "impact"), "apex height of the flight after each impact", "m"),
    "orbit_eigenvalue_modulus": (("orbit",), "largest eigenvalue modulus of the return map", "1"),
    "orbit_stable": (("orbit",), "1 if the orbit exists and is locally stable in the slice", None),
    "orbit_exists": (("orbit",), "1 if Newton and continuation found the branch in the slice", None),
}


def branch_catalogue_variables(branches: Sequence[Any], path: Sequence[tuple[int, ...]],
                               parameter_dims: Sequence[str], axis_lengths: Sequence[int]
                               ) -> dict[str, tuple[tuple[str, ...], np.ndarray, dict]]:
    """The catalogue variables (name -> ``(dims, values, attrs)``) of an [excitation] atlas's branches.

    Args:
        branches: ``kernels.orbit_search.sweep_branches`` of the sweep, its slices in ``path`` order.
        path: the parameter index (into ``axis_lengths``) of each slice the branches were followed through.
        parameter_dims: the atlas's parameter dimensions; ``axis_lengths`` their lengths.

    A branch stable nowhere has no code and no entry (a ball never gets its label).
    """
    axis_lengths = tuple(axis_lengths)
    if len(path) != int(np.prod(axis_lengths, dtype=np.int64)) and branches:
        raise BasinAtlasError(f"path has {len(path)} slices; the axes {tuple(parameter_dims)} hold {axis_lengths}")
    entries = [(branch, p) for branch in branches for p in range(len(branch.codes))]
    impacts = max((branch.l for branch, _ in entries), default=1)
    n = len(entries)
    fixed = {name: np.zeros(n, dtype=np.int8) for name in ("orbit_code", "orbit_l", "orbit_k", "orbit_phase_index")}
    per_impact = {name: np.full((n, impacts, *axis_lengths), np.nan) for name in (
        "orbit_impact_time", "orbit_impact_position", "orbit_impact_velocity", "orbit_apex_height")}
    modulus = np.full((n, *axis_lengths), np.nan)
    flags = {name: np.zeros((n, *axis_lengths), dtype=np.int8) for name in ("orbit_stable", "orbit_exists")}
    for row, (branch, p) in enumerate(entries):
        fixed["orbit_code"][row], fixed["orbit_l"][row], fixed["orbit_k"][row] = branch.codes[p], branch.l, branch.k
        fixed["orbit_phase_index"][row] = p
        for position, index in enumerate(path):
            orbit = branch.orbits[position]
            if orbit is None:
                continue
            at = (row, slice(0, branch.l), *index)
            copies = branch.copies[position]
            per_impact["orbit_impact_time"][at] = copies[min(p, len(copies) - 1)]
            per_impact["orbit_impact_position"][at] = orbit.impact_positions
            per_impact["orbit_impact_velocity"][at] = orbit.v_pre
            per_impact["orbit_apex_height"][at] = orbit.apex_heights
            modulus[(row, *index)] = orbit.eigenvalue_modulus
            flags["orbit_stable"][(row, *index)] = bool(orbit.stable)
            flags["orbit_exists"][(row, *index)] = 1
    arrays = {**fixed, **per_impact, "orbit_eigenvalue_modulus": modulus, **flags}
    variables = {}
    for name, (lead, long_name, units) in BRANCH_CATALOGUE_VARIABLES.items():
        dims = lead if lead == ("orbit",) and name in fixed else (*lead, *parameter_dims)
        attrs = {"long_name": long_name, **({"units": units} if units else {})}
        if name in flags:
            attrs.update(flag_values=[0, 1], flag_meanings="no yes" if name == "orbit_exists" else "unstable stable")
        variables[name] = (dims, arrays[name], attrs)
    return variables


def excitation_attributes(table: Sequence[tuple[str, Any]], paddle: Any) -> dict[str, Any]:
    """Root attributes recording an atlas's excitation: its spec keys (``excitation_*``) and derived values.

    ``table``: the canonical ``[excitation]`` (key, value) pairs; ``paddle``: its
    ``kernels.excitation.Harmonics`` at the spec's base values.
    """
    attrs: dict[str, Any] = {f"excitation_{key}": (list(value) if isinstance(value, (list, tuple)) else value)
                             for key, value in table}
    attrs["summary"] = ("Basins of attraction of the periodic orbits of a ball bouncing on a periodically vibrated "
                        "paddle (the classical vibrated ball, MODEL.md section 10), on a grid of ball states (x, v) at "
                        "the initial instant, per paddle phase, restitution and peak paddle acceleration Gamma; the "
                        "orbits are the excitation's own branches, found by Newton and matched by continuation.")
    if dict(table).get("kind") == "piecewise":
        attrs.update(excitation_period_s=float(paddle.period), excitation_frequency_hz=float(paddle.frequency),
                     excitation_pieces=int(paddle.trajectory.n_pieces),
                     excitation_model="x_p(t): the explicit periodic pieces, x_p = x_i + v_i (t - t_i) + a_i (t - t_i)^2 / 2 "
                                      "on piece i (MODEL.md 10); Gamma = max |a_i| / g; the phase axis is the paddle "
                                      "phase t0 / T of the initial state")
        return attrs
    attrs.update(excitation_period_s=float(paddle.period), excitation_amplitudes_m=paddle.amplitudes.tolist(),
                 excitation_harmonics=list(paddle.harmonics), excitation_phases_rad=list(paddle.phases),
                 excitation_frequency_hz=float(paddle.frequency),
                 excitation_model="x_p(t) = sum_j A_j sin(n_j 2 pi f t + phi_j) (MODEL.md 10); Gamma = A omega^2 / g; "
                                  "the phase axis is the paddle phase t0 / T of the initial state")
    return attrs


def stored_excitation(attrs: Mapping[str, Any]) -> dict[str, Any] | None:
    """The ``[excitation]`` keys an atlas's root attributes record, or None for a thesis atlas."""
    table = {key[len("excitation_"):]: value for key, value in attrs.items()
             if key.startswith("excitation_") and key[len("excitation_"):] in ("kind", "gamma", "amplitude",
                                                                            "frequency", "phase", "amplitudes",
                                                                            "harmonics", "phases", "durations",
                                                                            "accelerations", "start_position",
                                                                            "start_velocity")}
    return table or None
