"""The atlas spec's schema: one :class:`kernels.arguments.Key` per key of the TOML format.

Each entry gives the key's section, kind (type and valid range), default, unit and meaning. The
checks of :func:`pipeline.spec.spec_from_mapping` (unknown keys, types, ranges, and their
messages) are generated from :data:`SPEC_KEYS`, and so is the reference table of the docs
(:func:`spec_reference`, written to ``docs/reference/spec.md`` by :func:`write_spec_reference`,
``python -m basin_atlas.pipeline.schema_spec docs/reference/spec.md``).

Adding a key to the format is one entry here; the code that uses its value reads it by
``(section, name)`` from the checked values. Rules between keys (a grid's spacing, a design
that closes, the atlas's size) are checked after the schema, in :mod:`pipeline.spec`.
The study specs' sections (``[feasibility]``, ``[stability]``, ``[switching]``) are in
:data:`atlas.study_spec.STUDY_KEYS`; their table is part of the same reference page.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..atlas.model import MODEL_KEYS
from ..atlas.model_schema import MODEL_SECTION_KEYS, PARAMETER_KINDS
from ..atlas.schema import PARAMETER_DIMS
from ..atlas.study_spec import STUDY_KEYS
from ..kernels.arguments import (
    DERIVED,
    Address,
    Choice,
    Integer,
    Key,
    Optional,
    Real,
    RealList,
    Text,
    TextList,
    reference_table,
)
from ..kernels.budget import MAX_ALLOCATION_BYTES

__all__ = [
    "CLUSTER_KINDS",
    "EXCITATION_FREQUENCY_KEY",
    "EXCITATION_GAMMA_KEY",
    "EXCITATION_SPEC_KEYS",
    "MAX_AXIS_POINTS",
    "MAX_COORDINATE",
    "MAX_GRID_POINTS",
    "MAX_RETRIES",
    "MAX_SLICES",
    "MAX_SWEEP_VALUES",
    "MAX_TILES",
    "MAX_TILE_POINTS",
    "MAX_WAIT_SECONDS",
    "MAX_WORKERS",
    "MIN_RELATIVE_SPACING",
    "MIN_SPACING",
    "SCHEDULER_ADDRESS",
    "SPEC_KEYS",
    "SWEEPABLE_KEYS",
    "spec_reference",
    "write_spec_reference",
]

DEFAULT_TITLE = "Bouncing-ball basin atlas: thesis reference setup"
DEFAULT_PHASES = (0.75,)
DEFAULT_TILE = 256
DEFAULT_GRID_POINTS = 512

# Parse-time bounds of an atlas: a spec outside them is refused before anything is planned, so no
# spec can make planning run for minutes or ask for an unbounded allocation. They are far above
# any real atlas: a 10^5-tile sweep of 1024^2 tiles (10^11 points) is valid.
#: Most grid points along x or along v.
MAX_AXIS_POINTS = 2**20
#: Most points of the whole atlas (every parameter axis, phase, x and v): 2^40, about 1.1e12.
MAX_GRID_POINTS = 2**40
#: Most tiles (chunks, write tasks, ledger records) of one atlas.
MAX_TILES = 10**6
#: Worker bytes per tile point in flight (inputs, label, steps, encoded chunks; generous).
WORKER_BYTES_PER_POINT = 32
#: Most points of one tile: its worker memory (WORKER_BYTES_PER_POINT each) stays within one
#: allocation budget (kernels.budget), 2^25 points (a 4096 x 8192 tile) at 1 GiB.
MAX_TILE_POINTS = MAX_ALLOCATION_BYTES // WORKER_BYTES_PER_POINT
#: Most (parameter point, phase) slices: every one has its paddle and orbit catalogue built at parse
#: time (about 1 ms each), so a spec is checked within seconds.
MAX_SLICES = 20_000
#: Most values of one swept axis or of [switch] phase.
MAX_SWEEP_VALUES = MAX_SLICES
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
#: Longest wait a spec may ask for [s]: a week (a bigger number only overflows the event loop's clock).
MAX_WAIT_SECONDS = 7 * 24 * 3600.0

#: Sweepable dotted spec keys -> atlas dimension (= ModelParameters field), in atlas dimension order:
#: the spec keys (atlas.model.MODEL_KEYS) of the schema's parameter dimensions.
SWEEPABLE_KEYS: dict[str, str] = {
    f"{section}.{key}": field
    for dim in PARAMETER_DIMS
    for (section, key), field in MODEL_KEYS.items()
    if field == dim
}

#: The sweep key of an [excitation] spec's Gamma (MODEL.md 10); its atlas dimension is ``gamma``.
EXCITATION_GAMMA_KEY = "excitation.gamma"
#: The sweep key of an [excitation] spec's frequency f [Hz]; its atlas dimension is ``frequency`` (Gamma held).
EXCITATION_FREQUENCY_KEY = "excitation.frequency"

#: A dask scheduler's address, as distributed.Client takes it (checked before connecting: a malformed
#: one would make the client retry a name lookup for its whole timeout).
SCHEDULER_ADDRESS = Address(("tcp", "tls", "ws", "wss", "ucx"), port_required=False)

_SLURM_TEXT = Optional(Text(max_length=1024, empty=False))


def _grid_keys() -> list[Key]:
    keys = []
    for axis, unit, derived in (("x", "m", ("-max stroke", "[simulation] height_limit")),
                                ("v", "m/s", ("-sqrt(2 g (height_limit + max stroke))",
                                              "sqrt(2 g (height_limit + max stroke))"))):
        for bound, text in zip(("min", "max"), derived, strict=True):
            keys.append(Key("grid", f"{axis}.{bound}", Real(-MAX_COORDINATE, MAX_COORDINATE), DERIVED, unit,
                            f"{bound} of the inclusive {axis} linspace (MODEL.md 5)", derived=text))
        keys.append(Key("grid", f"{axis}.n", Integer(2, MAX_AXIS_POINTS), DEFAULT_GRID_POINTS, "points",
                        f"grid points along {axis}"))
    return keys


def _sweep_keys() -> list[Key]:
    keys = []
    for dotted, field in SWEEPABLE_KEYS.items():
        item = PARAMETER_KINDS[field][0]
        item = item.kind if isinstance(item, Optional) else item
        keys.append(Key("sweep", f'"{dotted}"', Optional(RealList(item, 1, MAX_SWEEP_VALUES, increasing=True)),
                        None, PARAMETER_KINDS[field][2],
                        f"values of {field} as an atlas axis (strictly increasing); absent: not swept"))
    return keys


#: Every key of the atlas spec, in canonical (spec file) order.
SPEC_KEYS: tuple[Key, ...] = (
    Key("", "title", Text(max_length=10_000, control=True), DEFAULT_TITLE, "-", "human title of the atlas (ACDD)"),
    *(key for key in MODEL_SECTION_KEYS if key.section != "simulation"),
    Key("switch", "phase", RealList(Real(0.0, 1.0, high_open=True), 1, MAX_SWEEP_VALUES, increasing=True),
        list(DEFAULT_PHASES), "chaos periods", "switching phases, fractions of the chaos period (0.75: bottom point)"),
    *_grid_keys(),
    *(key for key in MODEL_SECTION_KEYS if key.section == "simulation"),
    *_sweep_keys(),
    Key("tiles", "x", Integer(1, MAX_AXIS_POINTS), DEFAULT_TILE, "points", "tile size along x (one zarr chunk)"),
    Key("tiles", "v", Integer(1, MAX_AXIS_POINTS), DEFAULT_TILE, "points", "tile size along v (one zarr chunk)"),
    Key("cluster", "kind", Choice(CLUSTER_KINDS), "local", "-", "where tiles compute: a local cluster or SLURM",
        hashed=False),
    Key("cluster", "workers", Optional(Integer(1, MAX_WORKERS)), None, "threads",
        "tiles computing at once on the local cluster; absent: one per core", hashed=False),
    Key("cluster", "scheduler", Optional(SCHEDULER_ADDRESS), None, "-",
        "address of an existing dask scheduler (tcp://host:8786); overrides kind", hashed=False),
    Key("cluster", "retries", Integer(0, MAX_RETRIES), 2, "retries", "retries of a failed tile task", hashed=False),
    Key("cluster", "worker_timeout", Real(0.0, MAX_WAIT_SECONDS, low_open=True), 600.0, "s",
        "how long a build waits while the scheduler has no worker at all", hashed=False),
    Key("cluster.slurm", "queue", _SLURM_TEXT, None, "-", "SLURM partition", hashed=False),
    Key("cluster.slurm", "account", _SLURM_TEXT, None, "-", "SLURM account", hashed=False),
    Key("cluster.slurm", "cores", Integer(1, MAX_WORKERS), 1, "cores", "cores per job", hashed=False),
    Key("cluster.slurm", "processes", Integer(1, MAX_WORKERS), 1, "processes", "worker processes per job",
        hashed=False),
    Key("cluster.slurm", "memory", Text(max_length=64, empty=False), "2GB", "bytes", "memory per job ('4GB')",
        hashed=False),
    Key("cluster.slurm", "walltime", Text(max_length=64, empty=False), "01:00:00", "HH:MM:SS", "wall time per job",
        hashed=False),
    Key("cluster.slurm", "jobs", Integer(1, MAX_WORKERS), 1, "jobs", "SLURM jobs to start", hashed=False),
    Key("cluster.slurm", "job_extra_directives", TextList(Text(max_length=1024)), [], "-",
        "extra #SBATCH lines", hashed=False),
    Key("cluster.slurm", "local_directory", _SLURM_TEXT, None, "path", "worker scratch directory", hashed=False),
    Key("cluster.slurm", "log_directory", _SLURM_TEXT, None, "path", "SLURM log directory", hashed=False),
)

#: Keys only an [excitation] spec (MODEL.md 10) has besides :data:`SPEC_KEYS` (its [excitation] section
#: itself is checked by ``kernels.excitation.excitation_from_mapping``).
EXCITATION_SPEC_KEYS: tuple[Key, ...] = (
    Key("sweep", f'"{EXCITATION_GAMMA_KEY}"', Optional(RealList(Real(0.0, 1e6, low_open=True), 1, MAX_SWEEP_VALUES,
                                                                increasing=True)),
        None, "1", "values of the excitation's Gamma = A omega^2 / g as an atlas axis (strictly increasing); "
        "absent: not swept"),
    Key("sweep", f'"{EXCITATION_FREQUENCY_KEY}"', Optional(RealList(Real(0.0, 1e6, low_open=True), 1, MAX_SWEEP_VALUES,
                                                                    increasing=True)),
        None, "Hz", "values of the excitation's frequency f as an atlas axis (strictly increasing), at each slice's "
        "Gamma (the amplitudes scale as 1/f^2); refused with `amplitude =`, whose Gamma a frequency would change; "
        "absent: the one [excitation] frequency"),
)


def spec_reference() -> str:
    """The Markdown reference page of every spec key: the atlas spec's table, then the study specs'."""
    parts = [
        "# Spec reference\n",
        "Generated from the schema (`basin_atlas.pipeline.schema_spec.SPEC_KEYS` and "
        "`basin_atlas.atlas.study_spec.STUDY_KEYS`) by `python -m basin_atlas.pipeline.schema_spec`; "
        "do not edit by hand. Every key is optional; a missing key takes its default. A bool is never "
        "a number and a string never a number; non-finite numbers are refused.\n",
        "## Atlas spec (`basin-atlas build SPEC`)\n",
        reference_table(SPEC_KEYS),
        "Rules between keys, checked after the table: a grid axis needs min < max and a spacing of at "
        f"least max({MIN_SPACING:g}, {MIN_RELATIVE_SPACING:g} |coordinate|); the stabilizing design, the "
        "switched paddle and the orbit catalogue must be constructible at every sweep point and phase; "
        f"at most {MAX_GRID_POINTS:,} grid points, {MAX_TILES:,} tiles, {MAX_TILE_POINTS:,} points per tile "
        f"and {MAX_SLICES:,} (parameter point, phase) slices.\n",
        "## Excitation atlas spec (`basin-atlas build SPEC` with an `[excitation]` section, MODEL.md 10)\n",
        "A spec with an `[excitation]` section drives the paddle with x_p(t) = sum_j A_j sin(n_j 2 pi f t + phi_j): "
        "`kind = \"sinusoid\"` with `frequency` [Hz], `gamma` (A omega^2 / g) or `amplitude` [m], and `phase` [rad] "
        "(default 0); `kind = \"harmonics\"` with `amplitudes` [m], `harmonics` (integers >= 1), `phases` [rad] and "
        "`frequency`; or `kind = \"piecewise\"` with `durations` [s] (> 0), `accelerations` [m/s^2], `start_position` "
        "[m] and `start_velocity` [m/s] (default 0), an explicit periodic parabola whose cycle must close (its Gamma "
        "max |a_i| / g and frequency 1 / T are fixed: only `\"model.restitution\"` may be swept). Every amplitude and "
        "the frequency must be finite and > 0 (Gamma < 1 is valid: a resting ball never leaves, REST). Beside it only `[model]` `gravity` and `restitution`, `[simulation]` (classification "
        "`model` only), `[switch] phase` (here the paddle phase t0 / T of the initial states, default [0.0]), "
        "`[grid]`, `[tiles]`, `[cluster]` and these `[sweep]` keys are valid (`\"model.restitution\"` as above):\n",
        reference_table(EXCITATION_SPEC_KEYS),
        "## Study specs (`basin-atlas feasibility`, `basin-atlas stability`)\n",
        "A study spec holds the model sections above (`[model]`, `[stabilizing]`, `[chaos]`, "
        "`[transition]`, `[simulation]`) and its study's sections:\n",
        reference_table(STUDY_KEYS),
    ]
    return "\n".join(parts)


def write_spec_reference(path: str | Path) -> Path:
    """Write :func:`spec_reference` to ``path`` (the docs build calls it); return the path."""
    target = Path(path)
    target.write_text(spec_reference(), encoding="utf-8")
    return target


if __name__ == "__main__":  # python -m basin_atlas.pipeline.schema_spec [PATH]
    sys.stdout.write(f"{write_spec_reference(sys.argv[1] if len(sys.argv) > 1 else 'docs/reference/spec.md')}\n")
