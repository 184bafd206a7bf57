"""The ``basin-atlas`` command line: a click group with one module per command.

Each command lives in ``workflows/<name>.py`` and exposes a click command named ``command``; to
add one, write the module and add a line to :data:`COMMANDS`. The group lists the commands from
that table, so ``basin-atlas --help`` imports no command module (and none of dask, zarr, numba or
matplotlib); a command's module is imported only when that command runs.

Errors: every error a command can meet on bad input derives from
:class:`basin_atlas.BasinAtlasError`; the group prints it as one line (``Error: ...``) with exit
code 1. Foreign errors with a known cause (the file system, an object store, an HTTP server,
decoding, damaged zarr data) are translated to such a line too (:mod:`workflows.errors`).
Anything else is a bug: it is reported in one line, exit code 3 (click keeps 2 for its usage
errors), and ``--log-level debug`` shows its traceback. docs/reference/errors.md lists them.
"""

from __future__ import annotations

# Command modules are imported by name when their command runs (COMMANDS), so that `basin-atlas --help`
# loads none of them; they sit above this module, and none of these imports dodges a cycle.
import importlib
import logging
import sys

from .errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, translate

try:
    import click
except ImportError:  # the query-only install has no CLI; say which extra brings it
    click = None

__all__ = ["COMMANDS", "main"]

#: Command name -> one-line help, in help order. The module ``workflows/<name>.py`` defines it.
COMMANDS = {
    "build": "Build the atlas of SPEC (a built-in spec name or a TOML file) into --store, or resume it.",
    "info": "Summarize an atlas: dimensions, parameters, completeness and label fractions.",
    "verify": "Check that every tile of an atlas is present and matches its recorded hash.",
    "plot": "Plot the basins of one (parameters, phase) slice of an atlas.",
    "evaluate": "Reliability and switching time of each interpolation method per orbit (thesis Table 3.1).",
    "plan": "Plan one juggling pattern: chaos, atlas look-up, switch, verify (thesis Fig. 3.14).",
    "patterns": "Plan all 125 patterns of 1-4 balls over several seeds; table and heatmap.",
    "attractor": "The chaos attractor study: bottom-point states, overlaps, Lyapunov exponents (Sec. 3.3).",
    "metrics": "Basin metrics of every slice (fractions, entropies, uncertainty exponent, robust cores) and plots.",
    "feasibility": "Orbits reached by dropped balls over the paddle frequency (thesis Fig. 2.6).",
    "stability": "Orbit continuation, local (Fig. 4.2) and impact-piece (Fig. 4.3) stability, Ch. 3 vs 4.",
    "publish": "Publish a finished atlas as a citable dataset: read copy, data card, manifest, DataCite, STAC.",
    "export": "Write one (x, v) slice for a controller: netCDF, npz or a C header.",
    "bifurcation": "The vibrated ball (MODEL.md 10): bifurcation diagram with orbit branches, and (Gamma, e) basins.",
}

#: Optional dependency (top-level module) -> the extra that installs it, for a one-line hint.
OPTIONAL_MODULES = {"matplotlib": "plots", "distributed": "build", "tqdm": "build", "filelock": "build",
                    "dask_jobqueue": "slurm", "s3fs": "s3",
                    "pystac": "publish", "jsonschema": "publish", "datacite": "publish", "netCDF4": "publish"}

#: Our loggers all live under this name; distributed's own chatter stays at its defaults.
_PROJECT_LOGGER = "basin_atlas"


def _missing_click() -> None:
    sys.stderr.write("Error: the basin-atlas command line needs the [build] extra: pip install 'basin-atlas[build]'\n")
    raise SystemExit(1)


if click is None:
    main = _missing_click
else:

    class _LazyGroup(click.Group):
        """A click group whose commands are listed from :data:`COMMANDS` and imported on use."""

        def list_commands(self, ctx: click.Context) -> list[str]:
            return list(COMMANDS)

        def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
            if name not in COMMANDS:
                return None
            return importlib.import_module(f".{name}", __package__).command

        def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
            # The static table, so that --help imports no command module.
            with formatter.section("Commands"):
                formatter.write_dl(list(COMMANDS.items()))

        def invoke(self, ctx: click.Context):
            # The command's raw arguments, to name a URL in a translated error (click 8.2 keeps the
            # command name and its first arguments apart; the public name of that list is deprecated).
            protected = ctx._protected_args if hasattr(ctx, "_protected_args") else ctx.protected_args
            arguments = [*protected, *ctx.args]
            try:
                return super().invoke(ctx)
            except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
                raise
            except (Exception, KeyboardInterrupt) as error:
                _report(ctx, error, arguments)

    def _report(ctx: click.Context, error: BaseException, arguments: list[str]) -> None:
        """One line for ``error`` (exit 1 for bad input, 3 for a bug: workflows.errors); the traceback only at debug level."""
        if logging.getLogger(_PROJECT_LOGGER).isEnabledFor(logging.DEBUG):
            raise error
        module = (getattr(error, "name", None) or "").split(".")[0]
        if isinstance(error, ModuleNotFoundError) and module in OPTIONAL_MODULES:
            click.echo(f"Error: this command needs {module}: pip install 'basin-atlas[{OPTIONAL_MODULES[module]}]'",
                       err=True)
            ctx.exit(EXIT_BAD_INPUT)
        if isinstance(error, KeyboardInterrupt):
            click.echo("Interrupted; finished tiles are kept, rerun the same build to resume.", err=True)
            ctx.exit(EXIT_INTERRUPTED)
        message, code = translate(error, arguments)
        first_line = " ".join(message.split())  # one line, whatever the message holds
        click.echo(f"{'Error' if code == EXIT_BAD_INPUT else 'Internal error'}: {first_line}", err=True)
        ctx.exit(code)

    @click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
    @click.option("--log-level", type=click.Choice(["debug", "info", "warning", "error"]), default="info",
                  show_default=True, help="Verbosity of basin-atlas's own log messages (on stderr); debug also "
                                          "shows the traceback of an error.")
    @click.version_option(package_name="basin-atlas", message="%(prog)s %(version)s")
    def main(log_level: str) -> None:
        """Build, inspect, verify, plot and plan with basin-of-attraction atlases of the juggling robot."""
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
        logger = logging.getLogger(_PROJECT_LOGGER)
        logger.handlers[:] = [handler]
        logger.setLevel(log_level.upper())
        logger.propagate = False
