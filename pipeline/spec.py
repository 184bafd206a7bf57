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
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..atlas.model import MODEL_KEYS as PARAMETER_KEYS  # the spec format's names, one home
from ..atlas.model import SIMULATION_KEYS
from ..atlas.schema import PARAMETER_DIMS as SCHEMA_PARAMETER_DIMS
from ..kernels import ModelParameters, SimulationSettings, StabilizingDesign
from ..kernels.errors import BasinAtlasError
from ..kernels.params import CLASSIFICATIONS, short_repr
from .cluster import ClusterSpec, SlurmSpec

__all__ = [
    "AtlasSpec",
    "ClusterSpec",
    "GridAxis",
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

DEFAULT_TITLE = "Bouncing-ball basin atlas: thesis reference setup"
DEFAULT_PHASES = (0.75,)
DEFAULT_TILE = 256
DEFAULT_GRID_POINTS = 512

#: The five parameter dimensions of the atlas, in order (the atlas adds phase, x, v after them).
PARAMETER_DIMS: tuple[str, ...] = SCHEMA_PARAMETER_DIMS

#: Sweepable dotted spec keys -> atlas dimension (= ModelParameters field), in atlas dimension order:
#: the spec keys (atlas.model.MODEL_KEYS) of the schema's parameter dimensions.
SWEEPABLE_KEYS: dict[str, str] = {
    f"{section}.{key}": field
    for dim in PARAMETER_DIMS
    for (section, key), field in PARAMETER_KEYS.items()
    if field == dim
}

GRID_AXIS_KEYS = ("min", "max", "n")

# Parse-time bounds of an atlas: a spec outside them is refused before anything is planned, so no
# spec can make planning run for minutes or ask for an unbounded allocation. They are far above
# any real atlas: a 10^5-tile sweep of 1024^2 tiles (10^11 points) is valid.
#: Most grid points along x or along v.
MAX_AXIS_POINTS = 2**20
#: Most points of the whole atlas (every parameter axis, phase, x and v): 2^40, about 1.1e12.
MAX_GRID_POINTS = 2**40
#: Most tiles (chunks, write tasks, ledger records) of one atlas.
MAX_TILES = 10**6
#: Largest |min| or |max| of a grid axis [m or m/s]: squares and energies stay finite floats.
MAX_COORDINATE = 1e9
#: Smallest grid spacing relative to the axis's largest |coordinate|: a linspace stays uniform to
#: well within the query layer's tolerance (1e-6 of a spacing) despite round-off (~1e-16).
MIN_RELATIVE_SPACING = 1e-8
#: Smallest grid spacing [m or m/s]; far below any physical resolution, far above underflow.
MIN_SPACING = 1e-12
#: Bounds of the execution settings in [cluster] (a typo of 10**9 workers must not start them).
MAX_WORKERS = 10_000
MAX_RETRIES = 100
CLUSTER_KINDS = ("local", "slurm")

#: Section -> its keys, in canonical (spec file) order; the model sections come from MODEL_KEYS.
_SECTIONS = {
    **{section: tuple(key for (s, key) in PARAMETER_KEYS if s == section)
       for section in dict.fromkeys(section for section, _ in PARAMETER_KEYS)},
    "switch": ("phase",),
    "grid": ("x", "v"),
    "simulation": SIMULATION_KEYS,
    "sweep": tuple(SWEEPABLE_KEYS),
    "tiles": ("x", "v"),
    "cluster": tuple(field.name for field in dataclasses.fields(ClusterSpec)),
}
_TOP_LEVEL_KEYS = ("title", *_SECTIONS)
_SLURM_KEYS = tuple(field.name for field in dataclasses.fields(SlurmSpec))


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

    def axis_values(self, dim: str) -> tuple[float, ...]:
        """Values of a parameter dimension or of ``"phase"``; an unswept parameter has its base value."""
        if dim == "phase":
            return self.phases
        if dim not in PARAMETER_DIMS:
            raise BasinAtlasError(f"dim={dim!r} is not an atlas parameter axis; valid axes are {[*PARAMETER_DIMS, 'phase']}")
        swept = {SWEEPABLE_KEYS[key]: values for key, values in self.sweep}
        return swept.get(dim, (getattr(self.parameters, dim),))

    def parameter_axes(self) -> dict[str, tuple[float, ...]]:
        """The five parameter dimensions and their values, in atlas order."""
        return {dim: self.axis_values(dim) for dim in PARAMETER_DIMS}

    def coordinates(self) -> dict[str, Any]:
        """The values of every atlas dimension, in atlas order: the five parameters, phase, x [m], v [m/s]."""
        return {**self.parameter_axes(), "phase": self.phases, "x": self.x(), "v": self.v()}

    def parameters_at(self, index: tuple[int, ...]) -> ModelParameters:
        """The model parameters at an index into the five parameter axes (atlas order)."""
        values = {dim: self.axis_values(dim)[i] for dim, i in zip(PARAMETER_DIMS, index, strict=True)}
        return self.parameters.replace(**values)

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
        for section, keys in _SECTIONS.items():
            if section == "cluster":
                continue
            lines += ["", f"[{section}]"]
            for key in keys:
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
STUDY_SPEC_NAMES = ("feasibility", "stability")


def builtin_spec_names() -> list[str]:
    """Names of the built-in atlas specs, e.g. ``["attractor", "reference"]`` (not the study specs).

    >>> "reference" in builtin_spec_names()
    True
    """
    names = (path.stem for path in BUILTIN_SPEC_FOLDER.glob("*.toml"))
    return sorted(name for name in names if name not in STUDY_SPEC_NAMES)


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
    if not path.exists() and text in builtin_spec_names():
        return parse_spec(builtin_spec_text(text), source=f"built-in spec {text!r}")
    if not path.exists() and not text.endswith(".toml") and "/" not in text:
        raise SpecError(f"spec={text!r} is neither a spec file nor a built-in spec; built-in specs are "
                        f"{builtin_spec_names()}")  # fmt: skip
    try:
        toml = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SpecError(f"cannot read spec file {str(path)!r}: {error.strerror}") from None
    return parse_spec(toml, source=str(path))


def parse_spec(text: str, source: str = "<spec>") -> AtlasSpec:
    """Parse and validate spec TOML text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{source}: not valid TOML: {error}") from None
    return spec_from_mapping(data, source=source)


def spec_from_mapping(data: Mapping[str, Any], source: str = "<spec>") -> AtlasSpec:
    """Validate a parsed spec (nested mappings as from ``tomllib``) and fill in every default."""
    check = _Checker(source)
    check.known_keys(data, _TOP_LEVEL_KEYS, where="the top level")
    sections = {name: check.table(data, name) for name in _SECTIONS}
    for name, keys in _SECTIONS.items():
        check.known_keys(sections[name], keys, where=f"[{name}]")

    title = check.string(data.get("title", DEFAULT_TITLE), "title")
    parameters = _parameters(check, sections)
    settings = _settings(check, sections["simulation"])
    phases = check.increasing_list(
        sections["switch"].get("phase", list(DEFAULT_PHASES)), "[switch] phase", low=0.0, high=1.0,
        valid="switching phases are fractions of the chaos period in [0, 1), e.g. phase = [0.75]",
    )
    sweep = _sweep(check, sections["sweep"], parameters)
    _check_designs(check, parameters, sweep)
    grid_x, grid_v = _grid(check, sections["grid"], parameters, settings, sweep)
    tiles = sections["tiles"]
    tile_x = check.integer(tiles.get("x", DEFAULT_TILE), "[tiles] x", low=1, high=MAX_AXIS_POINTS)
    tile_v = check.integer(tiles.get("v", DEFAULT_TILE), "[tiles] v", low=1, high=MAX_AXIS_POINTS)
    cluster = _cluster(check, sections["cluster"])
    spec = AtlasSpec(title, parameters, settings, phases, grid_x, grid_v, sweep, tile_x, tile_v, cluster)
    _check_size(check, spec)
    return spec


def _parameters(check: _Checker, sections: Mapping[str, Mapping[str, Any]]) -> ModelParameters:
    defaults = ModelParameters()
    values = {}
    for (section, key), name in PARAMETER_KEYS.items():
        value = sections[section].get(key, getattr(defaults, name))
        # [model] design_restitution is optional: absent (None), the design follows [model] restitution.
        values[name] = None if value is None else check.real(value, f"[{section}] {key}")
    # The kernel's constructor owns the valid ranges; translate its message to the spec key.
    return check.build(ModelParameters, values, {name: f"[{s}] {k}" for (s, k), name in PARAMETER_KEYS.items()})


def _settings(check: _Checker, table: Mapping[str, Any]) -> SimulationSettings:
    defaults = SimulationSettings()
    values = {}
    for key in SIMULATION_KEYS:
        value = table.get(key, getattr(defaults, key))
        label = f"[simulation] {key}"
        if key == "max_impacts":
            values[key] = check.integer(value, label, low=1)
        elif key == "classification":
            values[key] = check.string(value, label)
            if values[key] not in CLASSIFICATIONS:
                raise SpecError(f"{check.source}: {label} = {value!r} is not valid; valid modes are "
                                f"{list(CLASSIFICATIONS)} (MODEL.md sections 4 and 9)")
        else:
            values[key] = check.real(value, label)
    return check.build(SimulationSettings, values, {key: f"[simulation] {key}" for key in SIMULATION_KEYS})


def _sweep(check: _Checker, table: Mapping[str, Any], parameters: ModelParameters):
    sweep = []
    for key, dim in SWEEPABLE_KEYS.items():  # atlas dimension order, whatever the file's order
        if key not in table:
            continue
        label = f'[sweep] "{key}"'
        values = check.increasing_list(table[key], label, valid="a list of increasing values")
        for position, value in enumerate(values):
            check.build(ModelParameters, {**parameters.as_dict(), dim: value}, {dim: f"{label}[{position}]"})
        sweep.append((key, values))
    return tuple(sweep)


def _grid(check, table, parameters, settings, sweep) -> tuple[GridAxis, GridAxis]:
    # MODEL.md section 5: x in [-A, h_max], |v| <= sqrt(2 g (h_max + A)). A swept stroke takes the
    # largest A, so the one (x, v) grid of the atlas covers the set R of every slice.
    stroke = max(dict(sweep).get("chaos.stroke", (parameters.stroke,)))
    speed = math.sqrt(2 * parameters.gravity * (settings.height_limit + stroke))
    defaults = {"x": (-stroke, settings.height_limit), "v": (-speed, speed)}
    axes = []
    for name in ("x", "v"):
        axis = check.table(table, name, where=f"[grid] {name}")
        check.known_keys(axis, GRID_AXIS_KEYS, where=f"[grid] {name}")
        low = check.real(axis.get("min", defaults[name][0]), f"[grid] {name}.min")
        high = check.real(axis.get("max", defaults[name][1]), f"[grid] {name}.max")
        n = check.integer(axis.get("n", DEFAULT_GRID_POINTS), f"[grid] {name}.n", low=2, high=MAX_AXIS_POINTS)
        if not low < high:
            raise SpecError(f"{check.source}: [grid] {name} has min = {low!r} >= max = {high!r}; min must be below max")
        _check_spacing(check, name, low, high, n, defaulted=not {"min", "max"} <= set(axis))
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


def _cluster(check: _Checker, table: Mapping[str, Any]) -> ClusterSpec:
    kind = check.string(table.get("kind", "local"), "[cluster] kind")
    if kind not in CLUSTER_KINDS:
        raise SpecError(f"{check.source}: [cluster] kind = {kind!r} is not valid; valid kinds are {list(CLUSTER_KINDS)}")
    workers = table.get("workers")
    scheduler = table.get("scheduler")
    slurm_table = check.table(table, "slurm", where="[cluster.slurm]")
    check.known_keys(slurm_table, _SLURM_KEYS, where="[cluster.slurm]")
    slurm = {}
    for key, value in slurm_table.items():
        label = f"[cluster.slurm] {key}"
        if key in ("cores", "processes", "jobs"):
            slurm[key] = check.integer(value, label, low=1, high=MAX_WORKERS)
        elif key == "job_extra_directives":
            if not isinstance(value, list):
                raise SpecError(f"{check.source}: {label} = {value!r} is not a list of strings")
            slurm[key] = tuple(check.string(item, label) for item in value)
        else:
            slurm[key] = check.string(value, label)
    return ClusterSpec(
        kind=kind,
        workers=None if workers is None else check.integer(workers, "[cluster] workers", low=1, high=MAX_WORKERS),
        scheduler=None if scheduler is None else check.string(scheduler, "[cluster] scheduler"),
        retries=check.integer(table.get("retries", 2), "[cluster] retries", low=0, high=MAX_RETRIES),
        worker_timeout=_positive(check, table.get("worker_timeout", ClusterSpec.worker_timeout),
                                 "[cluster] worker_timeout"),
        slurm=SlurmSpec(**slurm),
    )


#: Longest wait a spec may ask for [s]: a week (a bigger number only overflows the event loop's clock).
MAX_WAIT_SECONDS = 7 * 24 * 3600.0


def _positive(check: _Checker, value: Any, label: str) -> float:
    number = check.real(value, label)
    if not 0 < number <= MAX_WAIT_SECONDS:
        raise check.fail(label, value, f"expected a number of seconds in (0, {MAX_WAIT_SECONDS:g}]")
    return number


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
