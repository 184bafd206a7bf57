"""Regression tests of issue 13: every reproducer of the hostile-user run gets one clear error.

Each test is one reproducer from the issue (the input that crashed, hung, allocated without bound
or was silently accepted) and asserts the contract: a ``ValueError`` (``BasinAtlasError``) whose
message names the argument, and, for the CLI, one ``Error:`` line with exit code 1.
"""

from __future__ import annotations

import json
import shutil
import time

import numpy as np
import pytest
from click.testing import CliRunner

from basin_atlas import atlas, kernels
from basin_atlas.atlas.online import OnlinePlanner
from basin_atlas.atlas.planner import plan
from basin_atlas.kernels import ModelParameters, SimulationSettings, stabilizing_design
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.pipeline import parse_spec, verify_store
from basin_atlas.pipeline import spec as spec_module
from basin_atlas.workflows.cli import main

LABEL_CHUNK = "label/c/1/0/0/0/0/0/0/0"


def _error(call) -> str:
    with pytest.raises(ValueError) as error:
        call()
    assert isinstance(error.value, BasinAtlasError), type(error.value)
    return str(error.value)


def _one_error_line(result) -> str:
    """The CLI contract: exit 1, one ``Error:`` line, no traceback."""
    lines = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert result.exit_code == 1, result.output
    assert len(lines) == 1 and "Traceback" not in result.output and "Internal error" not in result.output, result.output
    return lines[0]


# --- 1. spec ----------------------------------------------------------------------------------

def test_huge_integers_are_refused_not_overflow():
    assert "[model] restitution" in _error(lambda: parse_spec("[model]\nrestitution = " + "9" * 400))
    message = _error(lambda: ModelParameters(gravity=10**400))
    assert message.startswith("gravity=") and "too large for a float" in message and len(message) < 300


@pytest.mark.parametrize("text, names", [
    ("[stabilizing]\nimpact_acceleration = -0.1", "[stabilizing] impact_acceleration = -0.1"),
    ("[model]\nrestitution = 0.5", "[model] restitution = 0.5"),
    ('[sweep]\n"stabilizing.impact_acceleration" = [-5.0, -0.01]', '[sweep] "stabilizing.impact_acceleration"[1] = -0.01'),
    ('[sweep]\n"model.restitution" = [0.4, 0.8]', '[sweep] "model.restitution"[0] = 0.4'),
])
def test_a_spec_whose_design_cannot_close_is_refused_at_parse_time(text, names):
    message = _error(lambda: parse_spec(text))
    assert names in message and "does not fit in the period" in message


def test_the_design_check_agrees_with_the_kernel():
    # Parse-time validation must refuse exactly what the build would: e = 0.6 closes, 0.5 does not.
    stabilizing_design(restitution=0.6)
    assert parse_spec("[model]\nrestitution = 0.6").parameters.restitution == 0.6
    with pytest.raises(BasinAtlasError, match="does not fit in the period"):
        stabilizing_design(restitution=0.5)


def test_absurd_grids_are_refused_quickly():
    start = time.monotonic()
    message = _error(lambda: parse_spec("[grid]\nx = { n = 9223372036854775807 }"))
    assert "[grid] x.n" in message and str(spec_module.MAX_AXIS_POINTS) in message
    assert "grid points" in _error(lambda: parse_spec(
        '[grid]\nx = { n = 1048576 }\nv = { n = 1048576 }\n[tiles]\nx = 65536\nv = 65536\n[switch]\nphase = [0.25, 0.75]'))
    assert "tiles" in _error(lambda: parse_spec("[grid]\nx = { n = 4096 }\nv = { n = 4096 }\n[tiles]\nx = 1\nv = 1"))
    assert time.monotonic() - start < 5


def test_the_documented_large_sweep_stays_valid():
    # 10^5 tiles of 1024^2 points: 6250 slices of a 4096^2 grid in 256^2 tiles would be 1.6 million
    # tiles; the same points in 1024^2 tiles are 10^5 tiles and 1e11 points, within the limits.
    spec = parse_spec("[grid]\nx = { n = 4096 }\nv = { n = 4096 }\n[tiles]\nx = 1024\nv = 1024\n"
                      '[sweep]\n"chaos.acceleration" = [' + ", ".join(str(10.0 + i / 100) for i in range(6250)) + "]")
    assert len(spec.axis_values("chaos_acceleration")) == 6250


@pytest.mark.parametrize("axis, message", [
    ("{ min = 0.0, max = 5e-324 }", "has spacing"),
    ("{ min = 1.0, max = 1.0000000001, n = 512 }", "has spacing"),
    ("{ min = -1.7e308, max = 1.7e308 }", "[grid] x.min = -1.7e+308"),
    ("{ min = -inf, max = 1.0 }", "[grid] x.min = -inf is invalid: expected a finite number"),
])
def test_degenerate_grids_are_refused(axis, message):
    assert message in _error(lambda: parse_spec(f"[grid]\nx = {axis}"))


def test_values_of_the_wrong_type_are_refused():
    assert "[model] gravity = True" in _error(lambda: parse_spec("[model]\ngravity = true"))
    assert "[model] restitution = '0.8'" in _error(lambda: parse_spec('[model]\nrestitution = "0.8"'))
    assert "gravity=True is not a real number" in _error(lambda: ModelParameters(gravity=True))
    assert "restitution='0.8' is not a real number" in _error(lambda: ModelParameters(restitution="0.8"))
    assert "[cluster] workers" in _error(lambda: parse_spec("[cluster]\nworkers = 99999999999"))


# --- 2. cluster -------------------------------------------------------------------------------

def test_an_unreachable_scheduler_is_one_line_within_the_connect_timeout(tmp_path, monkeypatch):
    from basin_atlas.pipeline import cluster

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", 2)
    spec = tmp_path / "spec.toml"
    spec.write_text("[grid]\nx = { n = 8 }\nv = { n = 8 }\n[tiles]\nx = 8\nv = 8\n")
    start = time.monotonic()
    result = CliRunner().invoke(main, ["build", str(spec), "--store", str(tmp_path / "a.zarr"),
                                       "--scheduler", "tcp://127.0.0.1:1", "--no-progress"])
    line = _one_error_line(result)
    assert "scheduler='tcp://127.0.0.1:1'" in line and "within 2 s" in line
    assert time.monotonic() - start < 30


# --- 3. kernels -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def paddle():
    return kernels.switched_paddle()


def test_simulate_tile_refuses_non_real_states():
    assert _error(lambda: kernels.simulate_tile({"a": 1}, [0.0])).startswith("x={'a': 1} is not an array of real numbers")
    assert _error(lambda: kernels.simulate_tile([0.5j], [0.0])).startswith("x=[0.5j] is not an array of real numbers")
    assert _error(lambda: kernels.simulate_tile([0.5], ["0"])).startswith("v=['0'] is not an array of real numbers")


def test_settings_refuse_an_array_for_an_integer():
    assert _error(lambda: SimulationSettings(max_impacts=np.array([5]))).startswith("max_impacts=array([5]) is not an integer")
    assert SimulationSettings(max_impacts=np.int64(5)).max_impacts == 5


def test_impact_sequence_checks_its_arguments(paddle):
    trajectory = paddle.design.trajectory
    assert _error(lambda: kernels.impact_sequence(None, 0.5, 0.0)).startswith("trajectory=None is not a kernels.Trajectory")
    assert _error(lambda: kernels.impact_sequence(trajectory, 0.5, 0.0, gravity=None)).startswith("gravity=None")
    for gravity in (0.0, -1.0, float("nan")):
        assert _error(lambda g=gravity: kernels.impact_sequence(trajectory, 0.5, 0.0, gravity=g)).startswith("gravity=")
    message = _error(lambda: kernels.impact_sequence(trajectory, 0.5, 0.0, max_impacts=10**9))
    assert message.startswith("max_impacts=1000000000 is outside the valid range")


def test_impact_sequence_still_answers_valid_input(paddle):
    # A ball dropped from 0.5 m onto the periodic stabilizing trajectory keeps bouncing: 20 impacts.
    sequence = kernels.impact_sequence(paddle.design.trajectory, 0.5, 0.0, max_impacts=20)
    assert len(sequence.times) == 20 and np.all(np.diff(sequence.times) > 0)


def test_classify_states_checks_trajectory_shapes_and_t0(paddle):
    common = dict(trajectory=paddle.trajectory, join_time=paddle.join_time, stabilizing_period=paddle.design.period)
    assert "trajectory=None" in _error(lambda: kernels.classify_states([0.5], [0.0], **{**common, "trajectory": None}))
    message = _error(lambda: kernels.classify_states(np.full((3, 1), 0.5), np.zeros(3), **common))
    assert "x.shape=(3, 1) and v.shape=(3,)" in message
    assert _error(lambda: kernels.classify_states(np.full(3, 0.5), np.zeros(3), t0=[0.0, 0.0], **common)).startswith("t0 has shape (2,)")
    label, _ = kernels.classify_states(np.full((3, 1), 0.5), np.zeros((3, 1)), **common)
    assert label.shape == (3, 1)


# --- 4. queries -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_atlas(small_store):
    return atlas.open(small_store)


def test_an_array_selection_is_refused(small_atlas):
    message = _error(lambda: small_atlas.classify([0.1], [0.0], orbit="P11", method="ra", phase=np.array([0.5, 0.75]),
                                                  restitution=0.8))
    assert message.startswith("phase=array([0.5 , 0.75]) is not a number")
    assert _error(lambda: small_atlas.slice(restitution=np.array([0.8]))).startswith("restitution=array([0.8])")


@pytest.mark.parametrize("x, v, name", [(None, None, "x"), ("0.5", True, "x"), (0.5, True, "v"), ([0.1], [[0.0]], "x and v"),
                                        ([0.1], [1j], "v")])
def test_loosely_typed_states_are_refused(small_atlas, x, v, name):
    message = _error(lambda: small_atlas.classify(x, v, orbit="P11", method="ra", restitution=0.8))
    assert message.startswith(name)
    fast = small_atlas.slice(restitution=0.8)
    if np.ndim(x) == 0 and np.ndim(v) == 0:
        assert _error(lambda: fast.classify_one(x, v, orbit="P11", method="ra")).startswith(name)


def test_valid_queries_still_answer_their_grid_labels(small_atlas):
    # A query on a grid point equals its label (NNA): the hardening refuses nothing valid.
    fast = small_atlas.slice(restitution=0.8)
    i, j = np.nonzero(fast.labels == 1)
    x, v = fast.x[i[:5]], fast.v[j[:5]]
    assert np.all(small_atlas.predict(x, v, method="nna", restitution=0.8) == 1)
    assert np.all(small_atlas.predict(x.tolist(), v.astype(np.float32).astype(float).tolist(), method="nna",
                                      restitution=0.8) == 1)
    assert fast.classify_one(0, float(v[0]), orbit="P11", method="nna") == fast.classify_one(0.0, float(v[0]),
                                                                                                    orbit="P11", method="nna")


# --- 5. planner -------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, start", [
    (dict(pattern=None), "pattern=None must be orbit names"),
    (dict(seed=1.5), "seed=1.5 is not an integer"),
    (dict(seed="3"), "seed='3' is not an integer"),
    (dict(seed=None), "seed=None is not an integer"),
    (dict(seed=-1), "seed=-1 is outside the valid range"),
    (dict(restitution_noise="0.1"), "restitution_noise='0.1' is not a real number"),
    (dict(phases=[]), "phases=[] is empty"),
    (dict(give_up=1e9), "give_up=1000000000.0 is outside the valid range (0.0, 3600.0]"),
    (dict(chaos_start=1e12), "chaos_start=1000000000000.0 is outside the valid range [0.0, 3600.0]"),
])
def test_plan_bad_arguments(small_atlas, kwargs, start):
    kwargs = {"pattern": "P11", "restitution": 0.8, **kwargs}
    begin = time.monotonic()
    assert _error(lambda: plan(small_atlas, kwargs.pop("pattern"), **kwargs)).startswith(start)
    assert time.monotonic() - begin < 5


def test_cli_plan_checks_output_paths_before_the_work(small_store, tmp_path):
    for option, name in (("--json", "r.json"), ("--out", "r.png")):
        result = CliRunner().invoke(main, ["plan", str(small_store), "--pattern", "P11", "--restitution", "0.8",
                                           option, f"/nonexistent/dir/{name}"])
        line = _one_error_line(result)
        assert f"{option} '/nonexistent/dir/{name}'" in line and "does not exist" in line
        assert "pattern P11" not in result.output  # refused before planning
    result = CliRunner().invoke(main, ["plan", str(small_store), "--pattern", "P11", "--restitution", "0.8",
                                       "--give-up", "1e9"])
    assert "give_up=1000000000.0" in _one_error_line(result)


# --- 6. damaged stores ------------------------------------------------------------------------

def _damaged(small_store, tmp_path, damage):
    store = tmp_path / "damaged.zarr"
    shutil.copytree(small_store, store)
    damage(store)
    return store


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flip(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _classify(store):
    return atlas.open(store).classify([0.1], [0.0], orbit="P11", method="ra", restitution=0.8)


def _info(store):
    return CliRunner().invoke(main, ["info", str(store)])


@pytest.mark.parametrize("damage", [_truncate, _flip], ids=["truncated", "byte-flipped"])
def test_a_damaged_label_chunk_is_named_by_verify_info_and_classify(small_store, tmp_path, damage):
    store = _damaged(small_store, tmp_path, lambda s: damage(s / LABEL_CHUNK))
    report = verify_store(store)
    assert list(report.altered) == ["1.0.0.0.0.0.0.0"]
    for line in (_one_error_line(_info(store)), _error(lambda: _classify(store))):
        assert repr(LABEL_CHUNK) in line and "basin-atlas verify" in line and "rerun `basin-atlas build`" in line


def test_deleted_consolidated_metadata(small_store, tmp_path):
    def drop(store):
        root = json.loads((store / "zarr.json").read_text())
        root.pop("consolidated_metadata")
        (store / "zarr.json").write_text(json.dumps(root))

    store = _damaged(small_store, tmp_path, drop)
    assert any("consolidated metadata" in problem for problem in verify_store(store).problems)
    result = _info(store)
    assert result.exit_code == 0 and "Traceback" not in result.output and "completeness: 8/8 tiles" in result.output
    member, unknown = _classify(store)  # the store is read directly; answers are unchanged
    assert (member, unknown) == _classify(small_store)


def test_a_deleted_coordinate_chunk_fails_verify(small_store, tmp_path):
    store = _damaged(small_store, tmp_path, lambda s: (s / "x/c/0").unlink())
    report = verify_store(store)
    assert not report.ok and any("'x' coordinate" in problem for problem in report.problems)
    for line in (_one_error_line(_info(store)), _error(lambda: _classify(store))):
        assert "'x' coordinate" in line and "x/c/0" in line and "re-publish" in line


def test_an_edited_label_data_type(small_store, tmp_path):
    def edit(store):
        for path in (store / "label/zarr.json", store / "zarr.json"):
            document = json.loads(path.read_text())
            target = document["consolidated_metadata"]["metadata"]["label"] if "consolidated_metadata" in document else document
            target["data_type"] = "int16"
            path.write_text(json.dumps(document))

    store = _damaged(small_store, tmp_path, edit)
    assert any("label/zarr.json has data type int16" in problem for problem in verify_store(store).problems)
    for line in (_one_error_line(_info(store)), _error(lambda: _classify(store))):
        assert "data type int16" in line and "label/zarr.json" in line


def test_a_truncated_root_metadata_file_is_named(small_store, tmp_path):
    store = _damaged(small_store, tmp_path, lambda s: _truncate(s / "zarr.json"))
    root = str(store / "zarr.json")
    assert repr(root) in _error(lambda: _classify(store))
    for command in ("info", "verify"):
        line = _one_error_line(CliRunner().invoke(main, [command, str(store)]))
        assert "zarr.json" in line and "re-publish" in line


def test_verify_passes_an_intact_store(small_store):
    report = verify_store(small_store)
    assert report.ok, report


def test_classify_states_keeps_a_scalar_shape(paddle):
    # Found by the long fuzz profile: 0-d states came back with shape (1,).
    common = dict(trajectory=paddle.trajectory, join_time=paddle.join_time, stabilizing_period=paddle.design.period)
    label, steps = kernels.classify_states(np.array(0.5), np.array(0.5), **common)
    assert label.shape == steps.shape == ()
    assert label == kernels.classify_states([0.5], [0.5], **common)[0][0]


def test_long_fuzz_findings_plan_and_cli(small_atlas, small_store):
    # A 0-d phases array is one phase; a NUL byte in --json is a clear error, not an internal one.
    assert plan(small_atlas, "P11", restitution=0.8, give_up=1.0, phases=np.array(0.75)).pattern == ("P11",)
    assert "phases=" in _error(lambda: plan(small_atlas, "P11", restitution=0.8, phases=np.array([[0.75]])))
    result = CliRunner().invoke(main, ["plan", str(small_store), "--pattern", "P11", "--restitution", "0.8",
                                       "--json", "\x00"])
    assert "NUL byte" in _one_error_line(result)


def test_a_root_metadata_file_that_is_not_text(small_store, tmp_path):
    # Found by the long fuzz profile: bytes that are not UTF-8 gave a UnicodeDecodeError.
    store = _damaged(small_store, tmp_path, lambda s: (s / "zarr.json").write_bytes(b"\x80"))
    for call in (lambda: verify_store(store), lambda: _classify(store)):
        assert repr(str(store / "zarr.json")) in _error(call)


def test_an_array_method_is_refused(small_atlas):
    # Found by the long fuzz profile: `array in tuple` raised numpy's ambiguous-truth ValueError.
    assert _error(lambda: plan(small_atlas, "P11", method=np.array([0.5, 0.75]), restitution=0.8)).startswith("method=")


def test_an_edited_consolidated_metadata_field(small_store, tmp_path):
    # Found by the long fuzz profile: consolidated_metadata = 1 gave a TypeError from zarr.
    def edit(store):
        root = json.loads((store / "zarr.json").read_text())
        root["consolidated_metadata"] = 1
        (store / "zarr.json").write_text(json.dumps(root))

    store = _damaged(small_store, tmp_path, edit)
    for call in (lambda: verify_store(store), lambda: _classify(store)):
        assert repr(str(store / "zarr.json")) in _error(call)


def test_a_byte_flipped_coordinate_chunk_is_named(small_store, tmp_path):
    # Found by the long fuzz profile: a flipped byte made 'v' non-uniform, with no file or advice named.
    def flip(store):
        data = bytearray((store / "v/c/0").read_bytes())
        data[16] ^= 1
        (store / "v/c/0").write_bytes(bytes(data))

    store = _damaged(small_store, tmp_path, flip)
    assert any("'v' coordinate" in problem for problem in verify_store(store).problems)
    message = _error(lambda: _classify(store))
    assert "v/c/0" in message and "re-publish" in message


def test_a_tile_hash_manifest_that_is_not_text(small_store, tmp_path):
    # Found by CI's long fuzz profile: a flipped first byte of tile_hashes.json gave a UnicodeDecodeError.
    def flip(store):
        data = bytearray((store / "tile_hashes.json").read_bytes())
        data[0] ^= 0x80 | data[0]
        (store / "tile_hashes.json").write_bytes(bytes(data))

    store = _damaged(small_store, tmp_path, flip)
    assert repr(str(store / "tile_hashes.json")) in _error(lambda: verify_store(store))


def test_ball_sampling_refuses_a_time_span_it_cannot_finish():
    # Found by CI's long fuzz profile: BallStates.sample to a time of 1e9 s ran for minutes.
    from basin_atlas import kernels

    balls = kernels.BallStates(0.0, [0.1], [0.0], 0.8)
    message = _error(lambda: balls.sample(kernels.switched_paddle().trajectory, [1e9]))
    assert "times" in message and "MAX_SAMPLE_SPAN" in message


# --- issue 21: reproducers of the independent campaign -----------------------------------------

ISSUE_21_CLI = [
    (["build", "{bad_utf8}", "--store", "{tmp}/a.zarr", "--no-progress"], "is not UTF-8 text"),
    (["info", "http://127.0.0.1:1/a.zarr"], "http://127.0.0.1:1/a.zarr"),
    (["export", "{store}", "--format", "npz", "--restitution", "0.8", "--out", "/dev/full"], "--out '/dev/full'"),
    (["export", "{store}", "--format", "npz", "--restitution", "0.8", "--out", "/etc/hostname/x.npz"], "is a file"),
    (["export", "{store}", "--format", "npz", "--restitution", "0.8", "--out", "{tmp}/" + "a" * 300 + ".npz"],
     "more than the 255"),
    (["export", "{store}", "--format", "c-header", "--restitution", "0.8", "--out", "{store}/label/zarr.json"],
     "inside the atlas store"),
    (["export", "{store}", "--format", "npz", "--restitution", "0.8", "--out", "{tmp}/slice.nc"],
     "does not match the npz format"),
    (["build", "{small}", "--store", "{tmp}/b.zarr", "--dry-run", "--max-store-size", "inf"], "--max-store-size"),
    (["build", "{small}", "--store", "{tmp}/c.zarr", "--max-memory", "-5GB", "--no-progress"], "--max-memory"),
    (["build", "{small}", "--store", "{tmp}/d.zarr", "--scheduler", "not a url", "--no-progress"], "--scheduler"),
    (["build", "{small}", "--store", "s3://", "--no-progress"], "names no bucket"),
    (["build", "{apex}", "--store", "{tmp}/e.zarr", "--dry-run"], "[stabilizing] apex_height"),
    (["build", "{gravity}", "--store", "{tmp}/f.zarr", "--dry-run"], "cannot be built"),
    (["build", "{tile}", "--store", "{tmp}/g.zarr", "--dry-run"], "[tiles]"),
    (["plot", "{store}", "--restitution", "0.8", "--out", "{tmp}/existing.png"], "pass --overwrite"),
    (["metrics", "{store}", "--out", "{store}/inside"], "inside the atlas store"),
    (["publish", "{store}", "--out", "{store}/pub", "--creator", "A <a@b.c>"], "inside the atlas store"),
]


@pytest.mark.parametrize("arguments, needle", ISSUE_21_CLI, ids=lambda value: str(value)[:60])
def test_issue_21_cli_reproducers_are_one_error_line(arguments, needle, small_store, tmp_path):
    files = {"bad_utf8": b"[model]\nrestitution = 0.8\n\xff\xfe\n", "apex": b"[stabilizing]\napex_height = 1e-300\n",
             "gravity": b"[model]\ngravity = 1e-12\n",
             "tile": b"[grid]\nx = { n = 65536 }\nv = { n = 65536 }\n[tiles]\nx = 65536\nv = 65536\n",
             "small": b"[grid]\nx = { n = 8 }\nv = { n = 8 }\n[tiles]\nx = 8\nv = 8\n"}
    names = {"store": str(small_store), "tmp": str(tmp_path)}
    for name, content in files.items():
        (tmp_path / f"{name}.toml").write_bytes(content)
        names[name] = str(tmp_path / f"{name}.toml")
    (tmp_path / "existing.png").write_bytes(b"png")
    before = sorted(path.name for path in small_store.rglob("*"))
    start = time.monotonic()
    result = CliRunner().invoke(main, [argument.format(**names) for argument in arguments])
    line = _one_error_line(result)
    assert needle in line, line
    assert time.monotonic() - start < 30
    assert sorted(path.name for path in small_store.rglob("*")) == before, "the store was changed"
    assert not (tmp_path / "s3:").exists()


def test_issue_21_kernel_reproducers_are_one_error():
    from basin_atlas import kernels

    trajectory = kernels.chaos_trajectory()
    for call, name in [
        (lambda: kernels.drop_balls([0.5], params="p"), "params="),
        (lambda: kernels.lyapunov_exponents(None, 0.5, 0), "trajectory=None"),
        (lambda: kernels.impact_step(None, 0.1, 1.0), "trajectory=None"),
        (lambda: kernels.default_grid(nx=10**12, nv=2), "nx=1000000000000"),
        (lambda: kernels.bottom_point_states(0.03, 19.62, 0.5, samples=10**12), "samples=1000000000000"),
        (lambda: kernels.lyapunov_exponents(trajectory, 0.5, 0.0, impacts=10**9), "impacts=1000000000"),
        (lambda: kernels.drop_balls([-1.0, 0.0]), "heights="),
    ]:
        start = time.monotonic()
        assert _error(call).startswith(name)
        assert time.monotonic() - start < 5


def test_issue_21_internal_errors_have_their_own_exit_code():
    from basin_atlas.workflows.errors import EXIT_INTERNAL, EXIT_USAGE, translate

    assert translate(ZeroDivisionError("a bug"))[1] == EXIT_INTERNAL == 3
    assert CliRunner().invoke(main, ["info", "--no-such-option"]).exit_code == EXIT_USAGE
    assert translate(OSError(28, "No space left on device", "/x/y.npz"))[0].startswith("no space is left")
    assert translate(UnicodeDecodeError("utf-8", b"\xff", 0, 1, "bad"))[1] == 1


# --- 7. folder outputs ------------------------------------------------------------------------

FOLDER_COMMANDS = {  # command -> (its arguments before --out given its input, a file it writes into --out)
    "evaluate": (lambda source: ["evaluate", source, "--trials", "1", "--noise", "0,0.01"], "reliability_noise_0.01.png"),
    "patterns": (lambda source: ["patterns", source, "--seeds", "1"], "patterns.csv"),
    "feasibility": (lambda source: ["feasibility", source], "feasibility.md"),
    "stability": (lambda source: ["stability", source], "stability.md"),
}


@pytest.mark.parametrize("command", sorted(FOLDER_COMMANDS))
def test_folder_outputs_are_not_replaced_without_overwrite(small_store, tmp_path, command):
    arguments, name = FOLDER_COMMANDS[command]
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_text("mine")
    started = time.monotonic()
    source = str(small_store) if command in ("evaluate", "patterns") else command  # the built-in study spec
    result = CliRunner().invoke(main, [*arguments(source), "--out", str(out)])
    line = _one_error_line(result)
    assert name in line and "--overwrite" in line, line
    assert time.monotonic() - started < 10  # refused before any work
    assert (out / name).read_text() == "mine" and sorted(path.name for path in out.iterdir()) == [name]
    # With --overwrite the guard lets the command go on: it fails next on its missing input, not on --out.
    missing = str(tmp_path / "no-such.zarr") if command in ("evaluate", "patterns") else "no-such-spec"
    result = CliRunner().invoke(main, [*arguments(missing), "--out", str(out), "--overwrite"])
    line = _one_error_line(result)
    assert "no-such" in line and "--overwrite" not in line, line
    assert (out / name).read_text() == "mine"


def test_a_study_never_creates_the_missing_parents_of_its_out_folder(tmp_path):
    # build_or_store (attractor, metrics from a spec) made OUT with mkdir(parents=True).
    from basin_atlas.workflows._options import build_or_store

    spec = tmp_path / "spec.toml"
    from conftest import SMALL_SPEC

    spec.write_text(SMALL_SPEC)
    out = tmp_path / "missing" / "deeper" / "out"
    result = CliRunner().invoke(main, ["attractor", str(spec), "--out", str(out), "--no-progress"])
    line = _one_error_line(result)
    assert "does not exist" in line and "--out" in line, line
    assert not (tmp_path / "missing").exists()
    with pytest.raises(BasinAtlasError, match="does not exist"):
        build_or_store(str(spec), str(out), workers=1, progress=False)
    assert not (tmp_path / "missing").exists()


def test_ci_fuzz_findings_of_december_18(small_atlas, tmp_path):
    """What the slow fuzz of one CI run (new seeds) and an edge-value scan found; each once hung or crashed."""
    # rest_interval 0 or denormal: a ball chattering to rest under chaos made impacts 1 ulp apart for ever.
    for interval in (0.0, 1e-300, 5e-324):
        start = time.monotonic()
        assert "rest_interval" in _error(lambda interval=interval: kernels.bottom_point_states(
            0.03, 1.0, 0.5, samples=5, burn_in=1, rest_interval=interval))
        assert time.monotonic() - start < 5
    # e next to 1: the height bound (Proposition 1) that refuses the stroke is e's doing, so e is named.
    assert "restitution=" in _error(lambda: kernels.bottom_point_states(0.03, 19.62, 0.5, samples=5,
                                                                        restitution=1 - 1e-16))
    # A tiny transition acceleration: the transfer's end is beyond float precision; the CLI once named neither.
    spec = tmp_path / "spec.toml"
    spec.write_text('[transition]\n"acceleration" = 1.875049270149395e-156\n')
    result = CliRunner().invoke(main, ["build", str(spec), "--store", str(tmp_path / "a.zarr"), "--no-progress"])
    assert "transition_acceleration=" in _one_error_line(result)
    # Standard deviations whose squares overflow or underflow (OverflowError, ZeroDivisionError before).
    base = dict(pattern="P11,P13", give_up=1.0, restitution=0.8)
    for name, value in [("measurement_noise", 1.3407807929942597e154), ("impact_time_noise", 1e308),
                        ("impact_time_noise", 1e-300), ("restitution_noise", 1e6)]:
        assert f"{name}=" in _error(lambda kwargs={name: value}: plan(small_atlas, **base, **kwargs))
    for value in (1e308, 1e-300, 5e-324):
        assert "restitution_spread=" in _error(lambda value=value: OnlinePlanner(
            small_atlas, "P11,P13", restitution=0.8, restitution_spread=value))
