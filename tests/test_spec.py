"""The TOML spec: defaults, canonical form and hash, validation errors that name the key."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from basin_atlas.kernels import ModelParameters, SimulationSettings
from basin_atlas.pipeline import SpecError, load_spec, parse_spec
from basin_atlas.pipeline.spec import PARAMETER_DIMS, SWEEPABLE_KEYS, toml_value

REFERENCE = Path(__file__).resolve().parents[1] / "workflows" / "specs" / "reference.toml"


def sections(text: str) -> list[str]:
    """Split TOML text into its top-level block and its [section] blocks."""
    blocks, current = [], []
    for line in text.splitlines():
        if line.startswith("[") and current:
            blocks.append("\n".join(current))
            current = []
        current.append(line)
    blocks.append("\n".join(current))
    return blocks


def test_the_reference_file_is_the_defaults():
    reference = load_spec(REFERENCE)
    # New specs are certified (issue 25); the thesis reference names "model", its only difference.
    assert parse_spec("").settings.classification == "certified"
    empty = parse_spec('[simulation]\nclassification = "model"')
    assert reference == empty and reference.spec_hash == empty.spec_hash
    assert reference.parameters == ModelParameters() and reference.settings == SimulationSettings()
    assert reference.title == "Bouncing-ball basin atlas: thesis reference setup"
    assert reference.phases == (0.75,) and reference.sweep == ()
    assert (reference.grid_x.minimum, reference.grid_x.maximum, reference.grid_x.n) == (-0.03, 2.0, 512)
    assert reference.grid_v.maximum == 6.310990413556338 == -reference.grid_v.minimum
    assert (reference.tile_x, reference.tile_v) == (256, 256)
    assert [reference.axis_values(dim) for dim in PARAMETER_DIMS] == [(0.8,), (0.1,), (-4.905,), (0.03,), (19.62,)]


def test_grid_defaults_derive_from_stroke_and_height_limit():
    spec = parse_spec("[chaos]\nstroke = 0.02\n[simulation]\nheight_limit = 1.5\n[grid]\nv = { n = 64 }")
    assert (spec.grid_x.minimum, spec.grid_x.maximum, spec.grid_x.n) == (-0.02, 1.5, 512)
    assert spec.grid_v.maximum == pytest.approx(math.sqrt(2 * 9.81 * 1.52), rel=1e-15)
    assert spec.grid_v.n == 64
    swept = parse_spec('[sweep]\n"chaos.stroke" = [0.02, 0.03]')  # one grid covers every stroke's set R
    assert swept.grid_x.minimum == -0.03 and swept.grid_v.maximum == 6.310990413556338


def test_hash_ignores_order_formatting_comments_spelled_defaults_and_cluster():
    base = parse_spec("[model]\nrestitution = 0.75\n[grid]\nx = { n = 64, min = -0.03 }\n")
    same = parse_spec(
        "# a comment\n[grid]\n  x.min = -3e-2   # inline comment\n  x.n = 64\n"
        "[cluster]\nworkers = 3\nscheduler = 'tcp://10.0.0.1:8786'\n"
        "[model]\ngravity = 9.81\nrestitution = 7.5e-1\n"
    )
    assert same.spec_hash == base.spec_hash
    assert same.cluster.workers == 3 and base.cluster.workers is None
    assert parse_spec("[model]\ngravity = 10").spec_hash == parse_spec("[model]\ngravity = 10.0").spec_hash
    assert parse_spec("[model]\nrestitution = 0.7").spec_hash != base.spec_hash
    assert parse_spec('title = "other"').spec_hash != parse_spec("").spec_hash


@settings(max_examples=25, deadline=None)
@given(st.randoms(use_true_random=False))
def test_hash_is_stable_under_any_section_order(rng: random.Random):
    text = REFERENCE.read_text().replace('# "model.restitution" = [0.75, 0.8, 0.85]', '"model.restitution" = [0.75, 0.8]')
    head, *blocks = sections(text)
    rng.shuffle(blocks)
    shuffled = []
    for block in blocks:  # shuffle the keys inside each section too
        header, *lines = block.splitlines()
        keys = [line for line in lines if "=" in line and not line.startswith("#")]
        rng.shuffle(keys)
        shuffled.append("\n".join([header, *keys]))
    assert parse_spec(head + "\n" + "\n".join(shuffled)).spec_hash == parse_spec(text).spec_hash


@settings(max_examples=50, deadline=None)
# The default stabilizing design closes for e above about 0.56 (the impact piece must fit the period).
@given(title=st.text(max_size=40), restitution=st.floats(0.6, 0.99), n=st.integers(2, 4096))
def test_canonical_toml_round_trips(title, restitution, n):
    text = f"title = {toml_value(title)}\n[model]\nrestitution = {restitution!r}\n[grid]\nx = {{ n = {n} }}"
    spec = parse_spec(text)
    again = parse_spec(spec.to_toml())
    assert again == spec and again.spec_hash == spec.spec_hash
    assert (again.title, again.parameters.restitution, again.grid_x.n) == (title, restitution, n)


def test_sweep_axes_and_parameters():
    spec = parse_spec('[sweep]\n"chaos.acceleration" = [9.81, 19.62]\n"model.restitution" = [0.7, 0.8, 0.9]\n'
                      "[switch]\nphase = [0.25, 0.75]")
    assert [key for key, _ in spec.sweep] == ["model.restitution", "chaos.acceleration"]  # atlas order
    assert spec.axis_values("restitution") == (0.7, 0.8, 0.9)
    assert spec.axis_values("chaos_acceleration") == (9.81, 19.62)
    assert spec.axis_values("phase") == (0.25, 0.75)
    assert len(spec.parameter_indices()) == 6
    assert spec.parameters_at((2, 0, 0, 0, 1)) == ModelParameters(restitution=0.9, chaos_acceleration=19.62)
    assert set(SWEEPABLE_KEYS.values()) == set(PARAMETER_DIMS)


@pytest.mark.parametrize(
    "text, message",
    [
        ("resolution = 3", "unknown key 'resolution' in the top level; valid keys there are ['title', 'model',"),
        ("[model]\nrestitutio = 0.5", "unknown key 'restitutio' in [model]; valid keys there are ['gravity', 'restitution',"),
        ("[grid]\nx = { n = 8, step = 1 }", "unknown key 'step' in [grid] x; valid keys there are ['min', 'max', 'n']"),
        ('[sweep]\n"model.gravity" = [9.0, 9.81]', "unknown key 'model.gravity' in [sweep]; valid keys there are "
         "['model.restitution', 'stabilizing.apex_height', 'stabilizing.impact_acceleration', 'chaos.stroke', "
         "'chaos.acceleration']"),
        ("[cluster]\nnodes = 4", "unknown key 'nodes' in [cluster]"),
        ("[cluster.slurm]\npartition = 'x'", "unknown key 'partition' in [cluster.slurm]; valid keys there are ['queue',"),
    ],
)
def test_unknown_keys_are_named_with_the_valid_ones(text, message):
    with pytest.raises(SpecError) as error:
        parse_spec(text, source="spec.toml")
    assert str(error.value).startswith("spec.toml: ")
    assert message in str(error.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ('[model]\nrestitution = "0.8"', "[model] restitution = '0.8' is invalid: expected a finite number in (0.0, 1.0), got str"),
        ("[model]\nrestitution = true", "[model] restitution = True is invalid: expected a finite number in (0.0, 1.0), got bool"),
        ("[simulation]\nmax_impacts = 100.0", "[simulation] max_impacts = 100.0 is invalid: expected an integer in [1, 32767], got float"),
        ("[tiles]\nx = '256'", "[tiles] x = '256' is invalid: expected an integer in [1, 1048576], got str"),
        ("[switch]\nphase = 0.75", "[switch] phase = 0.75 is invalid: expected a list of 1 to 20000 strictly increasing items, each a finite number in [0.0, 1.0)"),
        ("[model] = 3", "not valid TOML"),
        ("model = 3", "[model] = 3 is invalid: expected a table"),
        ("title = 3", "title = 3 is invalid: expected a string of at most 10000 characters, got int"),
    ],
)
def test_wrong_types_are_explained(text, message):
    with pytest.raises(SpecError) as error:
        parse_spec(text)
    assert message in str(error.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("[model]\nrestitution = 1.5", "[model] restitution = 1.5 is invalid: expected a finite number in (0.0, 1.0)"),
        ("[chaos]\nstroke = -0.01", "[chaos] stroke = -0.01 is invalid: expected a finite number in (0.0, inf)"),
        ("[stabilizing]\nimpact_acceleration = 2.0", "[stabilizing] impact_acceleration = 2.0 is invalid: "
         "expected a finite number in (-inf, 0.0)"),
        ("[transition]\nacceleration = 0", "[transition] acceleration = 0 is invalid: expected a finite number in (0.0, inf)"),
        ("[simulation]\nmax_impacts = 40000", "[simulation] max_impacts = 40000 is invalid: expected an integer in [1, 32767]"),
        ("[simulation]\nmax_impacts = 0", "[simulation] max_impacts = 0 is invalid: expected an integer in [1, 32767]"),
        ("[switch]\nphase = [0.25, 1.0]", "[switch] phase[1] = 1.0 is invalid: expected a finite number in [0.0, 1.0)"),
        ("[switch]\nphase = [0.75, 0.25]", "[switch] phase = [0.75, 0.25] is invalid: expected a list of 1 to 20000 strictly increasing items"),
        ("[switch]\nphase = []", "[switch] phase = [] is invalid: expected a list of 1 to 20000 strictly increasing items, each a finite number in [0.0, 1.0); it has 0 items"),
        ("[grid]\nx = { n = 1 }", "[grid] x.n = 1 is invalid: expected an integer in [2, 1048576]"),
        ("[grid]\nv = { min = 1.0, max = -1.0 }", "[grid] v has min = 1.0 >= max = -1.0; min must be below max"),
        ("[grid]\nx = { max = inf }", "[grid] x.max = inf is invalid: expected a finite number"),
        ("[tiles]\nv = 0", "[tiles] v = 0 is invalid: expected an integer in [1, 1048576]"),
        ('[sweep]\n"model.restitution" = [0.8, 1.2]', '[sweep] "model.restitution"[1] = 1.2 is invalid: expected a finite number in (0.0, 1.0)'),
        ('[sweep]\n"chaos.stroke" = [0.03, 0.02]', '[sweep] "chaos.stroke" = [0.03, 0.02] is invalid: expected a list of 1 to 20000 strictly increasing items'),
        ("[cluster]\nkind = 'kubernetes'", "[cluster] kind = 'kubernetes' is invalid: expected one of 'local', 'slurm'"),
        ("[cluster]\nworkers = 0", "[cluster] workers = 0 is invalid: expected an integer in [1, 10000]"),
    ],
)
def test_out_of_range_values_are_explained(text, message):
    with pytest.raises(SpecError) as error:
        parse_spec(text)
    assert message in str(error.value)


def test_unreadable_spec_file_is_named(tmp_path):
    with pytest.raises(SpecError, match="cannot read spec file .*missing.toml"):
        load_spec(tmp_path / "missing.toml")
