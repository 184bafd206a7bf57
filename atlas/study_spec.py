"""TOML specs of the atlas-free studies (``basin-atlas feasibility``, ``basin-atlas stability``).

A study spec has the model sections of an atlas spec (``[model]``, ``[stabilizing]``, ``[chaos]``,
``[transition]``, ``[simulation]``; the same keys and names, :data:`atlas.model.MODEL_KEYS`) and one
section per study with its own keys.  Every key is optional; an unknown section or key is an error
that names it.  Built-in study specs live in ``workflows/specs/`` next to the atlas specs.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..kernels import ModelParameters, SimulationSettings
from ..kernels.errors import BasinAtlasError
from .model import MODEL_KEYS, SIMULATION_KEYS

__all__ = ["StudySpec", "parse_study_spec"]

_MODEL_SECTIONS = sorted({section for section, _ in MODEL_KEYS} | {"simulation"})


class StudySpec:
    """A parsed study spec: ``params``, ``settings``, ``title``, and ``sections`` (study section -> its keys)."""

    def __init__(self, params: ModelParameters, settings: SimulationSettings, title: str,
                 sections: dict[str, dict[str, Any]], source: str):  # fmt: skip
        self.params, self.settings, self.title, self.sections, self.source = params, settings, title, sections, source

    def section(self, name: str) -> dict[str, Any]:
        return self.sections.get(name, {})


def parse_study_spec(text: str, study_sections: Mapping[str, Mapping[str, Any]], *, source: str = "spec") -> StudySpec:
    """Parse study spec TOML ``text``.

    Args:
        study_sections: study section name -> {key: default}; the keys each section may hold.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise BasinAtlasError(f"{source} is not valid TOML: {error}") from None
    title = data.pop("title", "")
    if not isinstance(title, str):
        raise BasinAtlasError(f"{source}: title={title!r} must be a string")
    fields: dict[str, Any] = {}
    simulation: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {}
    for name, body in data.items():
        if not isinstance(body, dict):
            raise BasinAtlasError(f"{source}: top-level key {name!r} must be a [section]")
        if name in study_sections:
            allowed = study_sections[name]
            for key in body:
                if key not in allowed:
                    raise BasinAtlasError(f"{source}: [{name}] has no key {key!r}; valid keys are {sorted(allowed)}")
            sections[name] = {**allowed, **body}
            continue
        if name not in _MODEL_SECTIONS:
            raise BasinAtlasError(f"{source}: unknown section [{name}]; valid sections are "
                                  f"{sorted([*_MODEL_SECTIONS, *study_sections])}")  # fmt: skip
        for key, value in body.items():
            if name == "simulation":
                if key not in SIMULATION_KEYS:
                    raise BasinAtlasError(f"{source}: [simulation] has no key {key!r}; valid keys are "
                                          f"{list(SIMULATION_KEYS)}")  # fmt: skip
                simulation[key] = value
            elif (name, key) in MODEL_KEYS:
                fields[MODEL_KEYS[name, key]] = value
            else:
                valid = sorted(k for s, k in MODEL_KEYS if s == name)
                raise BasinAtlasError(f"{source}: [{name}] has no key {key!r}; valid keys are {valid}")
    for name, defaults in study_sections.items():
        sections.setdefault(name, dict(defaults))
    return StudySpec(ModelParameters(**fields), SimulationSettings(**simulation), title, sections, source)


def load_study_spec(name_or_path: str | Path, study_sections, builtin_text) -> StudySpec:
    """A study spec from a file path, or from a built-in name through ``builtin_text(name)``."""
    path = Path(str(name_or_path))
    if path.is_file():
        return parse_study_spec(path.read_text(encoding="utf-8"), study_sections, source=str(path))
    return parse_study_spec(builtin_text(str(name_or_path)), study_sections, source=f"built-in spec {str(name_or_path)!r}")
