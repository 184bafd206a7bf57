"""``basin-atlas export STORE --phase ... --format netcdf|npz|c-header --out F``: one slice for a controller."""

from __future__ import annotations

# The command imports the atlas inside its function, so that `basin-atlas export --help` loads no
# xarray, zarr, numba or matplotlib; these are layers below the CLI, and none dodges a cycle.
import click

from ._options import check_output_file, overwrite_option, parameter_options, selected, store_argument

#: --format -> the suffixes its --out may have.
SUFFIXES = {"netcdf": (".nc", ".nc4"), "npz": (".npz",), "c-header": (".h",)}

__all__ = ["command"]


@click.command("export")
@store_argument
@click.option("--format", "format_", required=True, type=click.Choice(["netcdf", "npz", "c-header"]),
              help="netCDF-4 (CF/ACDD), numpy npz, or a C99 header with the label, steps and margin tables, units and "
                   "NNA/RA look-ups.")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output file.")
@click.option("--c-storage", type=click.Choice(["static", "extern"]), default="static", show_default=True,
              help="c-header: static const tables (include it in one .c file), or extern declarations whose one "
                   "definition a single .c file compiles with #define BASIN_ATLAS_DEFINE_TABLES before the include.")
@click.option("--phase", type=float, help="Switching phase (fraction of the chaos period).")
@overwrite_option
@parameter_options
def command(store: str, format_: str, out: str, c_storage: str, phase: float | None, overwrite: bool,
            **parameters: float | None) -> None:
    """Write one (x, v) slice of STORE (its grid, label codes, steps and margin) into --out.

    An axis with one value needs no option; a swept axis needs its value.
    """
    from ..atlas.export import export_slice

    check_output_file(out, "--out", suffixes=SUFFIXES[format_], overwrite=overwrite, what=format_)

    path = export_slice(store, out, format=format_, phase=phase, c_storage=c_storage, **selected(parameters))
    click.echo(f"wrote {path}")
