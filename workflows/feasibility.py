"""``basin-atlas feasibility [SPEC] --out DIR``: the feasibility diagram of thesis Sec. 2.3 (Fig. 2.6).

A thin command around :func:`atlas.studies.run_feasibility_study`, which writes
``feasibility.zarr`` (the xarray dataset), ``feasibility.png`` and ``feasibility.md``.
"""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import click

from ._options import check_output_folder, overwrite_option
from .outputs import IMAGE_SUFFIXES, echo_figures

__all__ = ["command"]

#: What the command writes into --out (atlas.feasibility's outputs and report); an existing one needs --overwrite.
OUTPUTS = ("feasibility.zarr", "feasibility.png", "feasibility.md")


@click.command("feasibility")
@click.argument("spec", default="feasibility", metavar="[SPEC]")
@click.option("--out", default="feasibility", show_default=True, type=click.Path(file_okay=False),
              help="Output directory.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="A progress bar over the frequencies.")
@overwrite_option
def command(spec: str, out: str, progress: bool, overwrite: bool) -> None:
    """Drop balls onto the stabilizing trajectory over the paddle frequency; plot the orbits they reach.

    SPEC is a built-in study spec name (feasibility, the default) or a TOML file.
    """
    check_output_folder(out, "--out", outputs=OUTPUTS, overwrite=overwrite)
    from ..atlas.feasibility import FEASIBILITY_KEYS, FEASIBILITY_ORBITS
    from ..atlas.studies import run_feasibility_study
    from ..atlas.study_spec import load_study_spec
    from .spec_catalog import builtin_study_spec_text

    study = load_study_spec(spec, {"feasibility": FEASIBILITY_KEYS}, builtin_study_spec_text)
    result = run_feasibility_study(study, out, progress=progress)
    ds = result.dataset
    click.echo(f"{ds.sizes['apex_height']} frequencies ({float(ds['frequency'].min()):.2f}-"
               f"{float(ds['frequency'].max()):.2f} Hz) x {ds.attrs['drops']} drops in {result.seconds:.1f} s")
    for name in FEASIBILITY_ORBITS:
        counts = ds["count"].sel(orbit=name).values
        if counts.any():
            checked = ds["in_catalogue"].sel(orbit=name).values[counts > 0]
            click.echo(f"  {name}: reached at {int((counts > 0).sum())} frequencies by {int(counts.sum())} drops; "
                       f"in the catalogue at {int(checked.sum())}")
    for name, values in result.unreached.items():
        click.echo(f"  {name}: stable in the catalogue but never reached at {len(values)} frequencies")
    click.echo(f"  problems: {len(result.problems)}" + (f" (first: {result.problems[0]})" if result.problems else ""))
    click.echo(f"wrote {', '.join(str(p) for p in result.files.values() if p.suffix.lower() not in IMAGE_SUFFIXES)}")
    echo_figures(result.files.values())
