"""The data card of a publication (``README.md``): what it is, how it was computed and validated, how to open and cite it.

Its basin figures (``figures/basins-<slice id>.png``) are drawn from the read copy, so they show
what a reader gets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from ..atlas import schema
from ..atlas.excitation_schema import EXCITATION_STATE_FRAME, orbit_meaning
from ..atlas.glossary import LABEL_MEANINGS, STATE_FRAME, UNITS, VARIABLE_MEANINGS
from ..atlas.plots import basin_figure
from ..kernels.certificate import CLASSIFICATION_MEANINGS
from ..kernels.labels import LABEL_NAMES
from ..pipeline.plan import TilePlan
from ..pipeline.spec import AtlasSpec
from .layout import DATACITE_NAME, FIGURES_DIR, MANIFEST_NAME, STAC_NAME, ZARR_NAME, ZIP_NAME
from .metadata import PUBLISHER, REPOSITORY_URL, PublicationInfo

__all__ = ["MAX_FIGURES", "basin_figures", "data_card"]

#: Basin figures on the card: the first slices, at most this many (they dominate a small publish's time).
MAX_FIGURES = 6


def basin_figures(zarr_root: Path, plan: TilePlan, figures_dir: Path) -> list[tuple[str, str]]:
    """Draw PNG basin maps of the first :data:`MAX_FIGURES` slices of the read copy into ``figures_dir``.

    Returns:
        (slice id, path of the PNG relative to the card) per figure.
    """
    figures_dir.mkdir(parents=True, exist_ok=True)
    dataset = xr.open_zarr(str(zarr_root), consolidated=True, chunks=None)
    written = []
    for grid_slice in plan.slices()[:MAX_FIGURES]:
        basin = dataset.label.isel(dict(zip(plan.dims[:-2], grid_slice.index)))
        figure = basin_figure(basin.load())
        name = f"{FIGURES_DIR}/basins-{grid_slice.slice_id}.png"
        figure.savefig(figures_dir.parent / name, dpi=110)
        written.append((grid_slice.slice_id, name))
    return written


def _slice_description(spec: AtlasSpec, slice_id: str) -> str:
    """The values that tell one slice from the others (``restitution=0.8, phase=0.75``); for an atlas of one
    slice, its phase and the five parameter values, so that no reader meets a bare ``0.0.0.0.0.0``."""
    index = [int(part) for part in slice_id.split(".")]
    selection = spec.dims[:-2]  # the thesis's six, or an [excitation] atlas's (MODEL.md 10)
    values = {dim: (spec.phases if dim == "phase" else spec.axis_values(dim))[position]
              for dim, position in zip(selection, index)}
    swept = [dim for dim in selection if len(spec.phases if dim == "phase" else spec.axis_values(dim)) > 1]
    return ", ".join(f"{dim}={values[dim]:g}" for dim in (swept or selection))


def _labels(spec: AtlasSpec) -> tuple[dict[int, str], dict[int, str]]:
    """(code -> name, code -> meaning) of the atlas's labels: MODEL.md 4's, or an [excitation] atlas's own orbits."""
    if spec.excitation is None:
        return dict(LABEL_NAMES), dict(LABEL_MEANINGS)
    names = schema.label_names(spec.orbits)
    orbit_codes = {code for _, code in spec.orbits}
    return names, {code: orbit_meaning(name) if code in orbit_codes else LABEL_MEANINGS[code]
                   for code, name in names.items()}


def _label_table(spec: AtlasSpec) -> list[str]:
    """The label codes, their names and meanings, as a Markdown table (MODEL.md section 4, in the card itself)."""
    names, meanings = _labels(spec)
    return (["| code | name | meaning |", "|---|---|---|"]
            + [f"| {code} | {names[code]} | {meanings[code]} |" for code in sorted(names)])


def _variable_table() -> list[str]:
    return (["| variable | type | units | meaning |", "|---|---|---|---|"]
            + [f"| `{name}` | {dtype} | {UNITS[name]} | {VARIABLE_MEANINGS[name]} |"
               for name, dtype in (("label", "int8"), ("steps", "int16"), ("margin", "int8, per orbit"))])


def data_card(info: PublicationInfo, spec: AtlasSpec, plan: TilePlan, *, coords: Mapping[str, Sequence[float]],
              counts: dict[str, list[int]], figures: Sequence[tuple[str, str]], checks: Sequence[str],
              has_zip: bool) -> str:
    """The publication's README.md (Markdown).

    Args:
        info: the publication's checked metadata.
        spec: the atlas's spec; plan: its tile plan.
        coords: the values of every dimension of ``atlas.schema.DIMS``.
        counts: slice id -> label counts of codes -1..10 (:func:`read_copy.write_read_copy`).
        figures: (slice id, PNG path) of the basin figures (:func:`basin_figures`), possibly none.
        checks: one sentence per check the publication passed.
        has_zip: whether the publication holds ``atlas.zarr.zip``.
    """
    attrs, version, creators = info.attrs, info.version, info.creators
    names, _ = _labels(spec)
    codes = sorted(names)
    lines = [f"# {attrs.get('title')} (version {version})", "", str(attrs.get("summary", "")), "",
             "## What it is", "",
             f"A zarr v3 atlas ({ZARR_NAME}{' and ' + ZIP_NAME if has_zip else ''}) of the orbit reached from every "
             "grid state (x, v) at the switching instant, per switching phase and model parameters, and the orbit "
             "catalogue (`orbit_*`, over the `orbit` dimension, whose coordinate holds the orbits' int8 label codes).",
             "", STATE_FRAME if spec.excitation is None else EXCITATION_STATE_FRAME, "", *_variable_table(), "",
             "Label codes (`label`; also the CF attributes `flag_values` and `flag_meanings`):", "", *_label_table(spec),
             "", "| axis | points | first | last | units |", "|---|---|---|---|---|"]
    for dim in plan.dims:
        values = np.asarray(coords[dim], dtype=np.float64)
        lines.append(f"| {dim} | {values.size} | {values[0]:.6g} | {values[-1]:.6g} | "
                     f"{schema.COORDINATE_ATTRS[dim].get('units', '1')} |")
    lines += ["", "## How it was computed", "",
              f"- Model: MODEL.md of basin-atlas; the full spec is the `spec_toml` attribute, spec hash "
              f"`{attrs.get('spec_hash')}`.",
              f"- Simulation: at most {spec.settings.max_impacts if hasattr(spec.settings, 'max_impacts') else '?'} "
              f"impacts per state, orbit tolerance {getattr(spec.settings, 'orbit_tolerance', '?')}, height limit "
              f"{getattr(spec.settings, 'height_limit', '?')} m, rest interval {getattr(spec.settings, 'rest_interval', '?')} s.",
              f"- Classification: `{attrs.get('classification', 'model')}`, "
              f"{CLASSIFICATION_MEANINGS.get(attrs.get('classification', 'model'), 'unknown')}.",
              f"- Code: basin-atlas {attrs.get('basin_atlas_version')}, kernels fingerprint "
              f"`{attrs.get('kernels_fingerprint')}` (strict IEEE arithmetic: bit-identical on every machine).",
              f"- {len(plan.tiles)} tiles in {len(plan.slices())} slices; history:", "", "```",
              str(attrs.get("history", "")), "```", "",
              "## How it was validated", ""]
    lines += [f"- {check}" for check in checks]
    lines += ["", "## Label fractions per slice", "",
              "Each slice is one (x, v) grid at fixed parameters and phase; the figures' files are named by the "
              f"slice's index along {', '.join(plan.dims[:-2])}.",
              "", "| slice | " + " | ".join(names[code] for code in codes) + " |",
              "|---|" + "---|" * len(codes)]
    for slice_id, slice_counts in sorted(counts.items()):
        total = max(sum(slice_counts), 1)
        lines.append(f"| {_slice_description(spec, slice_id)} | "
                     + " | ".join(f"{(slice_counts[code + 1] if code + 1 < len(slice_counts) else 0) / total:.4f}"
                                  for code in codes) + " |")
    if figures:
        lines += ["", "## Basins", ""]
        lines += [f"![basins at {_slice_description(spec, slice_id)}]({path})" for slice_id, path in figures]
    identifier = f"{attrs.get('naming_authority', PUBLISHER)}:{attrs.get('id', attrs.get('spec_hash'))}"
    lines += ["", "## Open it", "", "The directory with plain xarray (any zarr v3 reader works):", "", "```python",
              "import xarray as xr",
              f'atlas = xr.open_zarr("{ZARR_NAME}")   # or an https:// or s3:// URL of it',
              f"basin = atlas.label[{', '.join('0' for _ in plan.dims[:-2])}].load()  # first (x, v) slice; "
              ".sel(phase=..., restitution=...)",
              "```", ""]
    if has_zip:
        lines += [f"The zip ({ZIP_NAME}) opens without unpacking:", "", "```python", "import xarray as xr, zarr",
                  f'atlas = xr.open_zarr(zarr.storage.ZipStore("{ZIP_NAME}", mode="r"))',
                  f'# over HTTP: xr.open_zarr("zip::https://example.org/data/{ZIP_NAME}")',
                  "```", ""]
    lines += ["With basin-atlas (`pip install basin-atlas`), for the classifiers and figures:", "", "```python",
              "import basin_atlas", f'atlas = basin_atlas.open("{ZARR_NAME}")   # the directory, the zip, or a URL',
              "atlas.slice(phase=0.75).classify_one(0.1, -0.5, orbit=\"P11\", method=\"waa\")", "```", "",
              "**Hosting it over HTTP** needs a server that honours byte-range requests (nginx, Apache, an object "
              "store such as S3): zarr reads each shard's index, and fsspec the zip, by byte ranges. "
              "`python -m http.server` ignores them and sends whole files, so reads come back wrong (zarr reports "
              "\"Stored and computed checksum do not match\"; `basin_atlas.open` names the server as the cause).",
              "", "## How to cite", "",
              f"{'; '.join(c.name for c in creators)} ({info.issued.year}). *{attrs.get('title')}*, version {version}. "
              f"{PUBLISHER}. Dataset, licence {info.license_id} ({info.license_url}). Identifier `{identifier}` "
              f"(spec hash `{attrs.get('spec_hash')}`). Computed with basin-atlas ({REPOSITORY_URL}) after T. Sutter, "
              "A Dynamical Approach to Create Different Juggling Patterns Using Chaos, ETH Zurich, 2010.", "",
              "The identifier is the dataset's own (the spec hash names exactly what was computed); no DOI is "
              "minted by `basin-atlas publish`: once a repository mints one, cite it (it goes into "
              f"`{DATACITE_NAME}` as the `identifier`).", "",
              f"Files: `{MANIFEST_NAME}` (`sha256sum -c {MANIFEST_NAME}`), `{DATACITE_NAME}` (DataCite 4.5), "
              f"`{STAC_NAME}` (STAC with the datacube extension). `basin-atlas verify DIR` re-checks all of it.", ""]
    return "\n".join(lines)
