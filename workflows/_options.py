"""Options and arguments shared by several commands, defined once."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import json
import os
from pathlib import Path
from typing import Any

import click

from ..kernels.errors import BasinAtlasError

__all__ = [
    "build_or_store",
    "build_out_option",
    "build_workers_option",
    "AddressType",
    "SizeType",
    "check_output_file",
    "check_output_folder",
    "check_publication_target",
    "check_store_location",
    "containing_store",
    "echo_json",
    "json_option",
    "open_store",
    "overwrite_option",
    "parameter_options",
    "seed_option",
    "selected",
    "storage_option",
    "store_argument",
]


class _MethodChoice(click.Choice):
    """``click.Choice`` of the decision methods (atlas.switching), read when a command first needs them.

    atlas.switching imports numba (kernels.interpolate): a choice read at import would make every
    command's ``--help``, ``build --help`` included, load numba.
    """

    def __init__(self):
        super().__init__((), case_sensitive=False)

    @property
    def choices(self) -> tuple[str, ...]:
        from ..atlas.switching import DECISION_METHODS

        return DECISION_METHODS

    @choices.setter
    def choices(self, value) -> None:  # click.Choice.__init__ stores its (empty) argument here
        pass


def _store_callback(ctx, param, value):
    return None if value is None else check_store_location(value, param.human_readable_name)


#: STORE: a local directory, a zip, or an fsspec URL (s3://..., https://...); its form is checked
#: as the command line is parsed (check_store_location), the store itself when opened.
store_argument = click.argument("store", metavar="STORE", callback=_store_callback)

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
    ("--gamma", "Peak paddle acceleration Gamma of an [excitation] atlas, MODEL.md 10 (needed when swept)."),
    ("--frequency", "Excitation frequency f [Hz] of an [excitation] atlas, MODEL.md 10 (needed when swept)."),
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
        "--method", default=default, show_default=True, type=_MethodChoice(),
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


def build_or_store(source: str, out: str, *, workers: int | None, progress: bool, adjust=None) -> str:
    """The atlas store a study command reads: SOURCE's own atlas, built (or resumed) in OUT/atlas.zarr when
    SOURCE is a TOML spec file or a built-in spec name, else SOURCE itself (a store path or an fsspec URL).

    Prints one line on what the build computed and resumed. The pipeline (and distributed) is imported
    only when there is something to build. ``adjust``, if given, maps the loaded spec to the one built
    (``metrics`` raises the impact budget with it).
    """
    from .spec_catalog import builtin_spec_names, load_spec

    path = Path(source)
    if path.is_file() or (not path.exists() and source in builtin_spec_names()):
        from ..pipeline import build  # distributed only when there is something to build

        store = Path(out) / "atlas.zarr"
        # OUT itself may be made, never its missing parents: a mistyped path must not grow a tree of folders.
        if not Path(out).expanduser().absolute().parent.is_dir():
            raise BasinAtlasError(f"--out {str(out)!r}: the folder {str(Path(out).expanduser().absolute().parent)!r} "
                                  "does not exist (it is not created); create it or give another path")
        Path(out).mkdir(exist_ok=True)
        spec = load_spec(source)
        report = build(adjust(spec) if adjust else spec, store, workers=workers, progress=progress)
        click.echo(f"atlas {store}: {report.tiles_computed} tiles computed, {report.tiles_resumed} resumed")
        return str(store)
    return source  # a path or an fsspec URL (Path() would fold the URL's //)


#: The longest file name (one path component) and path the guard accepts [bytes]: Linux's NAME_MAX and PATH_MAX.
MAX_NAME_BYTES = 255
MAX_PATH_BYTES = 4096
#: Files that mark a folder as an atlas store or a publication (or a part of one).
STORE_MARKERS = ("zarr.json", ".zgroup", ".zarray", "MANIFEST.sha256", "tile_hashes.json", "build-ledger.jsonl")


def _usable_path(path: str, option: str) -> Path:
    if "\x00" in path:
        raise BasinAtlasError(f"{option} {path!r} holds a NUL byte; no file name can hold one")
    if not path.strip():
        raise BasinAtlasError(f"{option} {path!r} is empty; give a file path")
    target = Path(path).expanduser()
    long_names = [part for part in target.parts if len(os.fsencode(part)) > MAX_NAME_BYTES]
    if long_names:
        raise BasinAtlasError(f"{option} {path[:60]!r}...: the name {long_names[0][:40]!r}... has "
                              f"{len(os.fsencode(long_names[0]))} bytes, more than the {MAX_NAME_BYTES} a file name "
                              "may have; give a shorter name")
    if len(os.fsencode(str(target.absolute()))) > MAX_PATH_BYTES:
        raise BasinAtlasError(f"{option}: the path has more than {MAX_PATH_BYTES} bytes; give a shorter path")
    return target


def containing_store(path: str | Path) -> Path | None:
    """The atlas store or publication folder that ``path`` is (or lies inside), or None.

    A folder is one when it holds a store marker (:data:`STORE_MARKERS`: zarr metadata, a MANIFEST,
    the tile hashes or the ledger) or its name ends in ``.zarr``; every folder above ``path`` is looked at.
    """
    target = Path(path).expanduser().absolute()
    for folder in reversed((target, *target.parents)):  # the outermost store names the damage best
        try:
            if folder.name.endswith((".zarr", ".zarr.zip")) and folder.exists():
                return folder
            if folder.is_dir() and any((folder / marker).exists() for marker in STORE_MARKERS):
                return folder
        except OSError:  # a folder we may not look into is not ours to judge
            continue
    return None


def check_output_file(path: str | None, option: str, *, suffixes: tuple[str, ...] | None = None,
                      overwrite: bool = False, what: str = "file") -> None:
    """Refuse an output file that cannot or must not be written, before any work (not after a long run).

    ``path`` may be None (the option was not given). Refused: a path that no file system takes (a NUL
    byte, a name over 255 bytes), a folder, a path inside an atlas store or a publication
    (:func:`containing_store`), an existing file unless ``overwrite`` (and then only a regular file,
    never a device such as /dev/full), a suffix not in ``suffixes`` (lower case, with the dot), and a
    folder that does not exist (it is not created), is not a folder, or is not writable.
    """
    if path is None:
        return
    target = _usable_path(str(path), option)
    folder = target.parent
    store = containing_store(target)
    if store is not None:
        raise BasinAtlasError(f"{option} {str(path)!r} lies inside the atlas store or publication {str(store)!r}; "
                              "writing there would damage it; give a path outside it")
    if suffixes is not None and target.suffix.lower() not in suffixes:
        raise BasinAtlasError(f"{option} {str(path)!r}: the suffix {target.suffix or '(none)'!r} does not match the "
                              f"{what} format; valid suffixes are {list(suffixes)}")
    if target.is_dir():
        raise BasinAtlasError(f"{option} {str(path)!r} is a folder; give a file path")
    if target.exists() or target.is_symlink():
        if not overwrite:
            raise BasinAtlasError(f"{option} {str(path)!r} exists; pass --overwrite to replace it, or give a new path")
        if not target.is_file():
            raise BasinAtlasError(f"{option} {str(path)!r} is not a regular file (a device, socket or broken link); "
                                  "give the path of a regular file")
    if not folder.exists():
        raise BasinAtlasError(f"{option} {str(path)!r}: the folder {str(folder)!r} does not exist; create it "
                              "or give another path")
    if not folder.is_dir():
        raise BasinAtlasError(f"{option} {str(path)!r}: {str(folder)!r} is a file, not a folder; give a path in a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise BasinAtlasError(f"{option} {str(path)!r}: the folder {str(folder)!r} is not writable; give another path")


def check_output_folder(path: str, option: str, *, outputs: tuple[str, ...] = (), overwrite: bool = False) -> None:
    """Refuse an output folder before any work: one inside a store or publication, an existing file,
    a missing parent folder (never created), and, unless ``overwrite``, an existing output named in ``outputs``.
    """
    target = _usable_path(str(path), option)
    store = containing_store(target)
    if store is not None:
        raise BasinAtlasError(f"{option} {str(path)!r} lies inside the atlas store or publication {str(store)!r}; "
                              "writing there would damage it; give a folder outside it")
    if target.exists() and not target.is_dir():
        raise BasinAtlasError(f"{option} {str(path)!r} is a file, not a folder; give a folder path")
    parent = target.absolute().parent
    if not target.exists():
        if not parent.is_dir():
            raise BasinAtlasError(f"{option} {str(path)!r}: the folder {str(parent)!r} does not exist (it is not "
                                  "created); create it or give another path")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise BasinAtlasError(f"{option} {str(path)!r}: the folder {str(parent)!r} is not writable")
        return
    if not os.access(target, os.W_OK | os.X_OK):
        raise BasinAtlasError(f"{option} {str(path)!r} is not writable; give another folder")
    existing = [name for name in outputs if (target / name).exists()]
    if existing and not overwrite:
        raise BasinAtlasError(f"{option} {str(path)!r} already holds {existing}; pass --overwrite to replace them, "
                              "or give another folder")


def check_publication_target(out: str, store: str) -> None:
    """Refuse a publication --out inside the source STORE or inside another store or publication, or
    an atlas store itself, before any work (an existing publication is publish's to judge: --overwrite)."""
    if "://" in str(out):
        source = str(store).rstrip("/")
        if str(out).rstrip("/") == source or str(out).startswith(source + "/"):
            raise BasinAtlasError(f"--out {out!r} lies inside the atlas store {store!r}; give a location outside it")
        check_store_location(out, "--out")
        return
    target = _usable_path(str(out), "--out").absolute()
    if "://" not in str(store):
        source = Path(store).expanduser().absolute()
        if target == source or source in target.parents:
            raise BasinAtlasError(f"--out {out!r} lies inside the atlas store {store!r}; give a folder outside it")
    around = containing_store(target.parent)
    if around is not None:
        raise BasinAtlasError(f"--out {out!r} lies inside the atlas store or publication {str(around)!r}; "
                              "give a folder outside it")
    if target.is_dir() and any((target / marker).exists() for marker in STORE_MARKERS if marker != "MANIFEST.sha256") \
            and not (target / "MANIFEST.sha256").exists():
        raise BasinAtlasError(f"--out {out!r} is an atlas store, not a publication folder; give another folder")
    if target.exists() and not target.is_dir():
        raise BasinAtlasError(f"--out {out!r} is a file, not a folder; give a folder path")
    if not target.exists() and not target.parent.is_dir():
        raise BasinAtlasError(f"--out {out!r}: the folder {str(target.parent)!r} does not exist (it is not created); "
                              "create it or give another path")


overwrite_option = click.option("--overwrite", is_flag=True, default=False,
                                help="Replace an existing output file (never one inside a store or publication).")


class SizeType(click.ParamType):
    """A size in bytes: ``200GB``, ``16GiB``, ``5e9``; finite and positive (refused with one Error: line)."""

    name = "size"

    def convert(self, value, param, ctx):
        from ..pipeline.estimate import parse_size

        option = f"--{param.name.replace('_', '-')}" if param is not None else "size"
        return parse_size(value, option)


class AddressType(click.ParamType):
    """A dask scheduler address (``tcp://host:8786``), checked before any connection is tried."""

    name = "address"

    def convert(self, value, param, ctx):
        from ..kernels.arguments import check
        from ..pipeline.schema_spec import SCHEDULER_ADDRESS

        return check("--scheduler", value, SCHEDULER_ADDRESS)


#: Known URL schemes of stores, and what their location needs after ``://``.
STORE_SCHEMES = ("s3", "gs", "gcs", "az", "abfs", "abfss", "http", "https", "memory", "file", "zip", "adl")


def check_store_location(store: str, option: str = "STORE") -> str:
    """Refuse a store path or URL that can name no store, before anything is opened or created:
    an empty path, a NUL byte, an unknown URL scheme, a URL without a bucket or host (``s3://``)."""
    text = str(store)
    if "\x00" in text:
        raise BasinAtlasError(f"{option} {text!r} holds a NUL byte; no path or URL can hold one")
    if not text.strip():
        raise BasinAtlasError(f"{option} {text!r} is empty; give a path or a URL such as s3://bucket/atlas.zarr")
    scheme, sep, rest = text.partition("://")
    if not sep:
        _usable_path(text, option)
        return text
    if scheme.lower() not in STORE_SCHEMES:
        raise BasinAtlasError(f"{option} {text!r}: {scheme!r} is not a store URL scheme; valid schemes are "
                              f"{list(STORE_SCHEMES)}")
    bucket = rest.split("/", 1)[0]
    if scheme.lower() not in ("file", "memory") and not bucket:
        raise BasinAtlasError(f"{option} {text!r} names no bucket or host; give e.g. {scheme}://bucket/atlas.zarr")
    if scheme.lower() in ("s3", "gs", "gcs") and not _valid_bucket(bucket):
        raise BasinAtlasError(f"{option} {text!r}: {bucket!r} is not a valid bucket name (3-63 characters: lower-case "
                              "letters, digits, dots and hyphens, starting and ending with a letter or digit)")
    return text


def _valid_bucket(name: str) -> bool:
    allowed = set("abcdefghijklmnopqrstuvwxyz0123456789.-_")
    return 3 <= len(name) <= 63 and set(name) <= allowed and name[0].isalnum() and name[-1].isalnum()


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
