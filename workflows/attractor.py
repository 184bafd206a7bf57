"""``basin-atlas attractor SPEC_OR_STORE``: the chaos attractor study of thesis Section 3.3.

A thin command around :func:`atlas.studies.run_attractor_study`, which computes and writes
every figure and table (listed in ``OUT/attractor.md``).  Given a spec, the command first builds
(or resumes) its atlas in ``OUT/atlas.zarr``; given a store, it studies that atlas.
"""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import click

from ._options import build_or_store, build_out_option, build_workers_option, open_store
from .outputs import echo_figures

__all__ = ["command"]


@click.command("attractor")
@click.argument("source", metavar="SPEC_OR_STORE")
@build_out_option("attractor")
@click.option("--samples", type=click.IntRange(min=1), default=100_000, show_default=True,
              help="Bottom points recorded per attractor.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the balls' starting heights.")
@click.option("--burn-in", type=click.IntRange(min=0), default=1_000, show_default=True,
              help="Bottom points skipped before recording.")
@click.option("--lyapunov-impacts", type=click.IntRange(min=1), default=20_000, show_default=True,
              help="Impacts averaged per Lyapunov estimate.")
@build_workers_option
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Progress bars over the attractors, the onset accelerations and the Lyapunov sweep.")
def command(source: str, out: str, samples: int, seed: int, burn_in: int, lyapunov_impacts: int,
            workers: int | None, progress: bool) -> None:
    """Sample the chaos attractor, overlap it with the basins of SPEC_OR_STORE's atlas, and write figures and tables.

    SPEC_OR_STORE is a built-in spec name (attractor), a TOML spec file (its atlas is built or
    resumed in OUT/atlas.zarr first), or an atlas store (a directory or an fsspec URL).
    """
    from ..atlas.attractor import OVERLAP_METHODS
    from ..atlas.studies import run_attractor_study
    from ..kernels.labels import THESIS_ORBITS

    # Bad input raises BasinAtlasError, which the basin-atlas group prints as one line (workflows.cli).
    store = build_or_store(source, out, workers=workers, progress=progress)
    study = run_attractor_study(open_store(store), out, samples=samples, seed=seed, burn_in=burn_in,
                                lyapunov_impacts=lyapunov_impacts, progress=progress)
    for method in OVERLAP_METHODS:
        click.echo(f"overlap with the basins ({method.upper()}):")
        for case, row in zip(study.cases, study.overlap[method]):
            click.echo(f"  {case.describe(study.swept)}: "
                       + ", ".join(f"{orbit} {row[orbit]:.4f}" for orbit in THESIS_ORBITS))
    two_g = study.lyapunov_near(2.0)
    click.echo(f"largest Lyapunov exponent at a_c = {two_g['a_c / g']:g} g: {two_g['largest [1/impact]']:.3f} "
               f"per impact; runs 1e-5 m apart separate after impact {study.sensitivity['separation_impact']}")
    click.echo(f"wrote the figures and tables to {study.out} (listed in {study.files['summary']}) "
               f"in {study.seconds:.1f} s")
    echo_figures(study.files.values())
