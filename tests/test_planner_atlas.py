"""The ball's restitution as its own atlas axis: the design held at e_design while e_ball is swept (issue 20)."""

import numpy as np
import pytest

from basin_atlas import atlas
from basin_atlas.atlas.model import atlas_model
from basin_atlas.kernels import ModelParameters, StabilizingDesign
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.pipeline import build, load_spec, parse_spec

GRID = """
[grid]
x = { n = 40 }
v = { n = 40 }
[tiles]
x = 40
v = 40
"""
BALL_AXIS = GRID + """
[model]
design_restitution = 0.8
[sweep]
"model.restitution" = [0.79, 0.8]
"""


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ball_axis")
    specs = {"plain": parse_spec(GRID), "ball": parse_spec(BALL_AXIS),
             "moved": parse_spec(GRID + "[model]\nrestitution = 0.79\n")}
    for name, spec in specs.items():
        build(spec, folder / f"{name}.zarr", workers=1, progress=False)
    return {name: atlas.open(folder / f"{name}.zarr") for name in specs}


def _arrays(dataset, **selection):
    picked = dataset.sel(**selection) if selection else dataset
    return {name: np.asarray(picked[name].values).squeeze() for name in ("label", "steps", "margin")}


def test_the_design_follows_design_restitution_not_the_ball():
    ball = ModelParameters(restitution=0.79, design_restitution=0.8)
    assert StabilizingDesign(ball).nominal_impact_velocity == StabilizingDesign(ModelParameters()).nominal_impact_velocity
    assert StabilizingDesign(ModelParameters(restitution=0.79)).nominal_impact_velocity > \
        StabilizingDesign(ModelParameters()).nominal_impact_velocity  # v1 = gT(1-e)/(1+e) grows as e falls
    assert ball.replace(restitution=0.81).design_restitution == 0.8
    with pytest.raises(BasinAtlasError, match=r"design_restitution=1.2 is outside the valid range \(0.0, 1.0\)"):
        ModelParameters(design_restitution=1.2)


def test_spec_hash_and_toml_record_the_design_restitution():
    plain, pinned = parse_spec(""), parse_spec("[model]\ndesign_restitution = 0.8")
    assert plain.parameters.design_restitution is None and "design_restitution" not in plain.to_toml()
    assert pinned.parameters.design_restitution == 0.8 and "design_restitution = 0.8" in pinned.to_toml()
    assert pinned.spec_hash != plain.spec_hash
    assert parse_spec(pinned.to_toml()) == pinned
    with pytest.raises(BasinAtlasError, match=r"\[model\] design_restitution"):
        parse_spec('[model]\ndesign_restitution = "0.8"')


def test_slice_at_the_design_restitution_equals_todays_atlas_bit_for_bit(stores):
    plain, ball, moved = (stores[k].dataset for k in ("plain", "ball", "moved"))
    at_design = _arrays(ball, restitution=0.8)
    for name, values in _arrays(plain).items():
        np.testing.assert_array_equal(at_design[name], values, err_msg=name)
    # At e_ball = 0.79 the paddle is still the 0.8 design: not the atlas whose design moved to 0.79.
    assert not np.array_equal(_arrays(ball, restitution=0.79)["label"], _arrays(moved)["label"])
    assert ball.attrs["design_restitution"] == 0.8 and "design_restitution" not in plain.attrs
    params, _ = atlas_model(stores["ball"], {"restitution": 0.79})
    assert (params.restitution, params.design_restitution, params.stabilizing_restitution) == (0.79, 0.8, 0.8)
    assert atlas_model(stores["plain"])[0].design_restitution is None


def test_builtin_planner_spec_covers_the_spread_and_p21_threshold():
    spec = load_spec("planner")
    values = np.array(spec.axis_values("restitution"))
    assert spec.parameters.design_restitution == 0.8
    assert values.min() <= 0.8 - 3 * 0.005 + 1e-12 and values.max() >= 0.8 + 3 * 0.005 - 1e-12
    assert values.min() < 0.795 < values.max() and 0.8 in values
    assert len(spec.phases) >= 16 and 0.75 in spec.phases


def test_reliability_study_gives_each_ball_its_own_restitution_on_the_ball_axis(stores, caplog):
    from basin_atlas.atlas.evaluation import reliability_study

    options = dict(trials=24, seed=5, orbits=["P11", "P21"], methods=["nna", "direct"], give_up=20.0)
    plain = reliability_study(stores["ball"], restitution=0.8, **options)
    with caplog.at_level("WARNING", logger="basin_atlas.atlas.evaluation"):
        own = reliability_study(stores["ball"], restitution=0.8, restitution_spread=0.005, **options)
    # The test atlas's axis is [0.79, 0.8]: balls drawn above 0.8 are looked up on its end slice, and told so.
    assert "trial balls have e outside the atlas's restitution axis [0.79, 0.8]" in caplog.text
    assert own.restitution_spread == 0.005 and "own restitution e ~ N(0.8, 0.005^2)" in own.markdown()
    # direct, without noise, simulates each ball with the e the verification uses: every switch verified.
    for orbit in ("P11", "P21"):
        row = own.row(orbit, "direct")
        assert row.verified == row.switched
    assert own.to_json()["rows"] != plain.to_json()["rows"]
    with pytest.raises(BasinAtlasError, match=r"restitution_spread=0.005 needs an atlas over the ball's own restitution"):
        reliability_study(stores["plain"], restitution_spread=0.005, **options)
    with pytest.raises(BasinAtlasError, match="restitution_spread"):
        reliability_study(stores["ball"], restitution=0.8, restitution_spread=-1.0, **options)
    with pytest.raises(BasinAtlasError, match=r"restitution_spread=0.5 drew restitutions outside \(0, 1\)"):
        reliability_study(stores["ball"], restitution=0.8, restitution_spread=0.5, **options)
