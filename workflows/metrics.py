"""``basin-atlas metrics SPEC_OR_STORE --out DIR [--box 5]``: basin metrics of every slice (MODEL.md section 8).

A thin command around :func:`atlas.studies.write_metrics`: it writes ``OUT/metrics.zarr`` (the metrics cube),
``OUT/metrics.csv`` (one row per slice and outcome), ``OUT/metrics.md`` (tables and the best design) and
``OUT/continuation.png``, and prints a short summary. Given a spec, its atlas is first built (or resumed) in
``OUT/atlas.zarr``.
"""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import math

import click

from ._options import build_or_store, build_out_option, build_workers_option, check_output_folder, overwrite_option
from .outputs import echo_figures

#: What the command writes into --out (an existing one needs --overwrite).
OUTPUTS = ("metrics.zarr", "metrics.csv", "metrics.md")

__all__ = ["command"]


def _value(value: float) -> str:
    return "undefined" if not math.isfinite(value) else f"{value:.3f}"


@click.command("metrics")
@click.argument("source", metavar="SPEC_OR_STORE")
@build_out_option("metrics")
@click.option("--box", type=click.IntRange(min=1), default=5, show_default=True,
              help="Box edge b [grid points] of the basin entropy S_b and S_bb.")
@click.option("--radius", type=click.Choice(["1", "2", "4", "8"]), default="2", show_default=True,
              help="Robust-core radius r [cells] of the figure and the best-design table.")
@build_workers_option
@click.option("--keep-budget", is_flag=True, default=False,
              help="Build a spec with its own max_impacts, even where the slowest contraction needs more.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar over the slices.")
@overwrite_option
def command(source: str, out: str, box: int, radius: str, workers: int | None, keep_budget: bool,
            progress: bool, overwrite: bool) -> None:
    """Basin fractions, entropies, uncertainty exponent, convergence and robust cores of every slice.

    SPEC_OR_STORE is an atlas store (a directory or an fsspec URL), a built-in spec name (metrics) or a
    TOML spec file (its atlas is built or resumed in OUT/atlas.zarr first). A spec with classification
    "model" gets the impact budget its slowest-contracting stable orbit needs where its own max_impacts is
    less (--keep-budget keeps it); slices more than 5 % UNRESOLVED are reported and not ranked.
    """
    from ..atlas.metrics import UNDEFINED_REASONS, best_designs, swept_dims, unranked_slices
    from ..atlas.studies import write_metrics

    check_output_folder(out, "--out", outputs=OUTPUTS, overwrite=overwrite)
    store = build_or_store(source, out, workers=workers, progress=progress,
                           adjust=None if keep_budget else _contraction_budget)
    written = write_metrics(store, out, box=box, radius=int(radius), progress=progress)
    metrics = written.metrics
    slices = int(metrics["points_in_region"].size)
    swept = swept_dims(metrics)
    click.echo(f"{slices} slice(s), swept: {', '.join(swept) if swept else 'nothing'}; box b = {box}")
    for name, label in (("basin_entropy", "S_b"), ("boundary_basin_entropy", "S_bb"),
                        ("boundary_dimension", "D")):
        values = metrics[name].sel(partition="outcomes").values.ravel()
        finite = values[[math.isfinite(value) for value in values]]
        shown = f"{finite.min():.3f} .. {finite.max():.3f}" if finite.size else "undefined"
        if 0 < finite.size < values.size:
            shown += f" (undefined in {values.size - finite.size} slice(s): {UNDEFINED_REASONS[name]})"
        elif not finite.size:
            shown += f" ({UNDEFINED_REASONS[name]})"
        click.echo(f"  {label:<5} {shown}")
    unranked = unranked_slices(metrics)
    if unranked:
        click.echo(f"warning: {len(unranked)} of {slices} slice(s) are more than "
                   f"{100 * metrics.attrs['unresolved_limit']:g} % UNRESOLVED (worst "
                   f"{100 * max(row['unresolved'] for row in unranked):.0f} %, impact budget "
                   f"{metrics.attrs['impact_budget']}): not ranked; see the warning in {written.report}", err=True)
    click.echo(f"best design (largest robust-core fraction at r = {radius}, ranked slices only):")
    for row in best_designs(metrics, int(radius)):
        if row["selection"] is None:
            click.echo(f"  {row['orbit']:<5} no basin at any ranked sweep point")
            continue
        where = ", ".join(f"{dim}={row['selection'][dim]:g}" for dim in (swept or ["phase"]))
        click.echo(f"  {row['orbit']:<5} {_value(row['robust_core_fraction'])} at {where} "
                   f"(basin fraction {_value(row['fraction'])})")
    click.echo("wrote " + ", ".join(str(file) for file in (written.dataset, written.table, written.report)))
    echo_figures(written.figures)


def _contraction_budget(spec):
    """``spec`` with max_impacts raised to what the slowest contraction over its sweep needs, where that is more.

    Only for classification "model": certified decisions do not wait for the orbit test. Prints what it did.
    """
    import dataclasses

    from ..atlas.metrics import BUDGET_FACTOR, contraction_budget, contraction_impacts

    if spec.settings.classification != "model":
        return spec
    if spec.excitation is not None:  # MODEL.md 10: the sweep's own stable orbits (spec.branches)
        needed = [(contraction_impacts(orbit.eigenvalue_modulus, orbit.l, spec.settings.orbit_tolerance), name)
                  for branch in spec.branches if branch.codes for orbit in branch.orbits
                  if orbit is not None and orbit.stable for name in branch.names[:1]]
        budgets = [(math.ceil(BUDGET_FACTOR * impacts), name, impacts) for impacts, name in needed
                   if math.isfinite(impacts)]
    else:
        budgets = [contraction_budget(spec.parameters_at(index), spec.settings) for index in spec.parameter_indices()]
    budget, orbit, impacts = max((entry for entry in budgets if entry[0] is not None), default=(None, None, 0.0))
    if budget is None or budget <= spec.settings.max_impacts:
        return spec
    click.echo(f"impact budget: max_impacts {spec.settings.max_impacts} -> {budget} ({orbit} contracts slowest: "
               f"about {impacts:.0f} impacts to reach the orbit tolerance, x{BUDGET_FACTOR:g} for the transient; --keep-budget "
               "keeps the spec's)")
    return dataclasses.replace(spec, settings=spec.settings.replace(max_impacts=budget))
