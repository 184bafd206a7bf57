"""``basin-atlas plan STORE --pattern ...``: plan one juggling pattern and draw its timeline (Fig. 3.14)."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import json
from pathlib import Path

import click

from ..atlas.switching import DEFAULT_PLANNER_METHOD, PLANNER_METHODS
from ..kernels.errors import BasinAtlasError
from ._options import (
    check_output_file,
    open_store,
    overwrite_option,
    parameter_options,
    seed_option,
    selected,
    store_argument,
)
from .outputs import echo_figures

__all__ = ["command", "planner_method_option"]

#: --method of the planner commands (plan, patterns): the decision methods and "predicted", the default.
planner_method_option = click.option(
    "--method", default=DEFAULT_PLANNER_METHOD, show_default=True,
    type=click.Choice(PLANNER_METHODS, case_sensitive=False),
    help="How a switch is decided: 'predicted' (predicted success from the atlas slices the restitution "
         "estimate spans, then simulated draws), 'direct' (simulate the measured state with the estimated e), "
         "or an atlas look-up (nna, waa, ca, ra, margin; 'thesis' is RA with WAA for P21).",
)


@click.command("plan")
@store_argument
@click.option("--pattern", required=True,
              help="Orbits, one per ball, e.g. P11,P12A,P12B,P13 (from P11, P12A, P12B, P13, P21).")
@planner_method_option
@seed_option("Seed of the balls' restitution and state noise.")
@click.option("--measurement-noise", default=1e-3, show_default=True, type=float,
              help="Std of the state noise the method sees [m, m/s].")
@click.option("--impact-time-noise", default=1e-4, show_default=True, type=float,
              help="Std of the observed impact times [s] (the restitution estimates use them).")
@click.option("--ideal", is_flag=True, help="The ideal planner: true states and restitutions, first matching instant.")
@click.option("--restitution-noise", default=None, type=float,
              help="Std of each ball's restitution around the atlas's (default: the planner's 0.005).")
@click.option("--give-up", default=300.0, show_default=True, type=float, help="Seconds of chaos before giving up.")
@click.option("--fuse-impacts/--no-fusion", "fuse_impacts", default=True, show_default=True,
              help="Fuse each ball's state from its observed impact times with the measured state (the default), "
                   "or judge the measured states alone.")
@click.option("--averaging/--no-averaging", "average_measurements", default=True, show_default=True,
              help="The fused state uses every measurement of the ball's current flight (the default), or the "
                   "instant's measurement alone.")
@click.option("--out", "figure", default=None, type=click.Path(dir_okay=False), help="Timeline figure (PNG).")
@click.option("--json", "json_path", default=None, type=click.Path(dir_okay=False),
              help="Write every field of the result as JSON to this file.")
@overwrite_option
@parameter_options
def command(store, pattern, method, seed, measurement_noise, impact_time_noise, ideal, restitution_noise, give_up,
            fuse_impacts, average_measurements, figure, json_path, overwrite, **parameters):
    """Excite the balls with chaos and switch back when every ball lies in the basin of its wanted orbit."""
    from ..atlas.model import require_switching
    from ..atlas.planner import DEFAULT_RESTITUTION_NOISE, plan

    check_output_file(json_path, "--json", suffixes=(".json",), overwrite=overwrite, what="JSON")
    check_output_file(figure, "--out", suffixes=(".png", ".pdf", ".svg"), overwrite=overwrite, what="image")
    if json_path is not None and figure is not None and Path(json_path).absolute() == Path(figure).absolute():
        raise BasinAtlasError(f"--json and --out are the same file {json_path!r}; give two paths")
    atlas = open_store(store)
    require_switching(atlas)  # an [excitation] atlas (MODEL.md 10): one clear line before any argument of the planner
    result = plan(
        atlas, pattern, method=method, seed=seed, measurement_noise=measurement_noise,
        restitution_noise=DEFAULT_RESTITUTION_NOISE if restitution_noise is None else restitution_noise,
        give_up=give_up, impact_time_noise=impact_time_noise, ideal=ideal, fuse_impacts=fuse_impacts,
        average_measurements=average_measurements, **selected(parameters),
    )  # fmt: skip
    status = "success" if result.success else "failed"
    click.echo(f"pattern {','.join(result.pattern)} with {result.method.upper()}, seed {result.seed}: {status}")
    if result.success:
        click.echo(f"switched at {result.switch_time:.2f} s, {result.time_to_pattern:.2f} s after chaos started; {result.retries} retries")
    for ball in result.balls:
        click.echo(f"  ball {ball.ball + 1}: e={ball.restitution:.4f} (estimated {ball.estimated_restitution:.4f} "
                   f"+- {ball.restitution_std:.1e})  switch state x={ball.switch_position:+.4f} m "
                   f"v={ball.switch_velocity:+.4f} m/s  predicted {ball.predicted}  verified {ball.verified}")  # fmt: skip
    if json_path:
        with open(json_path, "w") as handle:
            json.dump(result.to_dict(), handle, indent=2)
        click.echo(f"wrote {json_path}")
    if figure:
        from ..atlas.figures import timeline_figure

        timeline_figure(result).savefig(figure, dpi=110)
        echo_figures([figure])
