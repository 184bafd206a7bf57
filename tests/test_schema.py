"""The declarative schema (issue 21, items 1-3): one table entry per key gives the checks, the messages
and the reference table; a spec is valid only if it can be built; budgets hold before any work."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from basin_atlas.atlas.feasibility import FEASIBILITY_KEYS
from basin_atlas.atlas.model_schema import PARAMETER_KINDS, SIMULATION_KINDS
from basin_atlas.atlas.stability import STABILITY_KEYS, SWITCHING_KEYS
from basin_atlas.atlas.study_spec import STUDY_KEYS, parse_study_spec
from basin_atlas.kernels import ModelParameters, SimulationSettings
from basin_atlas.kernels.arguments import (
    DERIVED,
    Address,
    Choice,
    Integer,
    Invalid,
    Optional,
    Real,
    RealList,
    Text,
    TextList,
    check,
)
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.pipeline import parse_spec
from basin_atlas.pipeline.costs import tile_cost_function
from basin_atlas.pipeline.estimate import estimate_build, parse_size
from basin_atlas.pipeline.plan import TilePlan
from basin_atlas.pipeline.schema_spec import SCHEDULER_ADDRESS, SPEC_KEYS, spec_reference
from basin_atlas.pipeline.spec import SpecError

REPOSITORY = Path(__file__).resolve().parents[1]


# --- the schema is the one source -------------------------------------------------------------

def test_every_default_is_valid_by_its_own_kind():
    for key in (*SPEC_KEYS, *STUDY_KEYS):
        if key.default is DERIVED or key.default is None:
            continue
        key.kind.parse(key.default)


def test_the_reference_page_is_generated_from_the_schema_and_up_to_date():
    page = spec_reference()
    for key in (*SPEC_KEYS, *STUDY_KEYS):
        assert f"`{key.label}`" in page, key.label
    stored = (REPOSITORY / "docs" / "reference" / "spec.md").read_text(encoding="utf-8")
    assert stored == page, "docs/reference/spec.md is stale: python -m basin_atlas.pipeline.schema_spec"


def test_the_study_schema_defaults_are_the_studies_own():
    defaults = {"feasibility": FEASIBILITY_KEYS, "stability": STABILITY_KEYS, "switching": SWITCHING_KEYS}
    schema = {(key.section, key.name): key.default for key in STUDY_KEYS}
    assert schema == {(section, name): value for section, keys in defaults.items() for name, value in keys.items()}


@pytest.mark.parametrize("field", sorted(PARAMETER_KINDS))
def test_schema_ranges_agree_with_the_kernel_bundle(field):
    kind = PARAMETER_KINDS[field][0]
    kind = kind.kind if isinstance(kind, Optional) else kind
    probes = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, -1e-300, 1e300, -1e300, 3.5, -4.905]
    for bound in (kind.low, kind.high):
        if bound is not None:
            probes += [bound, np.nextafter(bound, math.inf), np.nextafter(bound, -math.inf)]
    for value in probes:
        try:
            kind.parse(float(value))
            schema_ok = True
        except Invalid:
            schema_ok = False
        try:
            ModelParameters(**{field: float(value)})
            kernel_ok = True
        except BasinAtlasError:
            kernel_ok = False
        assert schema_ok == kernel_ok, (field, value, schema_ok, kernel_ok)


def test_simulation_ranges_agree_with_the_settings_bundle():
    for name, (kind, *_rest) in SIMULATION_KINDS.items():
        values = [0, 1, 32767, 32768, -1, 0.0, 1e-9, 0.5, 1.0, 2.0, "model", "certified", "other", True]
        for value in values:
            try:
                kind.parse(value)
                schema_ok = True
            except Invalid:
                schema_ok = False
            try:
                SimulationSettings(**{name: value})
                kernel_ok = True
            except BasinAtlasError:
                kernel_ok = False
            # The schema may be stricter (an int for a float key is fine for both), never looser.
            assert not schema_ok or kernel_ok, (name, value)


# --- the rules every kind keeps -----------------------------------------------------------------

NUMERIC = [key for key in SPEC_KEYS if isinstance(key.kind, (Real, Integer))
           or isinstance(getattr(key.kind, "kind", None), (Real, Integer))]


@pytest.mark.parametrize("key", NUMERIC, ids=lambda key: key.label)
@pytest.mark.parametrize("value", [True, "1.0", math.nan, math.inf, -math.inf, 10**400, [1.0], {"a": 1}])
def test_no_numeric_key_takes_a_bool_a_string_or_a_non_finite_value(key, value):
    with pytest.raises(Invalid) as problem:
        key.kind.parse(value)
    assert "expected" in problem.value.expected


def test_generated_messages_name_key_value_and_what_is_valid():
    with pytest.raises(SpecError) as error:
        parse_spec("[simulation]\nmax_impacts = true", source="s.toml")
    assert str(error.value) == ("s.toml: [simulation] max_impacts = True is invalid: expected an integer in "
                                "[1, 32767], got bool")
    message = str(pytest.raises(BasinAtlasError, check, "samples", 10**400, Integer(1, 10)).value)
    assert message.startswith("samples=1000") and "expected an integer in [1, 10]" in message


@pytest.mark.parametrize("kind, good, bad", [
    (Real(0.0, 1.0, high_open=True), [0.0, 0.5, 0, np.float32(0.25)], [1.0, 1, -0.1, True, "0.5", math.nan]),
    (Integer(1, 3), [1, 3, np.int64(2), np.array(2)], [0, 4, 2.0, True, "2"]),
    (Choice(("a", "b")), ["a"], ["c", 1, None]),
    (Text(max_length=3, empty=False), ["abc"], ["", "abcd", 3, " ", "a\x00"]),
    (RealList(Real(0.0), 1, 2, increasing=True), [[1.0], (1, 2)], [[], [2, 1], [1, 2, 3], "12", [True], [-1.0]]),
    (TextList(Choice(("x", "y")), 1, 2, unique=True), [["x"], ["x", "y"]], [[], ["x", "x"], ["z"], "x"]),
    (SCHEDULER_ADDRESS, ["tcp://127.0.0.1:8786", "tls://host:1", "host:8786"],
     ["not a url", "tcp://", "tcp://h:0", "tcp://h:99999", "http://h:1", 8786, "tcp://h:x"]),
])
def test_kinds_accept_and_refuse(kind, good, bad):
    for value in good:
        kind.parse(value)
    for value in bad:
        with pytest.raises(Invalid):
            kind.parse(value)


def test_address_kind_is_exported():
    assert isinstance(SCHEDULER_ADDRESS, Address)


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.text(max_size=12), st.integers(), st.floats(), st.booleans()))
def test_sizes_are_finite_positive_bytes_or_one_error(text):
    try:
        size = parse_size(text, "--max-memory")
    except BasinAtlasError as error:
        assert "--max-memory" in str(error)
    else:
        assert isinstance(size, int) and 0 < size <= 10**18


@pytest.mark.parametrize("text", ["inf", "-5GB", "nan", "0", "1e400", "1e19"])
def test_absurd_sizes_are_refused(text):
    with pytest.raises(BasinAtlasError, match="--max-store-size"):
        parse_size(text, "--max-store-size")


# --- a spec is valid only if it can be built ----------------------------------------------------

@pytest.mark.parametrize("text, names", [
    ("[model]\ngravity = 1e-12", "cannot be built"),
    ("[chaos]\nstroke = 1.7e308", "[grid] x.min"),
    ("[stabilizing]\napex_height = 1e-300", "[stabilizing] apex_height"),
    ('[sweep]\n"stabilizing.apex_height" = [1e-200, 0.1]', '[sweep] "stabilizing.apex_height"[0]'),
])
def test_unbuildable_specs_are_refused_at_parse_time_quickly(text, names):
    start = time.monotonic()
    with pytest.raises(SpecError) as error:
        parse_spec(text)
    assert names in str(error.value)
    assert time.monotonic() - start < 10


def test_a_single_huge_tile_is_refused():
    with pytest.raises(SpecError, match=r"\[tiles\].*more than the limit"):
        parse_spec("[grid]\nx = { n = 65536 }\nv = { n = 65536 }\n[tiles]\nx = 65536\nv = 65536")


@pytest.mark.parametrize("text, key", [
    ("[feasibility]\ndrops = 1000000000000", "[feasibility] drops"),
    ("[feasibility]\nfrequencies = 100000\ndrops = 10000000", "frequencies x drops"),
    ("[switching]\ngive_up = 1e9", "[switching] give_up"),
    ("[switching]\ngive_up = 3600.0\nphases = 1000\ntrials = 100000", "[switching] trials"),
    ("[stability]\ntau_points = 4096\nw_points = 4096", "[stability] iterations"),
    ("[switching]\ntrials = true", "[switching] trials"),
    ("[feasibility]\nseed = -1", "[feasibility] seed"),
    ("[stability]\nparameters = ['gravity']", "[stability] parameters[0]"),
])
def test_study_sections_are_checked_by_their_schema_and_budget(text, key):
    sections = {"feasibility": FEASIBILITY_KEYS, "stability": STABILITY_KEYS, "switching": SWITCHING_KEYS}
    start = time.monotonic()
    with pytest.raises(BasinAtlasError) as error:
        parse_study_spec(text, sections, source="study.toml")
    assert key in str(error.value) and str(error.value).startswith("study.toml")
    assert time.monotonic() - start < 5


def test_a_non_utf8_spec_file_is_one_error(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"[model]\nrestitution = 0.8\n\xff\xfe\n")
    from basin_atlas.pipeline import load_spec

    with pytest.raises(SpecError, match="is not UTF-8 text"):
        load_spec(path)


# --- the dry run is O(tiles) ------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(nx=st.integers(2, 300), nv=st.integers(2, 300), tx=st.integers(1, 64), tv=st.integers(1, 64),
       vmin=st.floats(-9, 0), xmax=st.floats(0.1, 3))
def test_the_cost_table_counts_the_points_inside_r_exactly(nx, nv, tx, tv, vmin, xmax):
    spec = parse_spec(f"[grid]\nx = {{ n = {nx}, min = -0.05, max = {xmax!r} }}\n"
                      f"v = {{ n = {nv}, min = {vmin!r}, max = 7.0 }}\n[tiles]\nx = {tx}\nv = {tv}")
    cost = tile_cost_function(spec)
    x, v, g, h = spec.x(), spec.v(), spec.parameters.gravity, spec.settings.height_limit
    for tile in TilePlan.from_spec(spec).tiles[:40]:
        xs, vs = x[tile.x_start:tile.x_stop], v[tile.v_start:tile.v_stop]
        brute = np.count_nonzero(np.abs(vs)[None, :] < np.sqrt(2 * g * np.clip(h - xs, 0, None))[:, None])
        assert cost(tile) == brute


def test_the_dry_run_of_a_2_to_the_40_point_atlas_takes_seconds():
    spec = parse_spec("[grid]\nx = { n = 1048576 }\nv = { n = 1048576 }\n[tiles]\nx = 4096\nv = 4096")
    start = time.monotonic()
    estimate = estimate_build(spec)
    assert time.monotonic() - start < 30
    assert estimate.tiles == 65536 and estimate.grid_points == 2**40 and estimate.core_hours > 0
