"""One (x, v) slice of an atlas for a controller: netCDF (CF/ACDD), npz, or a C header.

``export_slice(store, out, format=..., phase=..., **parameters)`` writes the slice's grid, label
codes, steps and per-orbit margin. The C header holds a static ``int8_t`` label table plus the
grid origin and spacing, and inline NNA and RA look-ups that transcribe ``kernels.interpolate``
(same cell rule, same snapping tolerance, same tie order), so a controller needs no Python.
"""

from __future__ import annotations

import datetime
import json
import logging
from pathlib import Path

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.interpolate import SNAP_TOLERANCE
from ..kernels.labels import LABEL_NAMES, ORBIT_NAMES, QUERY_ORBITS
from . import schema
from .query import open_atlas

__all__ = ["EXPORT_FORMATS", "export_slice"]

logger = logging.getLogger(__name__)

EXPORT_FORMATS = ("netcdf", "npz", "c-header")


def _slice_data(store, phase, parameters):
    atlas = open_atlas(store)
    atlas_slice = atlas.slice(phase=phase, **parameters)
    dataset = atlas.dataset
    selection = {dim: atlas_slice.selection.get(dim) for dim in schema.DIMS[:6]}
    steps = schema.select_slice(dataset.steps, selection).transpose("x", "v").values
    margin = np.stack([atlas_slice.margin(orbit, 1) for orbit in ORBIT_NAMES]).astype(np.int8)
    return atlas_slice, dataset, selection, steps, margin


def export_slice(store, out, *, format: str, phase: float | None = None, **parameters) -> Path:
    """Write one 2-D slice of the atlas at ``store`` into ``out`` in ``format`` (:data:`EXPORT_FORMATS`).

    Raises:
        BasinAtlasError: an unknown format, or a selection the atlas does not hold.
    """
    if format not in EXPORT_FORMATS:
        raise BasinAtlasError(f"--format {format!r} is not an export format; valid formats are {list(EXPORT_FORMATS)}")
    atlas_slice, dataset, selection, steps, margin = _slice_data(store, phase, parameters)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if format == "netcdf":
        _write_netcdf(out, atlas_slice, dataset, selection, steps, margin)
    elif format == "npz":
        np.savez_compressed(out, label=atlas_slice.labels, steps=steps, margin=margin,
                            x=np.asarray(dataset.x.values), v=np.asarray(dataset.v.values),
                            grid=np.array(atlas_slice.grid), orbit_names=np.array(ORBIT_NAMES),
                            orbit_codes=np.array(schema.ORBIT_CODES, dtype=np.int8),
                            label_codes=np.array(sorted(LABEL_NAMES), dtype=np.int8),
                            label_names=np.array([LABEL_NAMES[c] for c in sorted(LABEL_NAMES)]),
                            selection=json.dumps(atlas_slice.selection), spec_hash=str(dataset.attrs.get("spec_hash")))
    else:
        out.write_text(c_header(atlas_slice, dataset.attrs, guard=_guard(out)), encoding="utf-8")
    logger.info("exported the slice at %s of %s into %s (%s)", atlas_slice.selection, store, out, format)
    return out


def _typed(attrs: dict, dtype) -> dict:
    """CF: flag_values, valid_min and valid_max of the variable's own type."""
    typed = dict(attrs)
    for key in ("flag_values", "valid_min", "valid_max"):
        if key in typed:
            typed[key] = np.asarray(typed[key], dtype=dtype)
    typed.pop("_FillValue", None)
    return typed


def _write_netcdf(out, atlas_slice, dataset, selection, steps, margin) -> None:
    import xarray as xr

    # No axis="X"/"Y": CF would take the state axes for longitude and latitude.
    coords = {"x": ("x", np.asarray(dataset.x.values), schema.COORDINATE_ATTRS["x"]),
              "v": ("v", np.asarray(dataset.v.values), schema.COORDINATE_ATTRS["v"]),
              "orbit": ("orbit", np.array(schema.ORBIT_CODES, dtype=np.int8), _typed(schema.ORBIT_ATTRS, np.int8))}
    for dim in schema.DIMS[:6]:
        coords[dim] = ((), float(dataset[dim].values[schema.selection_index(dim, dataset[dim].values,
                                                                             selection.get(dim))]),
                       schema.COORDINATE_ATTRS[dim])
    label = np.asarray(atlas_slice.labels, dtype=np.int8)
    data = {
        "label": (("x", "v"), label, _typed(schema.LABEL_ATTRS, np.int8)),
        "steps": (("x", "v"), np.asarray(steps, dtype=np.int16), _typed(schema.STEPS_ATTRS, np.int16)),
        "margin": (("orbit", "x", "v"), margin, _typed({k: v for k, v in schema.MARGIN_ATTRS.items()
                                                         if k != "margin_limit_cells"}, np.int8)),
    }
    attrs = {key: value for key, value in dataset.attrs.items() if isinstance(value, (str, int, float))}
    stamp = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    attrs["history"] = schema.append_history(attrs.get("history"), f"exported the (x, v) slice at "
                                             f"{atlas_slice.selection} (basin-atlas export)", when=stamp)
    attrs["date_modified"] = stamp.isoformat()
    attrs["comment"] = "one (x, v) slice of a basin-atlas atlas; the full spec is in spec_toml"
    exported = xr.Dataset(data, coords=coords, attrs=attrs)
    encoding = {name: {"_FillValue": None} for name in [*exported.variables]}
    exported.to_netcdf(out, engine="netcdf4", format="NETCDF4", encoding=encoding)


def _guard(out: Path) -> str:
    stem = "".join(ch if ch.isalnum() else "_" for ch in out.name.upper())
    return f"BASIN_ATLAS_{stem}"


def c_header(atlas_slice, attrs, *, guard: str = "BASIN_ATLAS_SLICE_H") -> str:
    """C99 header text: the label table, grid, orbit codes, and NNA/RA look-ups (see the module docstring)."""
    labels = np.asarray(atlas_slice.labels, dtype=np.int8)
    sections = [
        f"#ifndef {guard}\n#define {guard}\n#include <stdint.h>\n",
        _c_grid(labels.shape, atlas_slice.grid) + _c_label_codes(),
        _c_label_table(labels),
        C_LOOKUPS,
        f"#endif /* {guard} */\n",
    ]
    return _c_preamble(atlas_slice, attrs) + "\n".join(sections)  # the sections a blank line apart


def _c_preamble(atlas_slice, attrs) -> str:
    """The header's opening comment: which atlas and slice, and how to read the table and the look-ups."""
    selection = ", ".join(f"{key}={value!r}" for key, value in atlas_slice.selection.items())
    return f"""/* One (x, v) slice of a basin-atlas atlas, for a controller's NNA/RA look-up.
 * Atlas: {attrs.get('title')!s}; spec hash {attrs.get('spec_hash')!s}; kernels {attrs.get('kernels_fingerprint')!s}
 * Slice: {selection}
 * basin_atlas_label[i][j] is the MODEL.md section 4 label code at x = X0 + i*DX, v = V0 + j*DV.
 * The look-ups transcribe basin_atlas.kernels.interpolate: they return 1 (member), 0 (not a member)
 * or -1 (unknown: off the grid, NaN, a cell corner OUTSIDE; for RA its 4x4 block off the grid or OUTSIDE).
 * member[code + 1] says whether a label code counts as the orbit (basin_atlas_member_P11, ...).
 */
"""


def _c_grid(shape, grid) -> str:
    """The grid's point counts, origin and spacing [m, m/s], and the look-ups' snapping tolerance [cells]."""
    (nx, nv), (x0, dx, v0, dv) = shape, grid
    return f"""#define BASIN_ATLAS_NX {nx}
#define BASIN_ATLAS_NV {nv}
static const double BASIN_ATLAS_X0 = {x0!r};
static const double BASIN_ATLAS_DX = {dx!r};
static const double BASIN_ATLAS_V0 = {v0!r};
static const double BASIN_ATLAS_DV = {dv!r};
static const double BASIN_ATLAS_SNAP = {SNAP_TOLERANCE!r};
"""


def _c_label_codes() -> str:
    """A ``#define`` per label code, and per query orbit its membership table over the codes -1..10."""
    defines = "\n".join(f"#define BASIN_ATLAS_CODE_{name} {code}" for code, name in sorted(LABEL_NAMES.items()))
    member_tables = "\n".join(
        f"/* {name}: codes {', '.join(map(str, codes))} */\n"
        f"static const unsigned char basin_atlas_member_{name}[12] = "
        "{" + ",".join("1" if code - 1 in codes else "0" for code in range(12)) + "};"
        for name, codes in sorted(QUERY_ORBITS.items()))
    return f"{defines}\n{member_tables}\n"


def _c_label_table(labels) -> str:
    """The slice's label codes as a static ``int8_t [NX][NV]`` array."""
    rows = ",\n".join("  {" + ",".join(str(int(value)) for value in row) + "}" for row in labels)
    return f"static const int8_t basin_atlas_label[BASIN_ATLAS_NX][BASIN_ATLAS_NV] = {{\n{rows}\n}};\n"


#: The header's look-up functions (C99), a transcription of kernels.interpolate's NNA and RA: the same cell rule,
#: snapping tolerance and tie order.
C_LOOKUPS = """/* Cell index of a value on one axis, and its fraction in [0, 1]; -1 off the axis or NaN. */
static inline int basin_atlas_axis(double origin, double spacing, int count, double value, double *fraction) {
  double position = (value - origin) / spacing;
  int index;
  *fraction = 0.0;
  if (count < 2 || !(position >= -BASIN_ATLAS_SNAP && position <= (count - 1) + BASIN_ATLAS_SNAP)) return -1;
  if (position < 0.0) position = 0.0;
  index = (int)position;
  if (index > count - 2) index = count - 2;
  *fraction = position - index;
  if (*fraction > 1.0) *fraction = 1.0;
  return index;
}

static inline int basin_atlas_snapped(double fraction) {
  if (fraction <= BASIN_ATLAS_SNAP) return 0;
  if (fraction >= 1.0 - BASIN_ATLAS_SNAP) return 1;
  return -1;
}

/* method: 0 = NNA, 3 = RA (the codes of basin_atlas.kernels.interpolate). */
static inline int basin_atlas_classify(double x, double v, const unsigned char member[12], int method) {
  double tx, tv;
  int ix = basin_atlas_axis(BASIN_ATLAS_X0, BASIN_ATLAS_DX, BASIN_ATLAS_NX, x, &tx);
  int iv = basin_atlas_axis(BASIN_ATLAS_V0, BASIN_ATLAS_DV, BASIN_ATLAS_NV, v, &tv);
  int cx, cv, i, j, l00, l10, l01, l11;
  if (ix < 0 || iv < 0) return -1;
  cx = basin_atlas_snapped(tx);
  cv = basin_atlas_snapped(tv);
  if (cx >= 0 && cv >= 0) {
    int code = basin_atlas_label[ix + cx][iv + cv];
    if (code == -1) return -1;
    return member[code + 1] ? 1 : 0;
  }
  l00 = basin_atlas_label[ix][iv];
  l10 = basin_atlas_label[ix + 1][iv];
  l01 = basin_atlas_label[ix][iv + 1];
  l11 = basin_atlas_label[ix + 1][iv + 1];
  if (l00 == -1 || l10 == -1 || l01 == -1 || l11 == -1) return -1;
  if (method == 3) {
    if (ix < 1 || iv < 1 || ix + 2 > BASIN_ATLAS_NX - 1 || iv + 2 > BASIN_ATLAS_NV - 1) return -1;
    for (i = ix - 1; i < ix + 3; ++i)
      for (j = iv - 1; j < iv + 3; ++j)
        if (basin_atlas_label[i][j] == -1) return -1;
    for (i = ix - 1; i < ix + 3; ++i)
      for (j = iv - 1; j < iv + 3; ++j)
        if (!member[basin_atlas_label[i][j] + 1]) return 0;
    return 1;
  } else {
    double nx0 = (tx * BASIN_ATLAS_DX) * (tx * BASIN_ATLAS_DX), fx = ((1.0 - tx) * BASIN_ATLAS_DX) * ((1.0 - tx) * BASIN_ATLAS_DX);
    double nv0 = (tv * BASIN_ATLAS_DV) * (tv * BASIN_ATLAS_DV), fv = ((1.0 - tv) * BASIN_ATLAS_DV) * ((1.0 - tv) * BASIN_ATLAS_DV);
    double r[4];
    int best = 0, code[4];
    r[0] = nx0 + nv0; r[1] = fx + nv0; r[2] = nx0 + fv; r[3] = fx + fv;
    code[0] = l00; code[1] = l10; code[2] = l01; code[3] = l11;
    for (i = 1; i < 4; ++i) if (r[i] < r[best]) best = i;
    return member[code[best] + 1] ? 1 : 0;
  }
}
"""
