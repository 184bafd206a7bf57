"""The vibrated ball's kernels against the parabolic ones, in one run (MODEL.md 10; issue 24's speed targets).

Run ``python -m benchmarks.excitation`` (``--repeats N``, ``--n 512``, ``--skip-bifurcation``).  It times,
interleaved round by round so that the load of a shared machine hits every measurement alike:

* the cost of one impact: the exact sinusoid solver (Gamma = 3, f = 10 Hz) on 100 000 take-offs at random
  phases and speeds, against the parabolic solver on the same take-offs over a 256-piece parabolic
  approximation of the same sinusoid and on the same take-off phases and speeds over the stabilizing
  trajectory, and on 200 000 impacts of one ball on the thesis's stabilizing
  trajectory (the reference atlas's paddle, e = 0.8, rest rule off);
* the same take-offs with the paddle's state at the take-off given, as the simulation kernels run
  the solvers (each flight starts where the last impact left the paddle): the sinusoid's
  ``next_harmonic_impact_state`` with the paddle state at t0, the parabolic ``next_impact`` with
  its piece located before timing;
* a basin: the sinusoid tile kernel on an n x n grid (Gamma = 1.2, e = 0.5, its catalogue found by
  Newton) against the reference atlas's tile kernel on its n x n grid, one thread each;
* the bifurcation diagram of ``basin-atlas bifurcation vibrated``: 1000 Gamma values x 100 initial
  states x 216 impacts on two threads (one run: it is the long one).

Medians over the repeats are printed as a Markdown table, with the ratios.
"""

import argparse
import math
import statistics

import numpy as np

from basin_atlas.atlas.bifurcation import bifurcation_diagram
from basin_atlas.kernels._numba import jit
from basin_atlas.kernels.designs import stabilizing_design
from basin_atlas.kernels.excitation import sinusoid
from basin_atlas.kernels.orbit_search import SweepBranch, catalogue_rows, find_orbits, phase_copies
from basin_atlas.kernels.params import SimulationSettings
from basin_atlas.kernels.simulate import impact_sequence_kernel, locate_piece, next_impact
from basin_atlas.kernels.sinusoid import (
    CONTACT,
    harmonic_state,
    harmonic_tile_kernel,
    next_harmonic_impact,
    next_harmonic_impact_state,
)
from basin_atlas.kernels.tile import default_grid, simulate_tile
from basin_atlas.kernels.trajectory import Trajectory

from ._timing import interleaved

G = 9.81
IMPACTS = 200_000
FLIGHTS = 100_000


@jit
def _sine_flights(exc, starts, out):
    """First impact of each flight ``starts[i] = (t0, x0, v0)`` leaving the sinusoid paddle."""
    for i in range(starts.shape[0]):
        out[i], _ = next_harmonic_impact(exc, G, starts[i, 0], starts[i, 1], starts[i, 2], CONTACT)


@jit
def _parabolic_flights(paddle, starts, out):
    """The same flights over a parabolic paddle (the exact parabolic solver of MODEL.md 1)."""
    for i in range(starts.shape[0]):
        piece, offset = locate_piece(paddle, starts[i, 0])
        out[i], _, _, _ = next_impact(paddle, G, starts[i, 0], starts[i, 1], starts[i, 2], True, piece, offset)


@jit
def _sine_flights_carried(exc, starts, paddle_states, out):
    """:func:`_sine_flights` given the paddle state (x, v, a) at each take-off, as a simulation hands it on."""
    for i in range(starts.shape[0]):
        out[i], _, _, _, _ = next_harmonic_impact_state(exc, G, starts[i, 0], starts[i, 1], starts[i, 2], CONTACT,
                                                        paddle_states[i, 0], paddle_states[i, 1], paddle_states[i, 2])


@jit
def _parabolic_flights_carried(paddle, starts, pieces, offsets, out):
    """:func:`_parabolic_flights` given each take-off's piece, as a simulation carries it from impact to impact."""
    for i in range(starts.shape[0]):
        out[i], _, _, _ = next_impact(paddle, G, starts[i, 0], starts[i, 1], starts[i, 2], True, pieces[i], offsets[i])


def _flights(state, period, count, seed=3):
    """``count`` take-offs (t0 [s], x0 [m], v0 [m/s]) from a paddle ``state(t) -> (x, v, ...)`` at random phases
    of its period, with relative speeds 0.2-3 m/s (the same phases and speeds for every paddle)."""
    rng = np.random.default_rng(seed)
    t0 = rng.uniform(0, 1, count) * period
    speed = rng.uniform(0.2, 3.0, count)
    x = np.empty(count)
    v = np.empty(count)
    for i, t in enumerate(t0):
        x[i], v[i] = (float(q) for q in state(t)[:2])
    return np.column_stack([t0, x, v + speed])


def _parabolic_sine(excitation, pieces):
    """A periodic piecewise parabola through the sine: piece i has the sine's mean acceleration over it."""
    period = excitation.period
    edges = np.linspace(0.0, period, pieces + 1)
    _, v0, _ = excitation.state(0.0)
    # Mean acceleration over each piece = velocity change / duration: the pieces close exactly.
    velocities = excitation.state(edges)[1]
    accelerations = np.diff(velocities) / np.diff(edges)
    return Trajectory(np.diff(edges), accelerations, 0.0, float(v0), 0.0, periodic=True, name="parabolic sine")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--n", type=int, default=512, help="grid points per axis of the basins (default 512)")
    parser.add_argument("--skip-bifurcation", action="store_true")
    args = parser.parse_args(argv)

    chaotic = sinusoid(gamma=3.0, frequency=10.0)
    exc = chaotic.kernel_args()
    stabilizing = stabilizing_design().trajectory
    approximation = _parabolic_sine(chaotic, 256)
    buffers = [np.empty(IMPACTS) for _ in range(4)]

    sine_starts = _flights(chaotic.state, chaotic.period, FLIGHTS)
    parabola_starts = _flights(approximation.state, approximation.period, FLIGHTS)
    design_starts = _flights(lambda t: stabilizing.state(stabilizing.start_time + t), stabilizing.period, FLIGHTS)
    design_starts[:, 0] += stabilizing.start_time
    hits = np.empty(FLIGHTS)
    sine_paddle = np.array([harmonic_state(exc[0], t) for t in sine_starts[:, 0]])
    located = [locate_piece(stabilizing.kernel_args(), t) for t in design_starts[:, 0]]
    design_pieces = np.array([piece for piece, _ in located], dtype=np.int64)
    design_offsets = np.array([offset for _, offset in located])

    def design_flights_carried():
        _parabolic_flights_carried(stabilizing.kernel_args(), design_starts, design_pieces, design_offsets, hits)

    def sine_flights_carried():
        _sine_flights_carried(exc, sine_starts, sine_paddle, hits)

    def design_flights():
        _parabolic_flights(stabilizing.kernel_args(), design_starts, hits)

    def sine_flights():
        _sine_flights(exc, sine_starts, hits)

    def parabola_flights():
        _parabolic_flights(approximation.kernel_args(), parabola_starts, hits)

    def stabilizing_impacts():
        impact_sequence_kernel(stabilizing.kernel_args(), G, 0.8, stabilizing.start_time, 0.3, 0.0, 0.0, False, *buffers)

    basin = sinusoid(gamma=1.2, frequency=10.0)
    settings = SimulationSettings()
    orbits = find_orbits(basin, 0.5)
    branches = [SweepBranch(o.l, o.k, [o], [phase_copies(o, basin.period)], (11 + i,), (f"P{o.l}{o.k}",))
                for i, o in enumerate(orbits) if o.stable]  # fmt: skip
    catalogue = catalogue_rows(branches, 0)
    floor = float(basin.state(0.0)[0])
    v_max = math.sqrt(2 * G * (settings.height_limit - floor))
    xs, vs = np.linspace(floor, settings.height_limit, args.n), np.linspace(-v_max, v_max, args.n)
    label, steps = np.empty((args.n, args.n), np.int8), np.empty((args.n, args.n), np.int16)
    ref_x, ref_v = default_grid(nx=args.n, nv=args.n)

    def sine_basin():
        harmonic_tile_kernel(xs, vs, basin.kernel_args(), settings.kernel_args(), G, 0.5, catalogue, label, steps)
        return label

    def reference_basin():
        return simulate_tile(ref_x, ref_v)[0]

    # Compile (or load from the cache) before timing.
    for warm in (sine_flights, parabola_flights, design_flights, stabilizing_impacts, sine_flights_carried,
                 design_flights_carried):
        warm()
    _sine_flights(exc, sine_starts, hits)
    sine_hits = hits.copy()
    _parabolic_flights(approximation.kernel_args(), parabola_starts, hits)
    agreement = float(np.median(np.abs(sine_hits - hits)))
    harmonic_tile_kernel(xs[:2], vs[:2], basin.kernel_args(), settings.kernel_args(), G, 0.5, catalogue,
                         label[:2, :2].copy(), steps[:2, :2].copy())  # fmt: skip
    simulate_tile(ref_x[:2], ref_v[:2])
    times = interleaved({
        "sinusoid flights": sine_flights,
        "parabolic (256-piece sine) flights": parabola_flights,
        "parabolic (stabilizing trajectory) flights": design_flights,
        "parabolic (stabilizing trajectory) impacts": stabilizing_impacts,
        "sinusoid flights, paddle state given": sine_flights_carried,
        "parabolic (stabilizing trajectory) flights, piece given": design_flights_carried,
        f"sinusoid basin {args.n}^2": sine_basin,
        f"reference basin {args.n}^2": reference_basin,
    }, args.repeats)  # fmt: skip
    median = {name: statistics.median(values) for name, values in times.items()}
    sine = median["sinusoid flights"] / FLIGHTS
    parabola = median["parabolic (256-piece sine) flights"] / FLIGHTS
    home = median["parabolic (stabilizing trajectory) impacts"] / IMPACTS
    design = median["parabolic (stabilizing trajectory) flights"] / FLIGHTS
    print(f"| measurement | median over {args.repeats} runs | ratio |")
    print("|---|---|---|")
    print(f"| sinusoid solver, one impact ({FLIGHTS} take-offs) | {sine * 1e9:.0f} ns | |")
    print(f"| parabolic solver, the same take-offs on a 256-piece sine | {parabola * 1e9:.0f} ns "
          f"| sinusoid / parabolic = {sine / parabola:.2f} (impact times agree to {agreement:.1e} s, median) |")
    print(f"| parabolic solver, the same take-off phases and speeds on the stabilizing trajectory | {design * 1e9:.0f} ns "
          f"| sinusoid / parabolic = {sine / design:.2f} |")
    print(f"| parabolic solver, impacts of one ball on the stabilizing trajectory | {home * 1e9:.0f} ns "
          f"| sinusoid / parabolic = {sine / home:.2f} |")
    sine_carried = median["sinusoid flights, paddle state given"] / FLIGHTS
    design_carried = median["parabolic (stabilizing trajectory) flights, piece given"] / FLIGHTS
    print(f"| sinusoid solver, the same take-offs, paddle state at t0 given (as in a simulation) | "
          f"{sine_carried * 1e9:.0f} ns | |")
    print(f"| parabolic solver, the same stabilizing take-offs, piece given (as in a simulation) | "
          f"{design_carried * 1e9:.0f} ns | sinusoid / parabolic = {sine_carried / design_carried:.2f} |")
    ratio = median[f"sinusoid basin {args.n}^2"] / median[f"reference basin {args.n}^2"]
    print(f"| reference basin {args.n}^2, one thread | {median[f'reference basin {args.n}^2']:.2f} s | |")
    print(f"| sinusoid basin {args.n}^2 (Gamma 1.2, e 0.5), one thread | {median[f'sinusoid basin {args.n}^2']:.2f} s "
          f"| sinusoid / reference = {ratio:.2f} |")  # fmt: skip
    if not args.skip_bifurcation:
        diagram = bifurcation_diagram(sinusoid(gamma=1.2, frequency=10.0), 0.8, values=np.linspace(1, 5, 1000),
                                      states=100, transient=200, recorded=16, branches=False, workers=2)  # fmt: skip
        print(f"| bifurcation 1000 x 100 x 216 impacts, two threads | {diagram.seconds:.1f} s | one run |")


if __name__ == "__main__":
    main()
