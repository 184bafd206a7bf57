"""TOML specs of the atlas-free studies (``basin-atlas feasibility``, ``basin-atlas stability``).

A study spec has the model sections of an atlas spec (``[model]``, ``[stabilizing]``, ``[chaos]``,
``[transition]``, ``[simulation]``; the same keys, names and checks,
:data:`atlas.model_schema.MODEL_SECTION_KEYS`) and one section per study with its own keys, whose
types, ranges and meanings are the schema :data:`STUDY_KEYS` (the reference table of the docs is
generated from it).  Every key is optional; an unknown section or key, a value of the wrong type or
out of range, and a study whose size is over the budget (:mod:`kernels.budget`) are errors that
name the key.  Built-in study specs live in ``workflows/specs/`` next to the atlas specs.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..kernels import ModelParameters, SimulationSettings
from ..kernels.arguments import Choice, Integer, Key, Real, RealList, TextList, read_tables
from ..kernels.budget import MAX_IMPACTS, check_allocation, check_impacts
from ..kernels.continuation import BRANCH_PARAMETERS
from ..kernels.designs import chaos_trajectory
from ..kernels.errors import BasinAtlasError
from ..kernels.interpolate import METHOD_IDS
from .model import MODEL_KEYS, SIMULATION_KEYS
from .model_schema import MODEL_SECTION_KEYS

__all__ = ["STUDY_KEYS", "StudySpec", "load_study_spec", "parse_study_spec", "read_spec_text"]

_MODEL_SECTIONS = sorted({section for section, _ in MODEL_KEYS} | {"simulation"})

_SEED = Integer(0, 2**63 - 1)
_RANGE = RealList(Real(), 2, 2, increasing=True)
#: Most balls dropped in a feasibility study (frequencies x drops): 10^8, the impact budget's scale.
MAX_DROPPED_BALLS = 10**8

#: The study sections' keys: type, valid range, default, unit and meaning (the defaults are those
#: of atlas.feasibility.FEASIBILITY_KEYS, atlas.stability.STABILITY_KEYS and
#: atlas.chapter_switching.SWITCHING_KEYS, which the commands pass in; tests check they agree).
STUDY_KEYS: tuple[Key, ...] = (
    Key("feasibility", "apex_height_min", Real(0.0, 100.0, low_open=True), 0.02, "m", "h1 at the highest frequency"),
    Key("feasibility", "apex_height_max", Real(0.0, 100.0), 0.0, "m",
        "h1 at the lowest frequency; 0 means height_limit / 9 (thesis 2.20)"),
    Key("feasibility", "frequencies", Integer(2, 100_000), 200, "-", "paddle frequencies, uniform in 1/xi"),
    Key("feasibility", "drops", Integer(1, 10**7), 1000, "balls", "balls dropped per frequency"),
    Key("feasibility", "drop_height_max", Real(0.0, 100.0, low_open=True), 2.0, "m",
        "drops fall from rest from U(0, max]"),
    Key("feasibility", "seed", _SEED, 0, "-", "seed of the drop heights"),
    Key("stability", "parameters", TextList(Choice(tuple(BRANCH_PARAMETERS)), 1, len(BRANCH_PARAMETERS), unique=True),
        list(BRANCH_PARAMETERS), "-", "parameters the orbits are continued over"),
    Key("stability", "impact_acceleration", _RANGE, [-12.0, -0.5], "m/s^2", "continuation range of a_p"),
    Key("stability", "restitution", _RANGE, [0.3, 0.97], "-", "continuation range of e"),
    Key("stability", "apex_height", _RANGE, [0.02, 0.3], "m", "continuation range of h1"),
    Key("stability", "start_velocity_factor", _RANGE, [1.05, 5.0], "-", "continuation range of c"),
    Key("stability", "steps", Integer(2, 100_000), 400, "steps", "continuation steps each way"),
    Key("stability", "fd_points", Integer(2, 100_000), 25, "points", "a_p values of the finite-difference eigenvalues"),
    Key("stability", "epsilon", Real(0.0, 1.0, low_open=True), 1e-3, "s", "converged when |tau| + |w| < epsilon (4.23)"),
    Key("stability", "iterations", RealList(Real(1, 32767), 1, 64, integers=True), [10, 20, 50, 100], "impacts",
        "the panels of Fig. 4.3"),
    Key("stability", "tau_points", Integer(2, 4096), 161, "points", "tau points of the impact-piece basin grid"),
    Key("stability", "w_points", Integer(2, 4096), 161, "points", "w points of the impact-piece basin grid"),
    Key("stability", "w_range", Real(0.0, 100.0, low_open=True), 0.12, "s", "|w| <= w_range (w = dv / g)"),
    Key("switching", "trials", Integer(1, 100_000), 100, "balls", "seeded balls on the chaos trajectory"),
    Key("switching", "seed", _SEED, 0, "-", "seed of the balls"),
    Key("switching", "give_up", Real(0.0, 3600.0, low_open=True), 60.0, "s", "a trial gives up this long after the "
        "chaos start"),
    Key("switching", "phases", Integer(1, 1000), 20, "-", "Chapter 4 candidate instants per chaos period"),
    Key("switching", "grid", Integer(4, 4096), 256, "points", "Chapter 3 bottom-phase basin grid, grid x grid"),
    Key("switching", "methods", TextList(Choice(tuple(name for name in METHOD_IDS if name != "margin")), 1, 4,
                                         unique=True), ["nna", "waa", "ca", "ra"], "-",
        "interpolation methods on both grids (MODEL.md 6)"),
)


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
    _check_schema(data, study_sections, source)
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
    try:
        params, settings = ModelParameters(**fields), SimulationSettings(**simulation)
    except BasinAtlasError as error:
        raise BasinAtlasError(f"{source}: {error}") from None
    _check_budget(params, settings, sections, source)
    return StudySpec(params, settings, title, sections, source)


def _check_schema(data: Mapping[str, Any], study_sections: Mapping[str, Any], source: str) -> None:
    """Types and ranges of every key the schema knows (the model sections and STUDY_KEYS' sections)."""
    known = [key for key in STUDY_KEYS if key.section in study_sections]
    keys = [*MODEL_SECTION_KEYS, *known]
    # The structure (unknown sections and keys) is checked below with the study's own key lists;
    # here only the schema's keys are read, from the sections both know.
    shared = {name: body for name, body in data.items()
              if isinstance(body, Mapping) and name in {key.section for key in keys}}
    schema_names = {(key.section, key.name) for key in keys}
    filtered = {name: {key: value for key, value in body.items() if (name, key) in schema_names}
                for name, body in shared.items()}
    read_tables(keys, filtered, source)


def _check_budget(params: ModelParameters, settings: SimulationSettings, sections: Mapping[str, Any],
                  source: str) -> None:
    """Refuse a study whose allocations or simulated impacts (kernels.budget) come from too large keys."""
    feasibility = sections.get("feasibility")
    if feasibility is not None:
        balls = int(feasibility["frequencies"]) * int(feasibility["drops"])
        if balls > MAX_DROPPED_BALLS:
            raise BasinAtlasError(f"{source}: [feasibility] frequencies x drops = {balls:,} balls, over the budget of "
                                  f"{MAX_DROPPED_BALLS:,}; lower drops or frequencies")
        check_allocation(f"{source}: [feasibility] drops", feasibility["drops"], items=int(feasibility["drops"]),
                         item_bytes=64)
    stability = sections.get("stability")
    if stability is not None:
        grid = int(stability["tau_points"]) * int(stability["w_points"])
        check_impacts(f"{source}: [stability] iterations", stability["iterations"],
                      impacts=grid * max(int(n) for n in stability["iterations"]),
                      hint="lower tau_points, w_points or the largest iterations")
    switching = sections.get("switching")
    if switching is not None:
        period = chaos_trajectory(params.stroke, params.chaos_acceleration).period
        candidates = (math.ceil(float(switching["give_up"]) / period) + 1) * int(switching["phases"])
        check_allocation(f"{source}: [switching] give_up", switching["give_up"], items=candidates, item_bytes=32,
                         hint="lower give_up or phases")
        check_impacts(f"{source}: [switching] trials", switching["trials"],
                      impacts=int(switching["trials"]) * min(candidates, MAX_IMPACTS) // max(int(switching["phases"]), 1),
                      hint="lower trials or give_up")
        check_allocation(f"{source}: [switching] grid", switching["grid"], items=int(switching["grid"]) ** 2,
                         item_bytes=64)


def read_spec_text(path: str | Path) -> str:
    """The text of spec file ``path``; a BasinAtlasError naming it if it cannot be read or is not UTF-8."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise BasinAtlasError(f"spec file {str(path)!r} is not UTF-8 text (byte {error.start}: "
                              f"{error.object[error.start:error.start + 1]!r}); save it as UTF-8") from None
    except (OSError, ValueError) as error:
        raise BasinAtlasError(f"cannot read spec file {str(path)!r}: {getattr(error, 'strerror', None) or error}") from None


def load_study_spec(name_or_path: str | Path, study_sections, builtin_text) -> StudySpec:
    """A study spec from a file path, or from a built-in name through ``builtin_text(name)``."""
    path = Path(str(name_or_path))
    try:
        is_file = path.is_file()
    except (OSError, ValueError) as error:  # a NUL byte, a name too long for the OS
        raise BasinAtlasError(f"spec={str(name_or_path)!r} is not a usable path ({error})") from None
    if is_file:
        return parse_study_spec(read_spec_text(path), study_sections, source=str(path))
    return parse_study_spec(builtin_text(str(name_or_path)), study_sections, source=f"built-in spec {str(name_or_path)!r}")
