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
from ..atlas.plots import basin_figure
from ..kernels.labels import LABEL_NAMES
from ..pipeline.plan import TilePlan
from ..pipeline.spec import AtlasSpec
from .layout import DATACITE_NAME, FIGURES_DIR, MANIFEST_NAME, STAC_NAME, ZARR_NAME, ZIP_NAME
from .metadata import PUBLISHER, PublicationInfo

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
        basin = dataset.label.isel(dict(zip(schema.DIMS[:6], grid_slice.index)))
        figure = basin_figure(basin.load())
        name = f"{FIGURES_DIR}/basins-{grid_slice.slice_id}.png"
        figure.savefig(figures_dir.parent / name, dpi=110)
        written.append((grid_slice.slice_id, name))
    return written


def _slice_description(spec: AtlasSpec, slice_id: str) -> str:
    """The swept values of one slice (``restitution=0.8, phase=0.75``), or "the only slice"."""
    index = [int(part) for part in slice_id.split(".")]
    parts = []
    for dim, position in zip(schema.DIMS[:6], index):
        values = spec.phases if dim == "phase" else spec.axis_values(dim)
        if len(values) > 1:
            parts.append(f"{dim}={values[position]:g}")
    return ", ".join(parts) or "the only slice"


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
    codes = sorted(LABEL_NAMES)
    lines = [f"# {attrs.get('title')} (version {version})", "", str(attrs.get("summary", "")), "",
             "## What it is", "",
             f"A zarr v3 atlas ({ZARR_NAME}{' and ' + ZIP_NAME if has_zip else ''}) of the orbit reached from every "
             "grid state (x, v) at the switching instant, per switching phase and model parameters. "
             "Variables: `label` (int8, MODEL.md section 4 codes, CF flags), `steps` (int16, impact index of the "
             "decision), `margin` (int8, per orbit: Chebyshev distance in cells to the basin edge), and the orbit "
             "catalogue (`orbit_*`).", "",
             "| axis | points | first | last | units |", "|---|---|---|---|---|"]
    for dim in schema.DIMS:
        values = np.asarray(coords[dim], dtype=np.float64)
        lines.append(f"| {dim} | {values.size} | {values[0]:.6g} | {values[-1]:.6g} | "
                     f"{schema.COORDINATE_ATTRS[dim].get('units', '1')} |")
    lines += ["", "## How it was computed", "",
              f"- Model: MODEL.md of basin-atlas; the full spec is the `spec_toml` attribute, spec hash "
              f"`{attrs.get('spec_hash')}`.",
              f"- Simulation: at most {spec.settings.max_impacts if hasattr(spec.settings, 'max_impacts') else '?'} "
              f"impacts per state, orbit tolerance {getattr(spec.settings, 'orbit_tolerance', '?')}, height limit "
              f"{getattr(spec.settings, 'height_limit', '?')} m, rest interval {getattr(spec.settings, 'rest_interval', '?')} s.",
              f"- Code: basin-atlas {attrs.get('basin_atlas_version')}, kernels fingerprint "
              f"`{attrs.get('kernels_fingerprint')}` (strict IEEE arithmetic: bit-identical on every machine).",
              f"- {len(plan.tiles)} tiles in {len(plan.slices())} slices; history:", "", "```",
              str(attrs.get("history", "")), "```", "",
              "## How it was validated", ""]
    lines += [f"- {check}" for check in checks]
    lines += ["", "## Label fractions per slice", "",
              "| slice | " + " | ".join(LABEL_NAMES[code] for code in codes) + " |",
              "|---|" + "---|" * len(codes)]
    for slice_id, slice_counts in sorted(counts.items()):
        total = max(sum(slice_counts), 1)
        lines.append(f"| {slice_id} ({_slice_description(spec, slice_id)}) | "
                     + " | ".join(f"{slice_counts[code + 1] / total:.4f}" for code in codes) + " |")
    if figures:
        lines += ["", "## Basins", ""]
        lines += [f"![basins of slice {slice_id}]({path})" for slice_id, path in figures]
    lines += ["", "## Open it", "", "```python", "import xarray as xr",
              f'atlas = xr.open_zarr("{ZARR_NAME}")   # or an https:// or s3:// URL of it',
              "basin = atlas.label[0, 0, 0, 0, 0, 0].load()  # first (x, v) slice; .sel(phase=..., restitution=...)",
              "```", "", "## How to cite", "",
              f"{'; '.join(c.name for c in creators)} ({info.issued.year}). *{attrs.get('title')}*, version {version}. "
              f"{PUBLISHER}. Dataset, licence {info.license_id} ({info.license_url}). "
              "Computed with basin-atlas after T. Sutter, A Dynamical Approach to Create Different Juggling Patterns "
              "Using Chaos, ETH Zurich, 2010.", "",
              f"Files: `{MANIFEST_NAME}` (`sha256sum -c {MANIFEST_NAME}`), `{DATACITE_NAME}` (DataCite 4.5), "
              f"`{STAC_NAME}` (STAC with the datacube extension). `basin-atlas verify DIR` re-checks all of it.", ""]
    return "\n".join(lines)
