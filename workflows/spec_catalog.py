"""The built-in workflow specs (``workflows/specs/*.toml``), reachable by name from an installed wheel.

The atlas specs are resolved by :func:`pipeline.spec.load_spec` (a built-in name such as
``"reference"``, or a path), so ``basin-atlas build reference --store reference.zarr`` works
outside any checkout; this module adds the study specs of the same folder.
"""

from __future__ import annotations

from ..kernels.errors import BasinAtlasError
from ..pipeline.spec import BUILTIN_SPEC_FOLDER, STUDY_SPEC_NAMES, builtin_spec_names, builtin_spec_text, load_spec

__all__ = ["STUDY_SPEC_NAMES", "builtin_spec_names", "builtin_spec_text", "builtin_study_spec_text", "load_spec"]


def builtin_study_spec_text(name: str) -> str:
    """The TOML text of built-in study spec ``name`` (one of :data:`STUDY_SPEC_NAMES`)."""
    if name not in STUDY_SPEC_NAMES:
        raise BasinAtlasError(f"spec={name!r} is neither a spec file nor a built-in study spec; built-in study specs "
                              f"are {list(STUDY_SPEC_NAMES)}, and {builtin_spec_names()} are the built-in atlas specs "
                              "(for build, metrics, attractor; all in workflows/specs/)")  # fmt: skip
    return (BUILTIN_SPEC_FOLDER / f"{name}.toml").read_text(encoding="utf-8")
