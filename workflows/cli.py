"""The ``basin-atlas`` command line: a click group with one module per command.

Each command lives in ``workflows/<name>.py`` and exposes a click command named ``command``;
to add one, write the module and append its name to :data:`COMMAND_MODULES`. A command's module
is imported only when that command runs, so ``basin-atlas build`` never pays for matplotlib.
"""

from __future__ import annotations

import importlib
import logging

import click

__all__ = ["COMMAND_MODULES", "main"]

#: Modules under ``workflows`` that each define a click ``command``, in help order.
COMMAND_MODULES = ("build", "info", "verify", "plot", "evaluate", "plan", "patterns", "attractor")

#: Our loggers; distributed's own INFO chatter stays quiet (it reaches only Python's last-resort handler).
_PROJECT_LOGGERS = ("basin_atlas",)


class _LazyGroup(click.Group):
    """A click group whose commands are the ``command`` objects of the :data:`COMMAND_MODULES`, imported on use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *COMMAND_MODULES})

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        command = super().get_command(ctx, name)
        if command is None and name in COMMAND_MODULES:
            command = importlib.import_module(f".{name}", __package__).command
        return command


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--log-level", type=click.Choice(["debug", "info", "warning", "error"]), default="info",
              show_default=True, help="Verbosity of basin-atlas's own log messages (on stderr).")
@click.version_option(package_name="basin-atlas")
def main(log_level: str) -> None:
    """Build, inspect, verify and plot basin-of-attraction atlases of the juggling robot."""
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    for name in _PROJECT_LOGGERS:
        logger = logging.getLogger(name)
        logger.handlers[:] = [handler]
        logger.setLevel(log_level.upper())
        logger.propagate = False
