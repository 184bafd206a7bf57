"""The ``basin-atlas`` command line: a click group with one module per command.

Each command lives in ``workflows/<name>.py`` and exposes a click command named ``command``;
to add one, write the module and append its name to :data:`COMMAND_MODULES`.
"""

from __future__ import annotations

import importlib
import logging

import click

__all__ = ["COMMAND_MODULES", "main"]

#: Modules under ``workflows`` that each define a click ``command``, in help order.
COMMAND_MODULES = ("build", "info", "verify", "plot")

#: Our loggers; distributed's own INFO chatter stays quiet (it reaches only Python's last-resort handler).
_PROJECT_LOGGERS = ("pipeline", "atlas", "workflows", "kernels")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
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


for _name in COMMAND_MODULES:
    main.add_command(importlib.import_module(f"workflows.{_name}").command)
