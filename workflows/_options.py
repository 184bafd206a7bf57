"""Options and arguments shared by several commands, defined once."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import json
import os
from pathlib import Path
from typing import Any

import click

from ..atlas.switching import DECISION_METHODS
from ..kernels.errors import BasinAtlasError

__all__ = [
    "DECISION_METHOD_CHOICES",
    "build_or_store",
    "build_out_option",
    "build_workers_option",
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


def build_out_option(default: str):
    """``--out DIR`` of a command that reads SPEC_OR_STORE through :func:`build_or_store`."""
    return click.option("--out", default=default, show_default=True, type=click.Path(file_okay=False),
                        help="Output directory; a spec's atlas is built (or resumed) in OUT/atlas.zarr.")


#: ``--workers N`` of a command that reads SPEC_OR_STORE through :func:`build_or_store`.
build_workers_option = click.option("--workers", type=click.IntRange(min=1), default=None,
                                    help="Tiles computed at once when building from a spec (default: one per core).")


def build_or_store(source: str, out: str, *, workers: int | None, progress: bool) -> str:
    """The atlas store a study command reads: SOURCE's own atlas, built (or resumed) in OUT/atlas.zarr when
    SOURCE is a TOML spec file or a built-in spec name, else SOURCE itself (a store path or an fsspec URL).

    Prints one line on what the build computed and resumed. The pipeline (and distributed) is imported
    only when there is something to build.
    """
    from .spec_catalog import builtin_spec_names, load_spec

    path = Path(source)
    if path.is_file() or (not path.exists() and source in builtin_spec_names()):
        from ..pipeline import build  # distributed only when there is something to build

        store = Path(out) / "atlas.zarr"
        Path(out).mkdir(parents=True, exist_ok=True)
        report = build(load_spec(source), store, workers=workers, progress=progress)
        click.echo(f"atlas {store}: {report.tiles_computed} tiles computed, {report.tiles_resumed} resumed")
        return str(store)
    return source  # a path or an fsspec URL (Path() would fold the URL's //)


def check_output_file(path: str | None, option: str) -> None:
    """Refuse an output file that cannot be written, before any work (not after a long run).

    ``path`` may be None (the option was not given). Its folder must exist and be writable, and
    the path itself must not be a folder.
    """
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
