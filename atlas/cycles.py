"""The impacts of a fixed point's cycle on the stabilizing trajectory: times, velocities and apex heights.

A fixed point (:class:`kernels.continuation` ``OrbitPoint``: its first impact time ``time`` [s], post- and
pre-impact velocities ``velocity`` and ``velocity_before`` [m/s], ``l`` impacts per cycle) stands for the ``l``
impacts of its cycle; the feasibility diagram and the impact-piece basins both need every one of them.
"""

from __future__ import annotations

import numpy as np

from ..kernels.chaos import impact_step

__all__ = ["cycle_apexes", "cycle_states", "post_impact_velocities"]


def cycle_states(design, point) -> tuple[np.ndarray, np.ndarray]:
    """(impact times [s] folded into one period of ``design``, pre-impact velocities [m/s]) of the cycle's impacts,
    first impact first."""
    g, e = design.params.gravity, design.params.restitution
    start, xi = design.trajectory.start_time, design.period
    times, befores = [point.time], [point.velocity_before]
    t, v = point.time, point.velocity
    for _ in range(point.l - 1):
        t_next, v_next, _ = impact_step(design.trajectory, t, v, restitution=e, gravity=g)
        before = v - g * (t_next - t)
        t, v = t_next, v_next
        times.append(start + (t - start) % xi)
        befores.append(before)
    return np.array(times), np.array(befores)


def cycle_apexes(design, point) -> tuple[list[float], list[float]]:
    """(absolute apex [m], apex above the impact [m]) of each impact of the cycle of ``point``, first impact first."""
    g, e = design.params.gravity, design.params.restitution
    t, v = point.time, point.velocity
    absolute, above = [], []
    for j in range(point.l):
        x = design.trajectory.state(t)[0]
        rise = v * v / (2 * g) if v > 0 else 0.0
        absolute.append(x + rise)
        above.append(rise)
        if j + 1 < point.l:
            t, v, _ = impact_step(design.trajectory, t, v, restitution=e, gravity=g)
            t = design.trajectory.start_time + (t - design.trajectory.start_time) % design.period
    return absolute, above


def post_impact_velocities(design, times, befores) -> np.ndarray:
    """Post-impact velocities [m/s] of impacts at ``times`` [s] with pre-impact velocities ``befores`` [m/s]."""
    e = design.params.restitution
    return np.array([-e * vb + (1.0 + e) * design.trajectory.state(t)[1] for t, vb in zip(times, befores)])
