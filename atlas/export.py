"""One (x, v) slice of an atlas for a controller: netCDF (CF/ACDD), npz, or a C header.

``export_slice(store, out, format=..., phase=..., **parameters)`` writes the slice's grid, label
codes, steps and per-orbit margin. The C header (:func:`c_header`) holds the label, steps and margin
tables, the grid origin and spacing with their units (x [m], v [m/s]) and frame, named constants for
the label codes, orbits and methods, and inline NNA and RA look-ups that transcribe
``kernels.interpolate`` (same cell rule, same snapping tolerance, same tie order), so a controller
needs no Python. Its tables are ``static const`` (``c_storage="static"``: include it in one
translation unit), or ``extern`` declarations whose one definition a single translation unit
compiles by defining ``BASIN_ATLAS_DEFINE_TABLES`` before the include (``c_storage="extern"``), so
a program of many files holds one copy. docs/howto/c-header.md shows both.
"""

from __future__ import annotations

import datetime
import json
import logging
import textwrap
from pathlib import Path

import numpy as np

from ..kernels.errors import BasinAtlasError
from ..kernels.interpolate import NNA, RA, SNAP_TOLERANCE
from ..kernels.labels import LABEL_NAMES, ORBIT_NAMES, QUERY_ORBITS
from . import schema
from .excitation_schema import EXCITATION_STATE_FRAME, orbit_meaning
from .glossary import LABEL_MEANINGS, STATE_FRAME, UNITS, VARIABLE_MEANINGS
from .query import open_atlas

__all__ = ["C_LOOKUPS", "C_METHODS", "C_STORAGES", "EXPORT_FORMATS", "c_header", "export_slice"]

logger = logging.getLogger(__name__)

EXPORT_FORMATS = ("netcdf", "npz", "c-header")
#: How the C header stores its tables: ``static`` (one translation unit includes it) or ``extern`` (declarations,
#: and the one definition where ``BASIN_ATLAS_DEFINE_TABLES`` is defined).
C_STORAGES = ("static", "extern")
#: The look-up methods of the C header: name -> the method id of kernels.interpolate (BASIN_ATLAS_METHOD_<NAME>).
C_METHODS = {"NNA": NNA, "RA": RA}


def _slice_data(store, phase, parameters):
    atlas = open_atlas(store)
    atlas_slice = atlas.slice(phase=phase, **parameters)
    dataset = atlas.dataset
    # The selection axes and orbits are the store's (an [excitation] atlas has its own, MODEL.md 10).
    selection = {dim: atlas_slice.selection.get(dim) for dim in atlas.selection_dims}
    steps = schema.select_slice(dataset.steps, selection).transpose("x", "v").values
    margin = np.stack([atlas_slice.margin(orbit, 1) for orbit in atlas_slice.orbit_names]).astype(np.int8)
    return atlas_slice, dataset, selection, steps, margin


def _labels_of(atlas_slice) -> tuple[dict, dict, dict]:
    """(code -> name, code -> meaning, query orbit -> codes) of a slice: MODEL.md 4's, or an [excitation] atlas's."""
    if atlas_slice.orbits is None:
        return dict(LABEL_NAMES), dict(LABEL_MEANINGS), dict(QUERY_ORBITS)
    names = schema.label_names(tuple(atlas_slice.orbits.items()))
    meanings = {code: LABEL_MEANINGS[code] if code not in atlas_slice.orbits.values() else orbit_meaning(name)
                for code, name in names.items()}
    return names, meanings, {name: (code,) for name, code in atlas_slice.orbits.items()}


def export_slice(store, out, *, format: str, phase: float | None = None, c_storage: str = "static",
                 **parameters) -> Path:
    """Write one 2-D slice of the atlas at ``store`` into ``out`` in ``format`` (:data:`EXPORT_FORMATS`).

    Args:
        c_storage: for ``format="c-header"``, ``"static"`` or ``"extern"`` tables (:data:`C_STORAGES`).
        phase, parameters: select the slice (an axis of length 1 needs none).

    Raises:
        BasinAtlasError: an unknown format or storage, or a selection the atlas does not hold.
    """
    if format not in EXPORT_FORMATS:
        raise BasinAtlasError(f"--format {format!r} is not an export format; valid formats are {list(EXPORT_FORMATS)}")
    _check_storage(c_storage)
    atlas_slice, dataset, selection, steps, margin = _slice_data(store, phase, parameters)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if format == "netcdf":
        _write_netcdf(out, atlas_slice, dataset, selection, steps, margin)
    elif format == "npz":
        names = _labels_of(atlas_slice)[0]
        codes = {name: code for code, name in names.items()}
        np.savez_compressed(out, label=atlas_slice.labels, steps=steps, margin=margin,
                            x=np.asarray(dataset.x.values), v=np.asarray(dataset.v.values),
                            grid=np.array(atlas_slice.grid), orbit_names=np.array(atlas_slice.orbit_names),
                            orbit_codes=np.array([codes[name] for name in atlas_slice.orbit_names], dtype=np.int8),
                            label_codes=np.array(sorted(names), dtype=np.int8),
                            label_names=np.array([names[c] for c in sorted(names)]),
                            selection=json.dumps(atlas_slice.selection), spec_hash=str(dataset.attrs.get("spec_hash")))
    else:
        out.write_text(c_header(atlas_slice, dataset.attrs, guard=_guard(out), steps=steps, margin=margin,
                                storage=c_storage), encoding="utf-8")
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
    thesis = atlas_slice.orbits is None  # else an [excitation] atlas: its attributes are the store's (MODEL.md 10)

    def attributes(name):
        return schema.COORDINATE_ATTRS[name] if thesis else dict(dataset[name].attrs)

    orbit_codes = schema.ORBIT_CODES if thesis else tuple(atlas_slice.orbits.values())
    coords = {"x": ("x", np.asarray(dataset.x.values), attributes("x")),
              "v": ("v", np.asarray(dataset.v.values), attributes("v")),
              "orbit": ("orbit", np.array(orbit_codes, dtype=np.int8),
                        _typed(schema.ORBIT_ATTRS if thesis else dict(dataset.orbit.attrs), np.int8))}
    for dim in selection:
        coords[dim] = ((), float(dataset[dim].values[schema.selection_index(dim, dataset[dim].values,
                                                                             selection.get(dim))]),
                       attributes(dim))
    label = np.asarray(atlas_slice.labels, dtype=np.int8)
    data = {
        "label": (("x", "v"), label, _typed(schema.LABEL_ATTRS if thesis else dict(dataset.label.attrs), np.int8)),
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


def _check_storage(storage) -> str:
    if storage not in C_STORAGES:
        raise BasinAtlasError(f"--c-storage {storage!r} is not valid; choose one of {list(C_STORAGES)}")
    return storage


def c_header(atlas_slice, attrs, *, guard: str = "BASIN_ATLAS_SLICE_H", steps=None, margin=None,
             storage: str = "static") -> str:
    """C99 header text: the label, steps and margin tables, the grid, named constants and NNA/RA look-ups.

    Args:
        atlas_slice: the :class:`atlas.atlas_slice.AtlasSlice` to export.
        attrs: the atlas's global attributes (title, spec hash, kernels fingerprint) for the opening comment.
        guard: the include-guard macro.
        steps: the int16 (nx, nv) ``steps`` of the slice, or None (then the header has no steps table and
            ``BASIN_ATLAS_HAS_STEPS`` is 0).
        margin: the int8 (orbits, nx, nv) margin, one per orbit of the slice (:data:`kernels.labels.ORBIT_NAMES`,
            or an [excitation] atlas's own); None computes it from the labels (:meth:`AtlasSlice.margin`).
        storage: ``"static"`` tables, or ``"extern"`` declarations with the definitions behind
            ``BASIN_ATLAS_DEFINE_TABLES`` (:data:`C_STORAGES`).
    """
    _check_storage(storage)
    labels = np.asarray(atlas_slice.labels, dtype=np.int8)
    if margin is None:
        margin = np.stack([atlas_slice.margin(orbit, 1) for orbit in atlas_slice.orbit_names])
    margin = np.asarray(margin, dtype=np.int8)
    names, _, query = _labels_of(atlas_slice)
    # Membership tables cover codes -1..10 (MODEL.md 4), or up to an [excitation] atlas's highest orbit code.
    size = max(12, max(names) + 2)
    lookups = C_LOOKUPS if size == 12 else C_LOOKUPS.replace("member[12]", f"member[{size}]")
    tables = [("int8_t", "basin_atlas_label", "[BASIN_ATLAS_NX][BASIN_ATLAS_NV]", labels)]
    if steps is not None:
        tables.append(("int16_t", "basin_atlas_steps", "[BASIN_ATLAS_NX][BASIN_ATLAS_NV]", np.asarray(steps)))
    tables.append(("int8_t", "basin_atlas_margin", "[BASIN_ATLAS_ORBIT_COUNT][BASIN_ATLAS_NX][BASIN_ATLAS_NV]",
                   margin))
    sections = [
        f"#ifndef {guard}\n#define {guard}\n#include <stdint.h>\n",
        _c_grid(labels.shape, atlas_slice.grid) + _c_label_codes(names, query, size)
        + _c_orbits_and_methods(steps is not None, atlas_slice.orbit_names),
        _c_tables(tables, storage),
        lookups,
        f"#endif /* {guard} */\n",
    ]
    return _c_preamble(atlas_slice, attrs, storage) + "\n".join(sections)  # the sections a blank line apart


def _comment(text: str, width: int = 100) -> str:
    """``text`` as lines of a C block comment (`` * ...``), wrapped at ``width``."""
    return "\n".join(" * " + line for line in textwrap.wrap(text, width - 3)) + "\n"


def _c_preamble(atlas_slice, attrs, storage) -> str:
    """The header's opening comment: which atlas and slice, the state's units and frame, and how to read the tables."""
    selection = ", ".join(f"{key}={value!r}" for key, value in atlas_slice.selection.items())
    names, meanings, _ = _labels_of(atlas_slice)
    frame = STATE_FRAME if atlas_slice.orbits is None else EXCITATION_STATE_FRAME
    codes = "".join(
        "\n".join(textwrap.wrap(meanings[code], 97, initial_indent=f" *   {code:>3}  {names[code]:<10} ",
                                subsequent_indent=" *" + " " * 19)) + "\n"
        for code in sorted(names))
    if storage == "extern":
        use = ("The tables are extern: include this header anywhere, and in exactly one .c file write "
               "#define BASIN_ATLAS_DEFINE_TABLES before the #include; that file holds the one copy.")
    else:
        use = ("The tables are static const: include this header in one translation unit (each unit that includes "
               "it holds its own copy; export with --c-storage extern for one shared copy).")
    return f"""/* One (x, v) slice of a basin-atlas atlas, for a controller's NNA/RA look-up.
 * Atlas: {attrs.get('title')!s}; spec hash {attrs.get('spec_hash')!s}; kernels {attrs.get('kernels_fingerprint')!s}
 * Slice: {selection}
 *
 * Units: x in {UNITS['x']}, v in {UNITS['v']} (BASIN_ATLAS_X_UNITS, BASIN_ATLAS_V_UNITS); SI throughout.
{_comment(frame)} * Grid: point (i, j) is x = BASIN_ATLAS_X0 + i*BASIN_ATLAS_DX, v = BASIN_ATLAS_V0 + j*BASIN_ATLAS_DV,
 * i < BASIN_ATLAS_NX, j < BASIN_ATLAS_NV; basin_atlas_nearest() gives the nearest point of a state.
 *
{_comment("basin_atlas_label[i][j]: " + VARIABLE_MEANINGS['label'] + " (int8; BASIN_ATLAS_CODE_<NAME>):")}{codes}{_comment("basin_atlas_steps[i][j]: " + VARIABLE_MEANINGS['steps'] + " (int16; present when BASIN_ATLAS_HAS_STEPS is 1).")}{_comment("basin_atlas_margin[BASIN_ATLAS_ORBIT_<NAME>][i][j]: " + VARIABLE_MEANINGS['margin'] + " (int8).")} *
 * The look-ups transcribe basin_atlas.kernels.interpolate. basin_atlas_classify(x, v, member, method)
 * returns 1 (member), 0 (not a member) or -1 (unknown: off the grid, NaN, a cell corner OUTSIDE; for RA
 * its 4x4 block off the grid or OUTSIDE); method is BASIN_ATLAS_METHOD_NNA or BASIN_ATLAS_METHOD_RA;
 * member[code + 1] says whether a label code counts as the orbit (basin_atlas_member_P11, ...).
{_comment(use)} */
"""


def _c_grid(shape, grid) -> str:
    """The grid's point counts, origin and spacing [m, m/s], their units, and the look-ups' snapping tolerance [cells]."""
    (nx, nv), (x0, dx, v0, dv) = shape, grid
    return f"""#define BASIN_ATLAS_X_UNITS "{UNITS['x']}"
#define BASIN_ATLAS_V_UNITS "{UNITS['v']}"
#define BASIN_ATLAS_NX {nx}
#define BASIN_ATLAS_NV {nv}
static const double BASIN_ATLAS_X0 = {x0!r};  /* [m] first grid position */
static const double BASIN_ATLAS_DX = {dx!r};  /* [m] position spacing */
static const double BASIN_ATLAS_V0 = {v0!r};  /* [m/s] first grid velocity */
static const double BASIN_ATLAS_DV = {dv!r};  /* [m/s] velocity spacing */
static const double BASIN_ATLAS_SNAP = {SNAP_TOLERANCE!r};  /* [cells] a state this close to a grid line is on it */
"""


def _c_label_codes(names=LABEL_NAMES, query=QUERY_ORBITS, size=12) -> str:
    """A ``#define`` per label code, and per query orbit its membership table over the codes -1..size-2."""
    defines = "\n".join(f"#define BASIN_ATLAS_CODE_{name} {code}" for code, name in sorted(names.items()))
    member_tables = "\n".join(
        f"/* {name}: codes {', '.join(map(str, codes))} */\n"
        f"static const unsigned char basin_atlas_member_{name}[{size}] = "
        "{" + ",".join("1" if code - 1 in codes else "0" for code in range(size)) + "};"
        for name, codes in sorted(query.items()))
    return f"{defines}\n{member_tables}\n"


def _c_orbits_and_methods(has_steps: bool, orbit_names=ORBIT_NAMES) -> str:
    """The margin table's orbit indices, the look-up method ids, and whether a steps table is present."""
    orbits = "\n".join(f"#define BASIN_ATLAS_ORBIT_{name} {position}" for position, name in enumerate(orbit_names))
    methods = "\n".join(f"#define BASIN_ATLAS_METHOD_{name} {method}" for name, method in C_METHODS.items())
    return (f"#define BASIN_ATLAS_ORBIT_COUNT {len(orbit_names)}\n{orbits}\n{methods}\n"
            f"#define BASIN_ATLAS_HAS_STEPS {int(has_steps)}\n")


def _c_array(values) -> str:
    """A C initializer of a 2-D or 3-D integer array, one row of the last axis per line."""
    if values.ndim == 2:
        return "{\n" + ",\n".join("  {" + ",".join(map(str, row.tolist())) + "}" for row in values) + "\n}"
    return "{\n" + ",\n".join(_c_array(block) for block in values) + "\n}"


def _c_tables(tables, storage) -> str:
    """The tables as ``static const`` definitions, or as ``extern`` declarations plus their guarded definitions."""
    if storage == "static":
        return "".join(f"static const {ctype} {name}{dims} = {_c_array(values)};\n" for ctype, name, dims, values in tables)
    declarations = "".join(f"extern const {ctype} {name}{dims};\n" for ctype, name, dims, _ in tables)
    definitions = "".join(f"const {ctype} {name}{dims} = {_c_array(values)};\n" for ctype, name, dims, values in tables)
    return (f"{declarations}\n/* The one definition: in exactly one .c file, #define BASIN_ATLAS_DEFINE_TABLES before "
            f"including this header. */\n#ifdef BASIN_ATLAS_DEFINE_TABLES\n{definitions}#endif\n")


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

/* Nearest grid point (i, j) of a state (x [m], v [m/s]); returns 0, or -1 off the grid or NaN. */
static inline int basin_atlas_nearest(double x, double v, int *i, int *j) {
  double pi = (x - BASIN_ATLAS_X0) / BASIN_ATLAS_DX + 0.5, pj = (v - BASIN_ATLAS_V0) / BASIN_ATLAS_DV + 0.5;
  if (!(pi >= 0.0 && pi < BASIN_ATLAS_NX && pj >= 0.0 && pj < BASIN_ATLAS_NV)) return -1;
  *i = (int)pi;
  *j = (int)pj;
  return 0;
}

/* method: BASIN_ATLAS_METHOD_NNA or BASIN_ATLAS_METHOD_RA (the method ids of basin_atlas.kernels.interpolate). */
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
  if (method == BASIN_ATLAS_METHOD_RA) {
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
