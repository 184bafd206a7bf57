"""``basin-atlas stability [SPEC] --out DIR``: thesis Chapter 4 and orbit continuation.

A thin command around :func:`atlas.studies.run_stability_study`, which writes the branches and the
impact-piece basins as zarr datasets, the continuation, local-stability (Fig. 4.2) and basin
(Fig. 4.3) figures, ``switching.csv`` and ``stability.md``.
"""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import math

import click

from ._options import check_output_folder, overwrite_option
from .outputs import echo_figures

__all__ = ["command"]

#: What the command writes into --out (atlas.stability's outputs and report); an existing one needs --overwrite.
OUTPUTS = ("stability.md", "branches.zarr", "continuation.png", "local_stability.png", "impact_basins.zarr",
           "impact_basins.png", "switching.csv", "switching.md")


@click.command("stability")
@click.argument("spec", default="stability", metavar="[SPEC]")
@click.option("--out", default="stability", show_default=True, type=click.Path(file_okay=False),
              help="Output directory.")
@click.option("--switching/--no-switching", default=True, show_default=True,
              help="Run the Chapter 3 vs Chapter 4 switching comparison.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bars.")
@overwrite_option
def command(spec: str, out: str, switching: bool, progress: bool, overwrite: bool) -> None:
    """Continue the orbits over a_p, e, h1 and c; local and impact-piece stability; Chapter 3 vs 4 switching.

    SPEC is a built-in study spec name (stability, the default) or a TOML file.
    """
    check_output_folder(out, "--out", outputs=OUTPUTS, overwrite=overwrite)
    from ..atlas.stability import STABILITY_KEYS, SWITCHING_KEYS
    from ..atlas.studies import run_stability_study
    from ..atlas.study_spec import load_study_spec
    from ..kernels.chaos import stability_limit
    from .spec_catalog import builtin_study_spec_text

    study = load_study_spec(spec, {"stability": STABILITY_KEYS, "switching": SWITCHING_KEYS}, builtin_study_spec_text)
    result = run_stability_study(study, out, progress=progress, switching=switching)
    p = study.params
    click.echo(f"stable interval (4.17): {-stability_limit(p.restitution, p.gravity):.6f} < a_p < 0 m/s^2")
    for b in result.branches:
        for event in b.events:
            click.echo(f"  {b.name} over {b.parameter}: {event.kind} at {event.value:.9g} (stable {event.stable_side})")
    ends = sum(1 for b in result.branches if b.end_reason)
    click.echo(f"{len(result.branches)} branches ({ends} ended early, see stability.md); failures: {len(result.failures)}")
    n = max(result.iterations)
    for basin in result.basins:
        click.echo(f"  {basin.orbit} impact-piece basin: {basin.converged(n).mean():.4f} of the (tau, w) grid within {n}")
    for chapter in (3, 4):
        for orbit in dict.fromkeys(r.orbit for r in result.switching):
            cells = [f"{r.method.upper()} {r.reliability:.2f}/"
                     + ("–" if math.isnan(r.mean_switch_time) else f"{r.mean_switch_time:.1f}s")
                     for r in result.switching if r.chapter == chapter and r.orbit == orbit]
            if cells:
                click.echo(f"  Chapter {chapter} {orbit} (reliability/mean switch): {', '.join(cells)}")
    click.echo(f"wrote {result.files['summary']} in {result.seconds:.1f} s")
    echo_figures(result.files.values())
