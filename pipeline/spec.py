"""The TOML workflow spec: parsed into frozen, validated dataclasses, hashed, written back canonically.

One module for the one format: each key's default, bound and check, and its canonical TOML, sit together.

The format is ``workflows/specs/reference.toml``. Every key is optional; its default is the
value shown there. A spec names one atlas: its *content* (model, grid, phases, sweep, tiles,
simulation settings and title) is written as canonical TOML and hashed, so the hash does not
depend on key order, formatting, comments, or whether a default was spelled out. Execution
settings (the ``[cluster]`` section: workers, scheduler address, SLURM options) are not part of
the hash, so the same atlas can be resumed on another machine or cluster.

>>> spec = parse_spec('[model]\\nrestitution = 0.75')
>>> spec.parameters.restitution, spec.grid_x.n, spec.axis_values("phase")
(0.75, 512, (0.75,))
>>> parse_spec('[model]\\nrestitution = 0.75\\ngravity = 9.81').spec_hash == spec.spec_hash
True
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..atlas.compilation import install_compile_notice
from ..atlas.model import MODEL_KEYS as PARAMETER_KEYS  # the spec format's names, one home
from ..atlas.model import SIMULATION_KEYS
from ..atlas.schema import PARAMETER_DIMS as SCHEMA_PARAMETER_DIMS
from ..atlas.study_spec import read_spec_text
from ..kernels import ModelParameters, SimulationSettings, StabilizingDesign
from ..kernels.arguments import DERIVED, read_tables
from ..kernels.budget import check_flight
from ..kernels.catalogue import orbit_catalogue
from ..kernels.designs import SwitchedPaddle, chaos_trajectory, transfer_trajectory
from ..kernels.errors import BasinAtlasError
from ..kernels.excitation import Harmonics, excitation_from_mapping
from ..kernels.labels import LABEL_CODES, ORBIT_NAMES
from ..kernels.orbit_search import sweep_branches
from ..kernels.params import short_repr
from .cluster import ClusterSpec, SlurmSpec
from .schema_spec import (
    EXCITATION_FREQUENCY_KEY,
    EXCITATION_GAMMA_KEY,
    EXCITATION_SPEC_KEYS,
    MAX_AXIS_POINTS,
    MAX_COORDINATE,
    MAX_GRID_POINTS,
    MAX_SLICES,
    MAX_TILE_POINTS,
    MAX_TILES,
    MIN_RELATIVE_SPACING,
    MIN_SPACING,
    SPEC_KEYS,
    SWEEPABLE_KEYS,
    WORKER_BYTES_PER_POINT,
)

install_compile_notice()  # checking a spec computes its orbit catalogue: a fresh install compiles kernels first

__all__ = [
    "AtlasSpec",
    "ClusterSpec",
    "GridAxis",
    "MAX_AXIS_POINTS",
    "MAX_GRID_POINTS",
    "MAX_SLICES",
    "MAX_TILES",
    "MAX_TILE_POINTS",
    "PARAMETER_DIMS",
    "SWEEPABLE_KEYS",
    "SlurmSpec",
    "SpecError",
    "builtin_spec_names",
    "builtin_spec_text",
    "load_spec",
    "parse_spec",
    "spec_from_mapping",
]

#: The five parameter dimensions of the atlas, in order (the atlas adds phase, x, v after them).
PARAMETER_DIMS: tuple[str, ...] = SCHEMA_PARAMETER_DIMS
#: The parameter dimensions of an [excitation] atlas (MODEL.md 10): the restitution e, Gamma and the
#: frequency f [Hz]; each is an axis of length 1 when not swept, so a reader can always select by it.
EXCITATION_PARAMETER_DIMS: tuple[str, ...] = ("restitution", "gamma", "frequency")
#: An [excitation] spec's sweep keys -> its parameter dimensions, in atlas dimension order.
EXCITATION_SWEEP_KEYS: dict[str, str] = {"model.restitution": "restitution", EXCITATION_GAMMA_KEY: "gamma",
                                         EXCITATION_FREQUENCY_KEY: "frequency"}
#: The sections (and, where restricted, keys) an [excitation] spec may hold besides [excitation]: the
#: thesis paddle's sections ([stabilizing], [chaos], [transition]) mean nothing for it.
EXCITATION_SECTIONS: dict[str, tuple[str, ...] | None] = {
    "title": None, "model": ("gravity", "restitution"), "simulation": None, "switch": ("phase",), "grid": None,
    "sweep": tuple(EXCITATION_SWEEP_KEYS), "tiles": None, "cluster": None,
}
#: The title of an [excitation] atlas whose spec gives none.
EXCITATION_DEFAULT_TITLE = "Vibrated-ball basin atlas"
#: The phase of an [excitation] atlas's initial states when [switch] phase is not given (t0 = 0).
EXCITATION_DEFAULT_PHASES = (0.0,)

GRID_AXIS_KEYS = ("min", "max", "n")

#: Section -> its hashed keys (a grid axis is one inline table), in canonical (spec file) order:
#: the schema's, pipeline.schema_spec.SPEC_KEYS.
_SECTIONS: dict[str, tuple[str, ...]] = {}
for _key in (*SPEC_KEYS, *EXCITATION_SPEC_KEYS):  # an excitation's keys are written only when set
    if _key.section and _key.hashed:
        _name = _key.path[len(_key.section.split("."))]
        _SECTIONS.setdefault(_key.section, ())
        if _name not in _SECTIONS[_key.section]:
            _SECTIONS[_key.section] += (_name,)
_SECTIONS["cluster"] = tuple(field.name for field in dataclasses.fields(ClusterSpec))
_SLURM_KEYS = tuple(field.name for field in dataclasses.fields(SlurmSpec))
#: Every sweep key -> its atlas dimension (the thesis's and an excitation's Gamma).
_SWEEP_DIMS: dict[str, str] = {**SWEEPABLE_KEYS, **EXCITATION_SWEEP_KEYS}


class SpecError(BasinAtlasError):
    """A spec that cannot describe an atlas; the message names the key, the value and what is valid."""


@dataclass(frozen=True)
class GridAxis:
    """An inclusive linspace of ``n`` points from ``minimum`` to ``maximum`` (the unit is the axis's)."""

    minimum: float
    maximum: float
    n: int

    def values(self) -> np.ndarray:
        """The coordinate values, float64, length ``n``."""
        return np.linspace(self.minimum, self.maximum, self.n)


@dataclass(frozen=True)
class AtlasSpec:
    """One atlas, fully resolved: every default filled in, every value validated.

    Attributes:
        title: human title of the atlas (an ACDD attribute).
        parameters: the base model parameters (the values of unswept axes).
        settings: the simulation settings.
        phases: switching phases, fractions of the chaos period in [0, 1), increasing.
        grid_x: ball position grid [m].
        grid_v: ball velocity grid [m/s].
        sweep: (dotted key, values) pairs, in atlas dimension order; values increasing.
        tile_x, tile_v: tile size in grid points (a tile is one zarr chunk and one write task).
        cluster: execution settings, excluded from :attr:`spec_hash`.
        excitation: the ``[excitation]`` section as canonical (key, value) pairs (MODEL.md 10), or
            None for the thesis designs. An excitation atlas's parameter dimensions are
            ``EXCITATION_PARAMETER_DIMS`` (e, Gamma, f), its phase is the paddle's phase of the initial state
            (t0 = phase T) and its orbits are the sweep's own catalogue (:attr:`branches`).
    """

    title: str
    parameters: ModelParameters
    settings: SimulationSettings
    phases: tuple[float, ...]
    grid_x: GridAxis
    grid_v: GridAxis
    sweep: tuple[tuple[str, tuple[float, ...]], ...]
    tile_x: int
    tile_v: int
    cluster: ClusterSpec = field(default_factory=ClusterSpec, compare=False)
    excitation: tuple[tuple[str, Any], ...] | None = None

    @property
    def parameter_dims(self) -> tuple[str, ...]:
        """The atlas's parameter dimensions, in order: the thesis's five, or an excitation's (e, Gamma, f)."""
        return PARAMETER_DIMS if self.excitation is None else EXCITATION_PARAMETER_DIMS

    @property
    def dims(self) -> tuple[str, ...]:
        """Every dimension of the atlas's ``label``, in storage order: the parameters, phase, x, v."""
        return (*self.parameter_dims, "phase", "x", "v")

    @cached_property
    def paddle(self) -> Harmonics | None:
        """The excitation's paddle at the spec's base values (a ``kernels.excitation.Harmonics``), or None."""
        if self.excitation is None:
            return None
        return excitation_from_mapping(dict(self.excitation), self.parameters.gravity)

    def axis_values(self, dim: str) -> tuple[float, ...]:
        """Values of a parameter dimension or of ``"phase"``; an unswept parameter has its base value."""
        if dim == "phase":
            return self.phases
        if dim not in self.parameter_dims:
            raise BasinAtlasError(f"dim={dim!r} is not an atlas parameter axis; valid axes are "
                                  f"{[*self.parameter_dims, 'phase']}")  # fmt: skip
        swept = {_SWEEP_DIMS[key]: values for key, values in self.sweep}
        if dim in ("gamma", "frequency"):
            return swept.get(dim, (getattr(self.paddle, dim),))
        return swept.get(dim, (getattr(self.parameters, dim),))

    def parameter_axes(self) -> dict[str, tuple[float, ...]]:
        """The parameter dimensions and their values, in atlas order."""
        return {dim: self.axis_values(dim) for dim in self.parameter_dims}

    def coordinates(self) -> dict[str, Any]:
        """The values of every atlas dimension, in atlas order: the five parameters, phase, x [m], v [m/s]."""
        return {**self.parameter_axes(), "phase": self.phases, "x": self.x(), "v": self.v()}

    def parameters_at(self, index: tuple[int, ...]) -> ModelParameters:
        """The model parameters at an index into the parameter axes (atlas order; an excitation's Gamma and f aside)."""
        values = {dim: self.axis_values(dim)[i] for dim, i in zip(self.parameter_dims, index, strict=True)
                  if dim not in ("gamma", "frequency")}
        return self.parameters.replace(**values)

    def excitation_at(self, index: tuple[int, ...]) -> Harmonics:
        """An excitation atlas's paddle at an index into its parameter axes (Gamma and f replaced when swept).

        A swept frequency keeps the slice's Gamma: the amplitudes scale as 1/f^2 (MODEL.md 10).
        """
        if self.excitation is None:
            raise BasinAtlasError("this spec has no [excitation] section: its paddle is the thesis's switched design")
        where = dict(zip(self.parameter_dims, index, strict=True))
        return _excitation_slice(self.paddle, dict(self.sweep), where["gamma"], where["frequency"])

    def branch_path(self) -> list[tuple[int, ...]]:
        """An excitation atlas's parameter indices in the order its orbit branches are continued.

        Consecutive entries are neighbours (rows of Gamma run alternately up and down), so each
        continuation step is short (MODEL.md 10: orbits matched across the sweep by continuation).
        """
        return _snake([len(self.axis_values(dim)) for dim in EXCITATION_PARAMETER_DIMS])

    @cached_property
    def branch_positions(self) -> dict[tuple[int, ...], int]:
        """Parameter index -> its position on :meth:`branch_path` (the slice index of ``branches``' lists)."""
        return {index: position for position, index in enumerate(self.branch_path())}

    @cached_property
    def branches(self) -> list | None:
        """An excitation atlas's orbit branches (``kernels.orbit_search.sweep_branches`` along
        :meth:`branch_path`), or None for the thesis designs. Deterministic: verify recomputes them."""
        if self.excitation is None:
            return None
        slices = [(self.excitation_at(index), self.parameters_at(index).restitution) for index in self.branch_path()]
        return sweep_branches(slices)

    @cached_property
    def orbits(self) -> tuple[tuple[str, int], ...]:
        """(name, label code) of every orbit of the atlas's ``orbit`` dimension, in storage order."""
        if self.excitation is None:
            return tuple((name, LABEL_CODES[name]) for name in ORBIT_NAMES)
        return tuple((name, code) for branch in self.branches for code, name in zip(branch.codes, branch.names))

    def parameter_indices(self) -> list[tuple[int, ...]]:
        """Every index into the five parameter axes, in C order."""
        return list(itertools.product(*(range(len(values)) for values in self.parameter_axes().values())))

    def x(self) -> np.ndarray:
        """Ball position coordinate [m]."""
        return self.grid_x.values()

    def v(self) -> np.ndarray:
        """Ball velocity coordinate [m/s]."""
        return self.grid_v.values()

    def to_toml(self, *, include_cluster: bool = False) -> str:
        """Canonical TOML of the spec: fixed section and key order, every value explicit.

        ``parse_spec(spec.to_toml()) == spec``. Without ``include_cluster`` it is the hashed content.
        """
        lines = [f"title = {toml_value(self.title)}"]
        if self.excitation is not None:
            lines += ["", "[excitation]", *(f"{toml_key(key)} = {toml_value(value)}" for key, value in self.excitation)]
        for section, keys in _SECTIONS.items():
            if section == "cluster":
                continue
            if self.excitation is not None and section not in EXCITATION_SECTIONS:
                continue
            lines += ["", f"[{section}]"]
            for key in keys:
                if self.excitation is not None and EXCITATION_SECTIONS[section] not in (None, ()) and \
                        key not in EXCITATION_SECTIONS[section]:
                    continue
                value = self._content_value(section, key)
                if value is not None:
                    lines.append(f"{toml_key(key)} = {toml_value(value)}")
        if include_cluster:
            lines += ["", *_cluster_toml(self.cluster)]
        return "\n".join(lines) + "\n"

    @cached_property
    def spec_hash(self) -> str:
        """SHA-256 (hex) of the canonical content; identifies the atlas."""
        return hashlib.sha256(self.to_toml().encode("utf-8")).hexdigest()

    def _content_value(self, section: str, key: str) -> Any:
        if (section, key) in PARAMETER_KEYS:
            return getattr(self.parameters, PARAMETER_KEYS[section, key])
        if section == "simulation":
            return getattr(self.settings, key)
        if section == "switch":
            return list(self.phases)
        if section == "grid":
            axis = self.grid_x if key == "x" else self.grid_v
            return {"min": axis.minimum, "max": axis.maximum, "n": axis.n}
        if section == "sweep":
            values = dict(self.sweep).get(key)
            return None if values is None else list(values)
        if section == "tiles":
            return self.tile_x if key == "x" else self.tile_v
        raise AssertionError(f"no content value for [{section}] {key}")


#: The packaged spec folder (``workflows/specs``, package data of ``basin_atlas.workflows``), found
#: beside this package both in a checkout and in an installed wheel, without importing workflows code.
BUILTIN_SPEC_FOLDER = Path(__file__).parent.parent / "workflows" / "specs"
#: Built-in specs of the atlas-free studies (``basin-atlas feasibility``, ``stability``; format
#: :mod:`atlas.study_spec`): they live in the same folder but are not atlas specs.
STUDY_SPEC_NAMES = ("feasibility", "stability", "vibrated")
#: Study specs that are atlas specs too: the five-line vibrated ball builds a (Gamma, e) atlas (MODEL.md 10).
ATLAS_STUDY_SPEC_NAMES = ("vibrated",)


def builtin_spec_names() -> list[str]:
    """Names of the built-in atlas specs, e.g. ``["attractor", "reference"]`` (not the study specs).

    >>> "reference" in builtin_spec_names()
    True
    """
    names = (path.stem for path in BUILTIN_SPEC_FOLDER.glob("*.toml"))
    return sorted(name for name in names if name not in STUDY_SPEC_NAMES or name in ATLAS_STUDY_SPEC_NAMES)


def builtin_spec_text(name: str) -> str:
    """The TOML text of built-in atlas spec ``name`` (one of :func:`builtin_spec_names`)."""
    if name not in builtin_spec_names():
        raise SpecError(f"spec={name!r} is not a built-in spec; built-in specs are {builtin_spec_names()}")
    return (BUILTIN_SPEC_FOLDER / f"{name}.toml").read_text(encoding="utf-8")


def load_spec(name_or_path: str | Path) -> AtlasSpec:
    """A validated spec from a TOML file path, or from a built-in spec name (``"reference"``).

    A name that is both a built-in and an existing file in the working directory is read as the
    file: an explicit local file always wins over the packaged default.  Anything that looks like
    a path (a ``.toml`` suffix or a ``/``) is read as a file.

    Raises:
        SpecError: the file is missing, not TOML, or has an invalid key or value; or ``name_or_path``
            is neither a file nor a built-in name (the message lists the built-in names).
    """
    text = str(name_or_path)
    path = Path(text)
    try:
        path.exists()
    except (OSError, ValueError) as error:  # a NUL byte, a name too long for the OS
        raise SpecError(f"spec={short_repr(text)} is not a usable path ({error})") from None
    if not path.exists() and text in builtin_spec_names():
        return parse_spec(builtin_spec_text(text), source=f"built-in spec {text!r}")
    if not path.exists() and not text.endswith(".toml") and "/" not in text:
        raise SpecError(f"spec={text!r} is neither a spec file nor a built-in spec; built-in atlas specs are "
                        f"{builtin_spec_names()}, and {list(STUDY_SPEC_NAMES)} are the study specs of "
                        f"`basin-atlas {' / '.join(STUDY_SPEC_NAMES)}` (all in workflows/specs/)")  # fmt: skip
    try:
        toml = read_spec_text(path)
    except BasinAtlasError as error:
        raise SpecError(str(error)) from None
    return parse_spec(toml, source=str(path))


def parse_spec(text: str, source: str = "<spec>") -> AtlasSpec:
    """Parse and validate spec TOML text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{source}: not valid TOML: {error}") from None
    return spec_from_mapping(data, source=source)


def spec_from_mapping(data: Mapping[str, Any], source: str = "<spec>") -> AtlasSpec:
    """Validate a parsed spec (nested mappings as from ``tomllib``) and fill in every default.

    Every key is checked by its schema entry (:data:`pipeline.schema_spec.SPEC_KEYS`: unknown keys,
    types, ranges); then the rules between keys: the grid's spacing, the atlas's size (before any
    trajectory is built), and a paddle and an orbit catalogue that can be built at every sweep point.
    """
    check = _Checker(source)
    if not isinstance(data, Mapping):
        raise check.fail("the spec", data, "expected a table of sections")
    if "excitation" in data:  # MODEL.md 10: the paddle is the spec's own periodic excitation
        return _excitation_spec(check, data)
    values = read_tables(SPEC_KEYS, data, source, error=SpecError)
    title = values["", "title"]
    parameters = _parameters(check, values)
    settings = check.build(SimulationSettings, {key: values["simulation", key] for key in SIMULATION_KEYS},
                           {key: f"[simulation] {key}" for key in SIMULATION_KEYS})
    phases = values["switch", "phase"]
    sweep = _sweep(check, values, parameters)
    grid_x, grid_v = _grid(check, values, parameters, settings, sweep)
    tile_x, tile_v = values["tiles", "x"], values["tiles", "v"]
    cluster = _cluster(values)
    spec = AtlasSpec(title, parameters, settings, tuple(phases), grid_x, grid_v, sweep, tile_x, tile_v, cluster)
    _check_size(check, spec)
    _check_designs(check, parameters, sweep)
    _check_buildable(check, spec)
    return spec


def _excitation_spec(check: _Checker, data: Mapping[str, Any]) -> AtlasSpec:
    """An [excitation] spec (MODEL.md 10): the paddle, e and Gamma axes, the phase of the initial states.

    Only :data:`EXCITATION_SECTIONS` may appear beside [excitation]; each key is checked by its
    schema entry, the excitation by ``kernels.excitation.excitation_from_mapping`` at every Gamma.
    """
    source = check.source
    for section, table in data.items():
        if section == "excitation":
            continue
        if section not in EXCITATION_SECTIONS:
            raise SpecError(f"{source}: section [{section}] is not valid beside [excitation] (it describes the "
                            f"thesis's switched paddle); valid sections are {['excitation', *EXCITATION_SECTIONS]}")
        allowed = EXCITATION_SECTIONS[section]
        if allowed is not None and isinstance(table, Mapping):
            extra = sorted(set(table) - set(allowed))
            if extra:
                raise SpecError(f"{source}: unknown key(s) {extra} in [{section}] of an [excitation] spec; valid keys "
                                f"there are {list(allowed)}")
    section = data["excitation"]
    if not isinstance(section, Mapping):
        raise check.fail("[excitation]", section, "expected a table (kind, gamma or amplitude, frequency, phase)")
    values = read_tables((*SPEC_KEYS, *EXCITATION_SPEC_KEYS),
                         {key: value for key, value in data.items() if key != "excitation"}, source, error=SpecError)
    parameters = check.build(ModelParameters, {"gravity": values["model", "gravity"],
                                               "restitution": values["model", "restitution"]},
                             {"gravity": "[model] gravity", "restitution": "[model] restitution"})
    table = _excitation_table(check, section)
    try:
        paddle = excitation_from_mapping(dict(table), parameters.gravity, source=f"{source}: [excitation]")
    except BasinAtlasError as error:
        raise SpecError(str(error)) from None
    simulation = {key: values["simulation", key] for key in SIMULATION_KEYS}
    if "classification" not in data.get("simulation", {}):
        simulation["classification"] = "model"  # the certified default needs the thesis's certificates
    settings = check.build(SimulationSettings, simulation, {key: f"[simulation] {key}" for key in SIMULATION_KEYS})
    if settings.classification != "model":
        raise check.fail("[simulation] classification", settings.classification,
                         "an [excitation] atlas classifies by MODEL.md 4's test only: 'model'")
    phases = values["switch", "phase"] if "phase" in data.get("switch", {}) else EXCITATION_DEFAULT_PHASES
    sweep = []
    for key, dim in EXCITATION_SWEEP_KEYS.items():
        axis = values["sweep", f'"{key}"']
        if axis is None:
            continue
        if dim in ("gamma", "frequency") and not isinstance(paddle, Harmonics):
            raise SpecError(f'{source}: [sweep] "{key}" with [excitation] kind = "piecewise": the pieces fix the '
                            'paddle\'s Gamma and frequency; a piecewise atlas sweeps "model.restitution" only')
        for position, value in enumerate(axis):
            label = f'[sweep] "{key}"[{position}]'
            if dim in ("gamma", "frequency"):
                try:
                    paddle.replace(**{dim: value})
                except BasinAtlasError as error:
                    raise SpecError(f"{source}: {label} = {value!r} is invalid: {error}") from None
            else:
                check.build(ModelParameters, {**parameters.as_dict(), dim: value}, {dim: label})
        sweep.append((key, tuple(axis)))
    sweep = tuple(sweep)
    if EXCITATION_FREQUENCY_KEY in dict(sweep) and dict(table).get("amplitude") is not None:
        raise SpecError(f'{source}: [sweep] "{EXCITATION_FREQUENCY_KEY}" with [excitation] amplitude = '
                        f"{dict(table)['amplitude']!r}: at a fixed amplitude each frequency has its own Gamma, and Gamma is "
                        "an atlas axis; give [excitation] gamma instead (a frequency sweep keeps each slice's Gamma)")
    gammas = dict(sweep).get(EXCITATION_GAMMA_KEY, (paddle.gamma,))
    # MODEL.md 5 with the paddle's lowest position over the sweep as the floor: x in [-max A, h_max].
    # One (x, v) grid serves every slice, so with a swept f it covers the largest stroke (the lowest f).
    if EXCITATION_FREQUENCY_KEY in dict(sweep):
        lowest = -max(_excitation_slice(paddle, dict(sweep), j, i).max_position
                      for j in range(len(gammas)) for i in range(len(dict(sweep)[EXCITATION_FREQUENCY_KEY])))
    elif EXCITATION_GAMMA_KEY in dict(sweep):
        lowest = -max(paddle.replace(gamma=gamma).max_position for gamma in gammas)
    elif isinstance(paddle, Harmonics):
        lowest = -paddle.max_position
    else:  # explicit pieces: their own lowest point
        lowest = paddle.min_position
    grid_x, grid_v = _grid(check, values, parameters, settings, sweep, lowest=lowest)
    title = values["", "title"] if "title" in data else EXCITATION_DEFAULT_TITLE
    spec = AtlasSpec(title, parameters, settings, tuple(phases), grid_x, grid_v, sweep,
                     values["tiles", "x"], values["tiles", "v"], _cluster(values), table)
    _check_size(check, spec)
    return spec


def _excitation_slice(paddle: Harmonics, sweep: Mapping[str, tuple[float, ...]], gamma: int, frequency: int) -> Harmonics:
    """The paddle at Gamma index ``gamma`` and frequency index ``frequency`` of ``sweep`` (unswept: the base).

    A swept frequency is set first and Gamma after it, so the slice keeps its Gamma (the amplitudes
    scale as 1/f^2); without one the paddle is built as before frequencies were sweepable.
    """
    gammas, frequencies = sweep.get(EXCITATION_GAMMA_KEY), sweep.get(EXCITATION_FREQUENCY_KEY)
    if frequencies is None:
        return paddle if gammas is None else paddle.replace(gamma=gammas[gamma])
    return paddle.replace(frequency=frequencies[frequency]).replace(
        gamma=paddle.gamma if gammas is None else gammas[gamma])


def _snake(lengths: Sequence[int]) -> list[tuple[int, ...]]:
    """Every index of a grid of ``lengths``, each a neighbour of the one before (a boustrophedon path).

    >>> _snake([2, 3])
    [(0, 0), (0, 1), (0, 2), (1, 2), (1, 1), (1, 0)]
    """
    path: list[tuple[int, ...]] = [()]
    for n in lengths:
        path = [(*head, j) for i, head in enumerate(path) for j in (range(n) if i % 2 == 0 else range(n - 1, -1, -1))]
    return path


def _excitation_table(check: _Checker, section: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    """The [excitation] section in canonical order, every default written (its hashed form)."""
    kind = section.get("kind", "sinusoid")
    defaults = {"sinusoid": (("kind", "sinusoid"), ("gamma", None), ("amplitude", None), ("frequency", None),
                             ("phase", 0.0)),
                "harmonics": (("kind", "harmonics"), ("amplitudes", None), ("harmonics", None), ("phases", None),
                              ("frequency", None)),
                "piecewise": (("kind", "piecewise"), ("durations", None), ("accelerations", None),
                              ("start_position", 0.0), ("start_velocity", 0.0))}
    if kind not in defaults:  # excitation_from_mapping names the kinds (and refuses unknown keys) first
        return tuple(section.items())
    table = []
    for key, default in defaults[kind]:
        value = section.get(key, default)
        if value is not None:
            table.append((key, tuple(value) if isinstance(value, (list, tuple)) else value))  # hashable
    return tuple(table) + tuple((key, value) for key, value in section.items() if key not in dict(defaults[kind]))


def _parameters(check: _Checker, values: Mapping[tuple[str, str], Any]) -> ModelParameters:
    # The schema has checked each value's type and range; the kernel's constructor checks them again
    # (the same ranges), and its message is translated to the spec key.
    fields = {name: values[section, key] for (section, key), name in PARAMETER_KEYS.items()}
    return check.build(ModelParameters, fields, {name: f"[{s}] {k}" for (s, k), name in PARAMETER_KEYS.items()})


def _sweep(check: _Checker, values: Mapping[tuple[str, str], Any], parameters: ModelParameters):
    sweep = []
    for key, dim in SWEEPABLE_KEYS.items():  # atlas dimension order, whatever the file's order
        axis = values["sweep", f'"{key}"']
        if axis is None:
            continue
        label = f'[sweep] "{key}"'
        for position, value in enumerate(axis):
            check.build(ModelParameters, {**parameters.as_dict(), dim: value}, {dim: f"{label}[{position}]"})
        sweep.append((key, tuple(axis)))
    return tuple(sweep)


def _grid(check, values, parameters, settings, sweep, lowest=None) -> tuple[GridAxis, GridAxis]:
    # MODEL.md section 5: x in [-A, h_max], |v| <= sqrt(2 g (h_max + A)). A swept stroke takes the
    # largest A, so the one (x, v) grid of the atlas covers the set R of every slice. ``lowest``: an
    # excitation's lowest paddle position [m] in place of -A.
    stroke = max(dict(sweep).get("chaos.stroke", (parameters.stroke,))) if lowest is None else -lowest
    speed = math.sqrt(2 * parameters.gravity * (settings.height_limit + stroke))
    defaults = {"x": (-stroke, settings.height_limit), "v": (-speed, speed)}
    axes = []
    for name in ("x", "v"):
        low, high = values["grid", f"{name}.min"], values["grid", f"{name}.max"]
        defaulted = low is DERIVED or high is DERIVED
        low = defaults[name][0] if low is DERIVED else low
        high = defaults[name][1] if high is DERIVED else high
        n = values["grid", f"{name}.n"]
        if not low < high:
            raise SpecError(f"{check.source}: [grid] {name} has min = {low!r} >= max = {high!r}; min must be below max")
        _check_spacing(check, name, low, high, n, defaulted=defaulted)
        axes.append(GridAxis(low, high, n))
    return axes[0], axes[1]


def _check_spacing(check: _Checker, name: str, low: float, high: float, n: int, defaulted: bool = False) -> None:
    """Refuse a grid axis whose coordinates are not finite, distinct, uniform floats (see MIN_SPACING)."""
    origin = (" (a default bound, derived from [model] gravity, [chaos] stroke and [simulation] height_limit; "
              "give min and max explicitly)") if defaulted else ""
    for bound, value in (("min", low), ("max", high)):
        if abs(value) > MAX_COORDINATE:
            raise check.fail(f"[grid] {name}.{bound}", value, f"|{bound}| must be at most {MAX_COORDINATE:g}{origin}")
    spacing = (high - low) / (n - 1)
    needed = max(MIN_SPACING, MIN_RELATIVE_SPACING * max(abs(low), abs(high)))
    if not spacing >= needed:
        raise SpecError(
            f"{check.source}: [grid] {name} = {{ min = {low!r}, max = {high!r}, n = {n} }} has spacing {spacing!r}, "
            f"below {needed!r} (the larger of {MIN_SPACING:g} and {MIN_RELATIVE_SPACING:g} times the largest "
            f"|coordinate|): its points would not be distinct, uniform floats; widen the axis or lower n{origin}"
        )


def _check_designs(check: _Checker, parameters: ModelParameters, sweep) -> None:
    """Build the stabilizing design at every sweep point now, not at build time; name the keys that fail it.

    The design depends on gravity, restitution and the [stabilizing] keys only, so the product of
    their swept values is checked (the chaos and transfer pieces close for any valid value).
    """
    design_fields = ("gravity", "restitution", "apex_height", "impact_acceleration", "start_velocity_factor")
    labels = {name: f"[{section}] {key}" for (section, key), name in PARAMETER_KEYS.items()}
    axes = []
    for name in design_fields:
        swept = next(((key, values) for key, values in sweep if SWEEPABLE_KEYS[key] == name), None)
        if swept is None:
            axes.append([(labels[name], name, getattr(parameters, name))])
        else:
            key, values = swept
            axes.append([(f'[sweep] "{key}"[{i}]', name, value) for i, value in enumerate(values)])
    for point in itertools.product(*axes):
        try:
            StabilizingDesign(parameters.replace(**{name: value for _, name, value in point}))
        except BasinAtlasError as error:
            where = ", ".join(f"{label} = {value!r}" for label, _, value in point)
            raise SpecError(f"{check.source}: no stabilizing design at {where}: {error}") from None


def _check_size(check: _Checker, spec: AtlasSpec) -> None:
    """Refuse an atlas with more than MAX_GRID_POINTS points or MAX_TILES tiles (before any plan is made)."""
    lengths = [len(values) for values in spec.parameter_axes().values()] + [len(spec.phases)]
    slices = math.prod(lengths)
    points = slices * spec.grid_x.n * spec.grid_v.n
    tiles = slices * -(-spec.grid_x.n // spec.tile_x) * -(-spec.grid_v.n // spec.tile_v)
    shape = " x ".join(map(str, [*lengths, spec.grid_x.n, spec.grid_v.n]))
    if points > MAX_GRID_POINTS:
        raise SpecError(f"{check.source}: the atlas has {points:,} grid points ({shape}), more than the limit "
                        f"{MAX_GRID_POINTS:,}; lower [grid] n, the [sweep] lists or [switch] phase")
    if tiles > MAX_TILES:
        raise SpecError(f"{check.source}: the atlas has {tiles:,} tiles, more than the limit {MAX_TILES:,}; "
                        "raise [tiles] x and v (a tile of 256 x 256 points is typical)")
    tile_points = min(spec.tile_x, spec.grid_x.n) * min(spec.tile_v, spec.grid_v.n)
    if tile_points > MAX_TILE_POINTS:
        raise SpecError(f"{check.source}: [tiles] x = {spec.tile_x}, v = {spec.tile_v} makes tiles of {tile_points:,} "
                        f"points, more than the limit {MAX_TILE_POINTS:,} (a worker holds about "
                        f"{WORKER_BYTES_PER_POINT} B per point of its tile); lower [tiles] x or v")
    if slices > MAX_SLICES:
        raise SpecError(f"{check.source}: the atlas has {slices:,} (parameter point, phase) slices ({shape[:-2]}...), "
                        f"more than the limit {MAX_SLICES:,}; shorten the [sweep] lists or [switch] phase")


#: Up to this many (sweep point, phase) slices every switched paddle is built whole (about 2 ms each);
#: beyond, each one's pieces are (the design, the chaos stroke, the transfer; designs and strokes
#: shared between points once), so a 20,000-slice sweep is checked in seconds too.
WHOLE_PADDLES = 500


def _check_buildable(check: _Checker, spec: AtlasSpec) -> None:
    """Build what every tile will build, now, before any store exists: the switched paddle of every
    (sweep point, phase) and the orbit catalogue of every stabilizing design (MAX_SLICES bounds the work).

    A value that passes every range yet leaves a paddle that cannot be built (``[model] gravity =
    1e-12``: the cycle does not close in floats; ``[stabilizing] apex_height = 1e-300``: the
    catalogue's Jacobian is not finite) is refused here, naming the sweep point.
    """
    whole = len(spec.parameter_indices()) * len(spec.phases) <= WHOLE_PADDLES
    designs: dict = {}
    strokes: dict = {}
    for index in spec.parameter_indices():
        params = spec.parameters_at(index)
        where = _point_label(spec, index)
        design_key = (params.gravity, params.stabilizing_restitution, params.apex_height, params.impact_acceleration,
                      params.start_velocity_factor)
        try:
            if design_key not in designs:
                design = designs[design_key] = StabilizingDesign(params)
                check_flight("[stabilizing] apex_height", params.apex_height, period=design.period,
                             gravity=params.gravity, height=spec.settings.height_limit + params.stroke)
                _finite_catalogue(orbit_catalogue(params, spec.settings))
            design = designs[design_key]
            for phase in spec.phases:
                if whole:
                    SwitchedPaddle(params, phase)
                    continue
                stroke_key = (params.stroke, params.chaos_acceleration)
                if stroke_key not in strokes:
                    strokes[stroke_key] = chaos_trajectory(params.stroke, params.chaos_acceleration)
                chaos = strokes[stroke_key]
                position, velocity, _ = chaos.state(phase * chaos.period)
                transfer_trajectory(position, velocity, design.bottom_position, params.transition_acceleration)
        except (BasinAtlasError, ArithmeticError, np.linalg.LinAlgError) as error:
            message = str(error) if isinstance(error, BasinAtlasError) else f"{type(error).__name__}: {error}"
            raise SpecError(f"{check.source}: the paddle or the orbit catalogue cannot be built at {where}: "
                            f"{message}") from None


def _finite_catalogue(catalogue) -> None:
    for orbit in catalogue:
        for name, value in orbit._asdict().items():
            if isinstance(value, float) and math.isinf(value):
                raise BasinAtlasError(f"orbit {orbit.name}: {name} = {value!r} is not finite")


def _point_label(spec: AtlasSpec, index: tuple[int, ...]) -> str:
    """``[model] restitution = 0.8, ...`` for the swept values of a sweep point (the base values when unswept)."""
    swept = dict(spec.sweep)
    parts = [f'[sweep] "{key}"[{i}] = {swept[key][i]!r}'
             for key, i in zip(SWEEPABLE_KEYS, _sweep_positions(spec, index), strict=True) if key in swept]
    return ", ".join(parts) if parts else "the spec's parameters"


def _sweep_positions(spec: AtlasSpec, index: tuple[int, ...]) -> tuple[int, ...]:
    by_dim = dict(zip(PARAMETER_DIMS, index, strict=True))
    return tuple(by_dim[dim] for dim in SWEEPABLE_KEYS.values())


def _cluster(values: Mapping[tuple[str, str], Any]) -> ClusterSpec:
    slurm = {key: values["cluster.slurm", key] for key in _SLURM_KEYS}
    slurm["job_extra_directives"] = tuple(slurm["job_extra_directives"])
    return ClusterSpec(
        kind=values["cluster", "kind"], workers=values["cluster", "workers"], scheduler=values["cluster", "scheduler"],
        retries=values["cluster", "retries"], worker_timeout=values["cluster", "worker_timeout"],
        slurm=SlurmSpec(**slurm),
    )


class _Checker:
    """Type and range checks whose errors name the spec source and key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, label: str, value: Any, expected: str) -> SpecError:
        return SpecError(f"{self.source}: {label} = {short_repr(value)} is invalid: {expected}")

    def known_keys(self, table: Mapping[str, Any], valid: tuple[str, ...], where: str) -> None:
        for key in table:
            if key not in valid:
                raise SpecError(f"{self.source}: unknown key {key!r} in {where}; valid keys there are {list(valid)}")

    def table(self, data: Mapping[str, Any], name: str, where: str | None = None) -> Mapping[str, Any]:
        value = data.get(name, {})
        if not isinstance(value, Mapping):
            raise self.fail(where or f"[{name}]", value, "expected a table")
        return value

    def real(self, value: Any, label: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(label, value, f"expected a number, got {type(value).__name__}")
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range, e.g. 400 nines
            raise self.fail(label, value, "expected a finite number; it is too large for a float") from None
        if not math.isfinite(number):
            raise self.fail(label, value, "expected a finite number")
        return number

    def integer(self, value: Any, label: str, low: int, high: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(label, value, f"expected an integer, got {type(value).__name__}")
        if value < low or (high is not None and value > high):
            bound = f"in [{low}, {high}]" if high is not None else f">= {low}"
            raise self.fail(label, value, f"expected an integer {bound}")
        return value

    def string(self, value: Any, label: str) -> str:
        if not isinstance(value, str):
            raise self.fail(label, value, f"expected a string, got {type(value).__name__}")
        return value

    def increasing_list(self, value, label, low=None, high=None, valid="") -> tuple[float, ...]:
        if not isinstance(value, list) or not value:
            raise self.fail(label, value, f"expected a non-empty list; {valid}")
        numbers = tuple(self.real(item, f"{label}[{i}]") for i, item in enumerate(value))
        for i, number in enumerate(numbers):
            if (low is not None and number < low) or (high is not None and number >= high):
                raise self.fail(f"{label}[{i}]", number, f"outside [{low}, {high}); {valid}")
        if any(b <= a for a, b in itertools.pairwise(numbers)):
            raise self.fail(label, value, f"values must be strictly increasing (they become an atlas axis); {valid}")
        return numbers

    def build(self, constructor, values: dict[str, Any], labels: dict[str, str]):
        """Construct a kernels parameter bundle; re-raise its range error under the spec key."""
        try:
            return constructor(**values)
        except ValueError as error:
            name = str(error).split("=", 1)[0]
            label = labels.get(name, name)
            raise SpecError(f"{self.source}: {label} is invalid: {error}") from None


def toml_key(key: str) -> str:
    """``key`` as a TOML key: bare when it is letters, digits and underscores, else quoted."""
    return key if key.replace("_", "").isalnum() else toml_value(key)


def toml_value(value: Any) -> str:
    """``value`` (bool, int, finite float, str, list or mapping of those) as TOML text that reads back equal.

    >>> print(toml_value({"phase": [0.75, 0.5], "workers": 4, "local": True, "kind": "slurm"}))
    { phase = [0.75, 0.5], workers = 4, local = true, kind = "slurm" }
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest round-trip form; always valid TOML for finite floats
    if isinstance(value, str):
        escaped = []
        for char in value:
            if char in '"\\':
                escaped.append("\\" + char)
            elif ord(char) < 0x20 or ord(char) == 0x7F:
                escaped.append(f"\\u{ord(char):04x}")
            else:
                escaped.append(char)
        return '"' + "".join(escaped) + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(item) for item in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def _cluster_toml(cluster: ClusterSpec) -> list[str]:
    lines = ["[cluster]", f"kind = {toml_value(cluster.kind)}", f"retries = {cluster.retries}",
             f"worker_timeout = {cluster.worker_timeout!r}"]
    if cluster.workers is not None:
        lines.append(f"workers = {cluster.workers}")
    if cluster.scheduler is not None:
        lines.append(f"scheduler = {toml_value(cluster.scheduler)}")
    lines += ["", "[cluster.slurm]"]
    for key in _SLURM_KEYS:
        value = getattr(cluster.slurm, key)
        if value is not None:
            lines.append(f"{key} = {toml_value(value)}")
    return lines
