"""Building a stored [excitation] atlas (MODEL.md 10) against the reference atlas, in one run (issue 24, step 4).

Run ``python -m benchmarks.excitation_atlas`` (``--repeats N``, ``--n 512``, ``--workers 2``,
``--sweep-n 128``).  It times, interleaved round by round so that the load of a shared machine
hits both alike, the whole ``basin-atlas build`` (spec check, orbit search, template, tiles,
margins, finalize) of

* the reference atlas (``workflows/specs/reference.toml``: one 512 x 512 slice of the thesis design,
  classification "model", MODEL.md 4's test, the one an excitation atlas uses too),
* the five-line classical vibrated ball (``workflows/specs/vibrated.toml``: Gamma 1.2, e 0.8) on the
  same n x n grid, one slice, and the same at e 0.5,

and once a small (Gamma, e) sweep (Gamma 1.1, 1.3, 1.5, 1.7 x e 0.5, 0.6 on a sweep-n grid), whose
orbit branches (codes, names, the slices where each is stable) it prints with the build time.
Medians over the repeats are printed as a Markdown table, with the ratios to the reference, and each
atlas's mean deciding impact over R (its ``steps``): an atlas whose balls need more impacts costs more,
whatever the solver, so the time per deciding impact is printed too.
"""

import argparse
import dataclasses
import statistics
import tempfile
from pathlib import Path

import numpy as np
import zarr

from basin_atlas.pipeline import build, load_spec, parse_spec

from ._timing import interleaved

SWEEP = """title = "vibrated ball, (Gamma, e) sweep"
[excitation]
kind = "sinusoid"
gamma = 1.1
frequency = 10.0
[model]
restitution = 0.5
[sweep]
"excitation.gamma" = [1.1, 1.3, 1.5, 1.7]
"model.restitution" = [0.5, 0.6]
[grid]
x = {{ n = {n} }}
v = {{ n = {n} }}
"""


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--n", type=int, default=512, help="grid points per axis of the two one-slice atlases")
    parser.add_argument("--sweep-n", type=int, default=128, help="grid points per axis of the (Gamma, e) sweep")
    parser.add_argument("--workers", type=int, default=2)
    arguments = parser.parse_args(argv)
    n = arguments.n
    reference = load_spec("reference")
    vibrated = load_spec("vibrated")
    if n != 512:
        reference, vibrated = _regrid(reference, n), _regrid(vibrated, n)
    specs = {
        "reference atlas": reference,
        "vibrated ball (Gamma 1.2, e 0.8; the five-line spec)": vibrated,
        "vibrated ball (Gamma 1.2, e 0.5)": dataclasses.replace(
            vibrated, parameters=vibrated.parameters.replace(restitution=0.5)),
    }
    with tempfile.TemporaryDirectory() as folder:
        counter = iter(range(10**6))
        steps = {}

        def builder(spec):
            return lambda: build(spec, Path(folder) / f"atlas{next(counter)}.zarr", workers=arguments.workers,
                                 progress=False)

        for name, spec in specs.items():  # compile, fill the caches, and count the deciding impacts once
            store = Path(folder) / f"warm{next(counter)}.zarr"
            build(spec, store, workers=arguments.workers, progress=False)
            group = zarr.open_group(str(store), mode="r")
            label, deciding = group["label"][...], group["steps"][...]
            steps[name] = float(np.mean(deciding[label != -1]))
        times = interleaved({name: builder(spec) for name, spec in specs.items()}, arguments.repeats)
        sweep = parse_spec(SWEEP.format(n=arguments.sweep_n))
        sweep_seconds = min(interleaved({"sweep": builder(sweep)}, 1)["sweep"])
    medians = {name: statistics.median(values) for name, values in times.items()}
    base = medians[next(iter(specs))]
    base_per_impact = base / steps[next(iter(specs))]
    print(f"# [excitation] atlas builds against the reference atlas ({arguments.workers} workers, "
          f"medians of {arguments.repeats} interleaved rounds)\n")
    print("| whole build, one slice | seconds | ratio | mean deciding impact | ratio per deciding impact |")
    print("|---|---|---|---|---|")
    for name in specs:
        per_impact = medians[name] / steps[name]
        print(f"| {name}, {n} x {n} | {medians[name]:.2f} | {medians[name] / base:.2f} | {steps[name]:.1f} | "
              f"{per_impact / base_per_impact:.2f} |")
    print(f"\n(Gamma, e) sweep, 4 x 2 slices of {arguments.sweep_n} x {arguments.sweep_n}: {sweep_seconds:.2f} s")
    print("\n## Orbit branches of the sweep (continued along the path e = 0.5 up in Gamma, then e = 0.6 down)\n")
    print("| code | orbit | stable at (Gamma, e) |")
    print("|---|---|---|")
    gammas, restitutions = sweep.axis_values("gamma"), sweep.axis_values("restitution")
    for branch in sweep.branches:
        where = [f"({gammas[j]:g}, {restitutions[i]:g})" for position, (i, j, _) in enumerate(sweep.branch_path())
                 if branch.orbits[position] is not None and branch.orbits[position].stable]
        for code, name in zip(branch.codes, branch.names):
            print(f"| {code} | {name} | {', '.join(where)} |")


def _regrid(spec, n):
    """``spec`` on an n x n grid over the same bounds."""
    return dataclasses.replace(spec, grid_x=dataclasses.replace(spec.grid_x, n=n),
                               grid_v=dataclasses.replace(spec.grid_v, n=n))


if __name__ == "__main__":
    main()
