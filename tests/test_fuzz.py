"""Fuzz suite (issue 13): hostile input through every public entry point keeps the error contract.

The contract (STYLE.md 7 and 13): bad input gets one clear error that names the argument, as a
``ValueError`` (``BasinAtlasError``); never a crash of another type, a hang, an unbounded
allocation or a silently odd answer; the CLI prints one ``Error:`` line, no traceback. Each entry
point is fuzzed by hypothesis: the spec parser, the CLI, the kernels' Python API,
``Atlas.classify/predict/slice``, ``plan``, and ``verify``/``info``/queries on damaged copies of a
small store. Every call runs under :func:`contract`: only allowed error types, a message naming
one of the fuzzed arguments, and bounded time (:data:`TIME_LIMIT`) and traced memory
(:data:`MEMORY_LIMIT`) per call. Accepted input must give a well-formed answer.

Two profiles: a quick one in the default suite (:data:`QUICK_EXAMPLES` cases per entry point, a
few seconds in all) and a long one, ``-m slow`` (:data:`LONG_EXAMPLES` cases per entry point).
"""

from __future__ import annotations

import json
import math
import os
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from basin_atlas import atlas, kernels
from basin_atlas.atlas.planner import plan
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.kernels.labels import LABEL_NAMES
from basin_atlas.pipeline import parse_spec, verify_store
from basin_atlas.pipeline import spec as spec_module
from basin_atlas.workflows.cli import main

#: Cases per entry point: the quick profile (default suite) and the long one (``-m slow``). The long
#: profile's default, 1000, keeps CI's slow suite to minutes (the damaged-store cases cost about
#: 0.3-0.5 s each on 2 cores); the run before a stop sets BASIN_ATLAS_FUZZ_LONG=10000.
QUICK_EXAMPLES = int(os.environ.get("BASIN_ATLAS_FUZZ_QUICK", "12"))
LONG_EXAMPLES = int(os.environ.get("BASIN_ATLAS_FUZZ_LONG", "1000"))
#: Wall-clock bound of one call [s] (generous: the machine may be loaded) and its traced memory bound.
TIME_LIMIT = 20.0
MEMORY_LIMIT = 256 * 2**20


def fuzz(examples):
    """``@given(data=st.data())`` with ``examples`` cases, no deadline (time is bounded by :func:`contract`)."""
    def decorate(function):
        return settings(max_examples=examples, deadline=None, database=None, derandomize=False,
                        suppress_health_check=list(HealthCheck))(given(data=st.data())(function))
    return decorate


def contract(call, names, *, traced=True, memory_limit=MEMORY_LIMIT):
    """Run ``call()`` under the contract; return ``(result, error)``, with ``error`` a BasinAtlasError or None.

    ``names`` are the arguments that were fuzzed: an error message must name one of them. Memory is
    bounded (``memory_limit`` bytes) by tracemalloc's peak (it sees numpy's allocations, touched or
    not); ``traced=False`` bounds the growth of the process's peak RSS instead, for calls where
    tracing costs too much (zarr's many small Python objects).
    """
    if traced:
        tracemalloc.start()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    start = time.monotonic()
    result = error = None
    try:
        result = call()
    except Exception as caught:  # noqa: BLE001 - the contract is what this checks
        error = caught
    finally:
        elapsed = time.monotonic() - start
        if traced:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        else:
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - rss
    assert elapsed < TIME_LIMIT, f"call took {elapsed:.1f} s"
    assert peak < memory_limit, f"call allocated {peak / 2**20:.0f} MiB (limit {memory_limit / 2**20:.0f} MiB)"
    if error is not None:
        if not isinstance(error, BasinAtlasError):
            raise AssertionError(f"{type(error).__name__} is not a BasinAtlasError: {error}") from error
        message = str(error)
        assert any(str(name) in message for name in names), f"message names none of {sorted(map(str, names))}: {message}"
    return result, error


# --- hostile values ---------------------------------------------------------------------------

EDGE_NUMBERS = [0, -0.0, 1, -1, 5e-324, -5e-324, 1e-300, 1e308, -1e308, 2**31, 2**63, -(2**63), 10**30, 10**400,
                -(10**400), math.inf, -math.inf, math.nan]
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**6), 10**6),
                    st.sampled_from(EDGE_NUMBERS))
hostile = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=6), st.complex_numbers(max_magnitude=10),
                    st.lists(numbers, max_size=3), st.dictionaries(st.text(max_size=3), numbers, max_size=2),
                    st.just(np.array([0.5, 0.75])), st.just(np.array(0.5)), st.just(object()))


def near(value, spread=1.0):
    """A plausible value around ``value``: the same magnitude, possibly out of range."""
    return st.floats(value - spread * (abs(value) + 1), value + spread * (abs(value) + 1), allow_nan=False)


def maybe_hostile(valid):
    return st.one_of(valid, valid, valid, hostile)


# --- the spec parser --------------------------------------------------------------------------

def _toml(value):
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(item) for item in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {_toml(v)}" for k, v in value.items()) + " }"
    return json.dumps(repr(value))  # None, complex, objects: a string in the file


toml_values = st.one_of(numbers, st.booleans(), st.text(max_size=6), st.lists(numbers, max_size=3),
                        st.dictionaries(st.sampled_from(["min", "max", "n", "x"]), numbers, max_size=3))

SPEC_KEYS = {
    "model": {"gravity": near(9.81), "restitution": st.floats(0.0, 1.0)},
    "stabilizing": {"apex_height": near(0.1), "impact_acceleration": near(-4.905), "start_velocity_factor": near(3.5)},
    "chaos": {"stroke": near(0.03), "acceleration": near(19.62)},
    "transition": {"acceleration": near(19.62)},
    "switch": {"phase": st.lists(st.floats(0, 1), min_size=0, max_size=3)},
    "simulation": {"max_impacts": st.integers(-2, 40000), "rest_interval": near(1e-3), "height_limit": near(2.0),
                   "orbit_tolerance": near(1e-5)},
    "grid": {axis: st.fixed_dictionaries({}, optional={"min": near(-1.0, 3), "max": near(2.0, 3),
                                                       "n": st.one_of(st.integers(-2, 5000), st.sampled_from(EDGE_NUMBERS))})
             for axis in ("x", "v")},
    "tiles": {"x": st.integers(-2, 5000), "v": st.integers(-2, 5000)},
    "sweep": {key: st.lists(near(0.5), max_size=4) for key in spec_module.SWEEPABLE_KEYS},
    "cluster": {"kind": st.sampled_from(["local", "slurm", "cloud"]), "workers": st.integers(-2, 10**6),
                "retries": st.integers(-2, 1000), "scheduler": st.text(max_size=10)},
}


@st.composite
def spec_texts(draw):
    """TOML text of a spec with random sections and keys, plausible or hostile values; and the names used."""
    names = {"TOML"}
    lines = []
    if draw(st.booleans()):
        title = draw(maybe_hostile(st.text(max_size=10)))
        lines.append(f"title = {_toml(title)}")
        names.add("title")
    for section in draw(st.lists(st.sampled_from([*SPEC_KEYS, "bogus"]), unique=True, max_size=5)):
        keys = SPEC_KEYS.get(section, {"key": st.just(1)})
        chosen = draw(st.lists(st.sampled_from(sorted(keys)), unique=True, min_size=1, max_size=len(keys)))
        lines.append(f"[{section}]")
        names.add(section)
        for key in chosen:
            value = draw(st.one_of(keys[key], keys[key], keys[key], toml_values))
            lines.append(f"{json.dumps(key)} = {_toml(value)}")
            names.update({key, key.split(".")[-1]})
    text = "\n".join(lines) + "\n"
    if draw(st.integers(0, 20)) == 0:  # now and then, damaged text
        text = draw(st.text(max_size=20)) + text[: draw(st.integers(0, len(text)))]
    return text, names


def _spec_case(data):
    text, names = data.draw(spec_texts())
    result, error = contract(lambda: parse_spec(text, source="<fuzz>"), names)
    if error is None:
        assert parse_spec(result.to_toml()) == result  # accepted: canonical and self-consistent
        lengths = [len(v) for v in result.parameter_axes().values()] + [len(result.phases)]
        assert math.prod(lengths) * result.grid_x.n * result.grid_v.n <= spec_module.MAX_GRID_POINTS
        assert np.all(np.diff(result.x()) > 0) and np.all(np.diff(result.v()) > 0)
    else:
        assert str(error).startswith("<fuzz>")


@fuzz(QUICK_EXAMPLES * 3)
def test_spec_parser_fuzz_quick(data):
    _spec_case(data)


@pytest.mark.slow
@fuzz(LONG_EXAMPLES)
def test_spec_parser_fuzz_long(data):
    _spec_case(data)


# --- the kernels' Python API ------------------------------------------------------------------

@pytest.fixture(scope="module")
def paddle():
    return kernels.switched_paddle()


states = st.one_of(st.lists(st.floats(-3, 3), max_size=4), st.lists(numbers, max_size=4),
                   st.lists(st.lists(st.floats(-1, 1), max_size=2), max_size=2), hostile)


def _kernels_case(data, paddle):
    kind = data.draw(st.sampled_from(["simulate_tile", "classify_states", "impact_sequence", "ModelParameters",
                                      "SimulationSettings", "BallStates"]))
    trajectories = st.sampled_from([paddle.trajectory, paddle.design.trajectory, None, "trajectory", 1.0])
    if kind == "simulate_tile":
        kwargs = {"x": data.draw(states), "v": data.draw(states), "phase": data.draw(maybe_hostile(st.floats(0, 1)))}
        call = lambda: kernels.simulate_tile(**kwargs)  # noqa: E731
    elif kind == "classify_states":
        kwargs = {"x": data.draw(states), "v": data.draw(states), "trajectory": data.draw(trajectories),
                  "join_time": data.draw(maybe_hostile(st.just(paddle.join_time))),
                  "stabilizing_period": data.draw(maybe_hostile(st.just(paddle.design.period)))}
        for name, strategy in (("t0", st.floats(0, 1)), ("restitution", st.floats(0.5, 0.99))):
            if data.draw(st.booleans()):
                kwargs[name] = data.draw(st.one_of(strategy, states))
        call = lambda: kernels.classify_states(**kwargs)  # noqa: E731
    elif kind == "impact_sequence":
        kwargs = {"trajectory": data.draw(trajectories), "x0": data.draw(maybe_hostile(st.floats(0, 2))),
                  "v0": data.draw(maybe_hostile(st.floats(-3, 3)))}
        optional = {"t0": st.floats(-1, 1), "restitution": st.floats(0, 1), "gravity": near(9.81),
                    "max_impacts": st.one_of(st.integers(-2, 3000), st.sampled_from([10**9, 2**63, 10**400])),
                    "rest_interval": near(1e-3), "release_at_rest": st.booleans()}
        for name in data.draw(st.lists(st.sampled_from(sorted(optional)), unique=True)):
            kwargs[name] = data.draw(maybe_hostile(optional[name]))
        call = lambda: kernels.impact_sequence(**kwargs)  # noqa: E731
    elif kind in ("ModelParameters", "SimulationSettings"):
        cls = getattr(kernels, kind)
        fields = cls.__slots__
        kwargs = {name: data.draw(hostile) for name in data.draw(st.lists(st.sampled_from(fields), unique=True,
                                                                          min_size=1))}
        call = lambda: cls(**kwargs)  # noqa: E731
    else:
        kwargs = {"t": data.draw(maybe_hostile(st.floats(0, 1))), "x": data.draw(states), "v": data.draw(states),
                  "restitution": data.draw(maybe_hostile(st.floats(0.5, 0.99))),
                  "trajectory": data.draw(trajectories), "times": data.draw(states)}

        def call():
            balls = kernels.BallStates(kwargs["t"], kwargs["x"], kwargs["v"], kwargs["restitution"])
            return balls.sample(kwargs["trajectory"], kwargs["times"])
    result, error = contract(call, {*kwargs, "x and v", "times", "phase", "state"})
    if error is None and kind == "simulate_tile":
        label, steps = result
        assert label.shape == (len(np.ravel(kwargs["x"])), len(np.ravel(kwargs["v"]))) == steps.shape
        assert set(np.unique(label)) <= set(LABEL_NAMES)
    if error is None and kind == "classify_states":
        assert result[0].shape == np.shape(kwargs["x"])
        assert set(np.unique(result[0])) <= set(LABEL_NAMES)
    if error is None and kind == "impact_sequence":
        assert len(result.times) <= kwargs.get("max_impacts", 100)
        assert np.all(np.isfinite(result.times)) and np.all(np.diff(result.times) >= 0)


@fuzz(QUICK_EXAMPLES * 2)
def test_kernels_api_fuzz_quick(data, paddle):
    _kernels_case(data, paddle)


@pytest.mark.slow
@fuzz(LONG_EXAMPLES)
def test_kernels_api_fuzz_long(data, paddle):
    _kernels_case(data, paddle)


# --- Atlas.classify / predict / slice ---------------------------------------------------------

@pytest.fixture(scope="module")
def small_atlas(small_store):
    return atlas.open(small_store)


ORBITS = ["P11", "P12A", "P12B", "P13", "P13A", "P13B", "P13C", "P21"]
METHODS = ["nna", "waa", "ca", "ra", "margin", "RA"]
options = st.one_of(st.none(), st.fixed_dictionaries({}, optional={"alpha": maybe_hostile(st.floats(0, 1)),
                                                                   "d": maybe_hostile(st.floats(0, 0.1)),
                                                                   "radius": maybe_hostile(st.integers(0, 5))}),
                    st.dictionaries(st.text(max_size=4), numbers, max_size=1), hostile)


def _atlas_case(data, small_atlas):
    kind = data.draw(st.sampled_from(["classify", "predict", "slice", "classify_one", "predict_one"]))
    selection = {}
    if data.draw(st.booleans()):
        selection["phase"] = data.draw(maybe_hostile(st.sampled_from([0.75, None])))
    if data.draw(st.integers(0, 5)):
        selection["restitution"] = data.draw(maybe_hostile(st.sampled_from([0.75, 0.8, 0.8 + 1e-12])))
    if data.draw(st.integers(0, 9)) == 0:
        selection[data.draw(st.sampled_from(["stroke", "gravity", "phases"]))] = data.draw(hostile)
    query = {"method": data.draw(maybe_hostile(st.sampled_from(METHODS))), "options": data.draw(options)}
    if kind in ("classify", "classify_one"):
        query["orbit"] = data.draw(maybe_hostile(st.sampled_from(ORBITS)))
    scalar = kind.endswith("_one")
    x = data.draw(maybe_hostile(st.floats(-0.1, 2.1)) if scalar else states)
    v = data.draw(maybe_hostile(st.floats(-7, 7)) if scalar else states)
    if kind == "slice":
        call = lambda: small_atlas.slice(**selection)  # noqa: E731
    elif scalar:
        call = lambda: getattr(small_atlas.slice(**selection), kind)(x, v, **query)  # noqa: E731
    else:
        call = lambda: getattr(small_atlas, kind)(x, v, **query, **selection)  # noqa: E731
    names = {"x", "v", "x and v", *selection, *query, "alpha", "d", "radius", "options", "orbit", "method", "must be given"}
    result, error = contract(call, names)
    if error is None and kind == "classify":
        member, unknown = result
        assert member.shape == unknown.shape == np.shape(x) and not np.any(member & unknown)
    if error is None and kind == "predict":
        assert result.shape == np.shape(x) and set(np.unique(result)) <= {-1, *range(1, 8)}
    if error is None and kind == "classify_one":
        assert isinstance(result[0], bool) and not (result[0] and result[1])


@fuzz(QUICK_EXAMPLES * 3)
def test_atlas_queries_fuzz_quick(data, small_atlas):
    _atlas_case(data, small_atlas)


@pytest.mark.slow
@fuzz(LONG_EXAMPLES)
def test_atlas_queries_fuzz_long(data, small_atlas):
    _atlas_case(data, small_atlas)


# --- plan -------------------------------------------------------------------------------------

def _plan_case(data, small_atlas):
    kwargs = {"pattern": data.draw(maybe_hostile(st.one_of(
        st.lists(st.sampled_from(["P11", "P12A", "P12B", "P13", "P21", "P14"]), max_size=5).map(",".join),
        st.lists(st.sampled_from(["P11", "P13"]), max_size=3))))}
    optional = {
        "method": st.sampled_from(["nna", "waa", "ca", "ra", "margin", "thesis", "direct", "best"]),
        "seed": st.integers(-2, 2**64), "balls": st.integers(-1, 5), "restitution_noise": st.floats(0, 0.05),
        "measurement_noise": st.floats(0, 0.05), "start_perturbation": st.floats(0, 1e-3),
        "chaos_start": st.floats(0, 5), "give_up": st.floats(0, 10), "retries": st.integers(-1, 3),
        "options": options, "phases": st.one_of(st.just([0.75]), st.lists(st.floats(0, 1), max_size=2)),
        "restitution": st.sampled_from([0.75, 0.8]),
    }
    for name in data.draw(st.lists(st.sampled_from(sorted(optional)), unique=True)):
        kwargs[name] = data.draw(maybe_hostile(optional[name]))
    kwargs.setdefault("restitution", 0.8)
    kwargs.setdefault("give_up", data.draw(st.floats(0.5, 5)))
    pattern = kwargs.pop("pattern")
    names = {*kwargs, "pattern", "phase", "alpha", "d", "radius", "options"}
    result, error = contract(lambda: plan(small_atlas, pattern, **kwargs), names)
    if error is None:
        assert isinstance(result.success, bool) and 1 <= len(result.pattern) <= 4
        assert len(result.balls) in (0, len(result.pattern))
        assert not result.success or result.switch_time <= result.chaos_start + result.give_up + 1e-9


@fuzz(QUICK_EXAMPLES)
def test_plan_fuzz_quick(data, small_atlas):
    _plan_case(data, small_atlas)


@pytest.mark.slow
@fuzz(LONG_EXAMPLES)
def test_plan_fuzz_long(data, small_atlas):
    _plan_case(data, small_atlas)


# --- the CLI ----------------------------------------------------------------------------------

text_arguments = st.one_of(st.text(min_size=1, max_size=8).filter(lambda s: not s.startswith("-")),
                           numbers.map(str), st.sampled_from(["0", "-1", "1e9", "nan", "inf", "P11", "0.75"]))


def _cli_case(data, small_store, tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    stores = st.sampled_from([str(small_store), str(folder / "missing.zarr"), str(folder), __file__, "s3:/x",
                              "nope://bucket/a.zarr"])
    command = data.draw(st.sampled_from(["info", "verify", "plan", "build"]))
    names = {"store", "STORE", "Error: No such", "Missing", "Invalid value", "No such option", "Got unexpected",
             "NUL byte"}
    if command in ("info", "verify"):
        argv = [command, data.draw(stores)] + (["--json"] if data.draw(st.booleans()) else [])
    elif command == "plan":
        argv = ["plan", data.draw(stores), "--pattern", data.draw(maybe_hostile(st.sampled_from(["P11", "P11,P13"])).map(str))]
        options = {"--method": st.sampled_from(["ra", "waa", "best"]), "--seed": text_arguments,
                   "--give-up": st.sampled_from(["1", "2.5"]), "--restitution": st.sampled_from(["0.8", "0.75", "0.9"]),
                   "--measurement-noise": text_arguments, "--restitution-noise": text_arguments,
                   "--json": st.sampled_from([str(folder / "r.json"), "/nonexistent/dir/r.json", str(folder)])}
        for option in data.draw(st.lists(st.sampled_from(sorted(options)), unique=True)):
            argv += [option, data.draw(st.one_of(options[option], text_arguments))]
            names.update({option, option.lstrip("-").replace("-", "_")})
        if "--give-up" not in argv:
            argv += ["--give-up", "2"]
        if "--restitution" not in argv:
            argv += ["--restitution", "0.8"]
        names.update({"pattern", "give_up", "restitution", "seed", "phase"})
    else:
        text, spec_names = data.draw(spec_texts())
        try:
            parse_spec(text)
        except ValueError:
            pass
        else:
            assume(False)  # a valid spec would start a real build: that is the pipeline tests' job
        spec_file = folder / "spec.toml"
        spec_file.write_text(text)
        argv = ["build", str(spec_file), "--store", str(folder / "new.zarr"), "--no-progress"]
        names.update(spec_names)
    start = time.monotonic()
    here = os.getcwd()
    os.chdir(folder)  # a relative output path the fuzzer made up lands in the case's folder
    try:
        result = CliRunner().invoke(main, argv)
    finally:
        os.chdir(here)
    assert time.monotonic() - start < TIME_LIMIT
    output = result.output
    assert "Traceback" not in output and "Internal error" not in output, (argv, output)
    assert result.exit_code in (0, 1, 2), (argv, result.exit_code, output)
    assert result.exception is None or isinstance(result.exception, SystemExit), (argv, result.exception)
    if result.exit_code:
        errors = [line for line in output.splitlines() if line.startswith("Error:")]
        assert len(errors) == 1, (argv, output)
        assert any(str(name) in errors[0] for name in names), (argv, errors[0])


@fuzz(QUICK_EXAMPLES * 2)
def test_cli_fuzz_quick(data, small_store, tmp_path_factory):
    _cli_case(data, small_store, tmp_path_factory)


@pytest.mark.slow
@fuzz(LONG_EXAMPLES)
def test_cli_fuzz_long(data, small_store, tmp_path_factory):
    _cli_case(data, small_store, tmp_path_factory)


# --- damaged copies of a small store ----------------------------------------------------------

@pytest.fixture(scope="module")
def work_store(small_store, tmp_path_factory):
    """A copy of the small store that each case damages and then restores: (path, {relative file: bytes})."""
    import shutil

    store = tmp_path_factory.mktemp("damaged") / "small.zarr"
    shutil.copytree(small_store, store)
    files = _Files({str(path.relative_to(store)): path.read_bytes() for path in sorted(store.rglob("*"))
                    if path.is_file() and path.name != "build.lock"})
    return store, files


class _Files(dict):
    """Relative path -> original bytes; a short repr, for hypothesis's failure reports."""

    def __repr__(self):
        return f"<{len(self)} store files>"


def _damage(data, path: Path, original: bytes):
    how = data.draw(st.sampled_from(["truncate", "flip", "delete", "garbage", "json"]))
    if how == "truncate":
        path.write_bytes(original[: data.draw(st.integers(0, max(0, len(original) - 1)))])
    elif how == "flip":
        damaged = bytearray(original)
        if damaged:
            damaged[data.draw(st.integers(0, len(damaged) - 1))] ^= data.draw(st.integers(1, 255))
        path.write_bytes(bytes(damaged))
    elif how == "delete":
        path.unlink()
    elif how == "garbage":
        path.write_bytes(data.draw(st.binary(max_size=64)))
    else:
        try:
            document = json.loads(original)
        except ValueError:
            document = None
        if not isinstance(document, dict) or not document:
            path.write_bytes(data.draw(st.binary(max_size=16)))
            return how
        key = data.draw(st.sampled_from(sorted(document)))
        document[key] = data.draw(st.one_of(st.none(), st.integers(-5, 5), st.text(max_size=4),
                                            st.sampled_from(["int16", "float64", [], {}])))
        path.write_text(json.dumps(document))
    return how


def _store_case(data, work_store):
    from basin_atlas.workflows.info import summary

    store, files = work_store
    name = data.draw(st.sampled_from(sorted(files)))
    path = store / name
    _damage(data, path, files[name])
    names = {str(store), name, "store", "tile", "chunk", "zarr.json"}
    try:
        report, error = contract(lambda: verify_store(store, threads=1), names, traced=False)
        contract(lambda: summary(str(store)), names, traced=False)
        answer, query_error = contract(lambda: atlas.open(store).classify([0.1, 1.0], [0.0, -2.0], orbit="P11",
                                                                          method="ra", restitution=0.8), names,
                                       traced=False)
        if error is None and report.ok and query_error is None:
            # verify passed: the damage was harmless, so the answers are the intact store's
            path.write_bytes(files[name])
            intact = atlas.open(store).classify([0.1, 1.0], [0.0, -2.0], orbit="P11", method="ra", restitution=0.8)
            assert all(np.array_equal(a, b) for a, b in zip(answer, intact)), name
    finally:
        path.write_bytes(files[name])


@fuzz(max(1, QUICK_EXAMPLES // 3))
def test_damaged_store_fuzz_quick(data, work_store):
    _store_case(data, work_store)


@pytest.mark.slow
@fuzz(LONG_EXAMPLES)
def test_damaged_store_fuzz_long(data, work_store):
    _store_case(data, work_store)
