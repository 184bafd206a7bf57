"""Options and arguments shared by several commands, defined once."""

from __future__ import annotations

import json
from typing import Any

import click

from ..atlas.switching import DECISION_METHODS

__all__ = [
    "DECISION_METHOD_CHOICES",
    "check_output_file",
    "echo_json",
    "json_option",
    "open_store",
    "parameter_options",
    "seed_option",
    "selected",
    "storage_option",
    "store_argument",
]

#: The decision methods of the planner and the studies, for --method (atlas.switching imports numpy only).
DECISION_METHOD_CHOICES = DECISION_METHODS

#: STORE: a local directory, a zip, or an fsspec URL (s3://..., https://...); checked when opened.
store_argument = click.argument("store", metavar="STORE")

#: --storage-option key=value (repeatable): fsspec options of a URL store, e.g. endpoint_url=..., anon=true.
storage_option = click.option(
    "--storage-option", "storage_options", multiple=True, metavar="KEY=VALUE",
    help="fsspec option of an object store (repeatable), e.g. endpoint_url=http://host:9000 or anon=true; "
         "credentials otherwise come from the standard AWS environment variables.")

json_option = click.option("--json", "as_json", is_flag=True, default=False,
                           help="Print one JSON document on stdout instead of the text summary.")


#: The atlas's parameter axes as options: (option, help). A swept axis needs its value.
_PARAMETER_OPTIONS = (
    ("--restitution", "Coefficient of restitution e (needed when the atlas sweeps it)."),
    ("--apex-height", "Apex height h1 [m] (needed when the atlas sweeps it)."),
    ("--impact-acceleration", "Paddle acceleration on the impact piece [m/s^2] (needed when swept)."),
    ("--stroke", "Chaos stroke A [m] (needed when the atlas sweeps it)."),
    ("--chaos-acceleration", "Chaos paddle acceleration a_c [m/s^2] (needed when the atlas sweeps it)."),
)


def parameter_options(command):
    """Add the five parameter-axis options (``--restitution`` ...) that select an atlas slice."""
    for option, help_text in reversed(_PARAMETER_OPTIONS):
        command = click.option(option, type=float, default=None, help=help_text)(command)
    return command


def selected(values: dict) -> dict:
    """The parameter options that were given, as keywords for a query, the planner or a study."""
    return {name: value for name, value in values.items() if value is not None}


def seed_option(help_text: str = "Seed of every random draw, for reproducible runs."):
    return click.option("--seed", default=0, show_default=True, type=int, help=help_text)


def method_option(default: str = "ra"):
    return click.option(
        "--method", default=default, show_default=True, type=click.Choice(DECISION_METHOD_CHOICES, case_sensitive=False),
        help="How a switching decision is made: an atlas look-up (nna, waa, ca, ra, margin), 'thesis' (RA, "
             "WAA for P21) or 'direct' (simulate the measured state).",
    )


def open_store(store: str):
    """``basin_atlas.open(store)``, imported when a command runs (xarray is not needed for ``--help``).

    ``open_atlas`` itself turns a missing store, a non-atlas store or a bad URL into one clear line.
    """
    from ..atlas import open_atlas

    return open_atlas(store)


def check_output_file(path: str | None, option: str) -> None:
    """Refuse an output file that cannot be written, before any work (not after a long run).

    ``path`` may be None (the option was not given). Its folder must exist and be writable, and
    the path itself must not be a folder.
    """
    import os
    from pathlib import Path

    from ..kernels.errors import BasinAtlasError

    if path is None:
        return
    target = Path(path)
    folder = target.parent
    try:
        target.is_dir()
    except (OSError, ValueError) as error:  # a NUL byte, a name too long for the OS
        raise BasinAtlasError(f"{option} {str(path)!r} is not a usable file path ({error})") from None
    if target.is_dir():
        raise BasinAtlasError(f"{option} {str(path)!r} is a folder; give a file path")
    if not folder.is_dir():
        raise BasinAtlasError(f"{option} {str(path)!r}: the folder {str(folder)!r} does not exist; create it "
                              "or give another path")
    if not os.access(folder, os.W_OK):
        raise BasinAtlasError(f"{option} {str(path)!r}: the folder {str(folder)!r} is not writable; give another path")


def echo_json(payload: Any) -> None:
    """Print ``payload`` as indented JSON (numpy scalars become numbers)."""
    click.echo(json.dumps(payload, indent=2, sort_keys=True, default=_plain))


def _plain(value: Any):
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    raise TypeError(f"cannot write {value!r} as JSON")
