"""The built-in workflow specs (``workflows/specs/*.toml``), reachable by name from an installed wheel.

``load_spec("reference")`` reads the packaged ``specs/reference.toml`` through
:mod:`importlib.resources`, so ``basin-atlas build reference --store reference.zarr`` works
outside any checkout. Anything that is not a built-in name is read as a path, as before.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..kernels.errors import BasinAtlasError
from ..pipeline.spec import AtlasSpec, parse_spec
from ..pipeline.spec import load_spec as load_spec_file

__all__ = ["STUDY_SPEC_NAMES", "builtin_spec_names", "builtin_spec_text", "builtin_study_spec_text", "load_spec"]

#: Built-in specs of the atlas-free studies (``basin-atlas feasibility``, ``stability``; format
#: :mod:`atlas.study_spec`): they live in the same folder but are not atlas specs.
STUDY_SPEC_NAMES = ("feasibility", "stability")


def _specs_folder():
    return resources.files(__package__).joinpath("specs")


def builtin_spec_names() -> list[str]:
    """Names of the built-in atlas specs, e.g. ``["attractor", "reference"]`` (not the study specs)."""
    names = (entry.name[: -len(".toml")] for entry in _specs_folder().iterdir() if entry.name.endswith(".toml"))
    return sorted(name for name in names if name not in STUDY_SPEC_NAMES)


def builtin_study_spec_text(name: str) -> str:
    """The TOML text of built-in study spec ``name`` (one of :data:`STUDY_SPEC_NAMES`)."""
    if name not in STUDY_SPEC_NAMES:
        raise BasinAtlasError(f"spec={name!r} is neither a spec file nor a built-in study spec; built-in study specs "
                              f"are {list(STUDY_SPEC_NAMES)}")  # fmt: skip
    return _specs_folder().joinpath(f"{name}.toml").read_text(encoding="utf-8")


def builtin_spec_text(name: str) -> str:
    """The TOML text of built-in spec ``name``."""
    if name not in builtin_spec_names():
        raise BasinAtlasError(f"spec={name!r} is not a built-in spec; built-in specs are {builtin_spec_names()}")
    return _specs_folder().joinpath(f"{name}.toml").read_text(encoding="utf-8")


def load_spec(name_or_path: str | Path) -> AtlasSpec:
    """A validated spec from a built-in name (``"reference"``) or a TOML file path.

    A name that is both a built-in and an existing file in the working directory is read as the
    file: an explicit local file always wins over the packaged default.

    Raises:
        pipeline.SpecError: the file is missing, not TOML, or has an invalid key or value.
    """
    text = str(name_or_path)
    if not Path(text).exists() and text in builtin_spec_names():
        return parse_spec(builtin_spec_text(text), source=f"built-in spec {text!r}")
    if not Path(text).exists() and not text.endswith(".toml") and "/" not in text:
        raise BasinAtlasError(
            f"spec={text!r} is neither a spec file nor a built-in spec; built-in specs are {builtin_spec_names()}"
        )
    return load_spec_file(text)
