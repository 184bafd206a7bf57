"""Fuzz derived from signatures (issue 21, item 6): every public callable of ``kernels.__all__``, every
parameter, hostile values nobody listed.

For each callable the test reads its signature; each case makes one or two parameters hostile
(wrong types, bools and strings for numbers, NaN, inf, huge and negative numbers, empty and giant
sequences, odd paths and URLs, arrays of the wrong shape) and gives the others a valid value (the
table :data:`VALID`, else the default). Every call runs under :func:`test_fuzz.contract`: a
``BasinAtlasError`` whose message names a fuzzed parameter, or an answer; within
:data:`test_fuzz.TIME_LIMIT` seconds and :data:`test_fuzz.MEMORY_LIMIT` bytes of traced memory, plus one
budget-sized allocation (:data:`kernels.budget.MAX_ALLOCATION_BYTES`) per fuzzed argument.

Not fuzzed here, and why:
- the raw numba kernels ``classify_batch``, ``classify_one``, ``predict_batch``, ``predict_one``
  (typed arrays only, the real-time fast path; ``Atlas.classify``/``predict`` are their checked
  API, fuzzed in ``test_fuzz``);
- result records (``BottomPointStates``, ``Branch``, ``Certificate``, ``FixedPoint``,
  ``ImpactSequence``, ``LyapunovEstimate``, ``OrbitInfo``): NamedTuples and dataclasses that
  hold what a kernel returned, and ``OrbitNotFound`` (an exception type).

Quick profile in the default suite (:data:`QUICK` cases per callable), 1000 per callable with ``-m slow``.
"""

from __future__ import annotations

import inspect
import math
import os

import numpy as np
import pytest
from hypothesis import strategies as st

from basin_atlas import kernels
from basin_atlas.kernels import ModelParameters, SimulationSettings, StabilizingDesign
from basin_atlas.kernels.budget import MAX_ALLOCATION_BYTES
from test_fuzz import EDGE_NUMBERS, LONG_EXAMPLES, MEMORY_LIMIT, contract, fuzz

QUICK = int(os.environ.get("BASIN_ATLAS_FUZZ_SIGNATURES_QUICK", "6"))

SKIPPED = {"classify_batch", "classify_one", "predict_batch", "predict_one", "BottomPointStates", "Branch",
           "Certificate", "FixedPoint", "ImpactSequence", "LyapunovEstimate", "OrbitInfo", "OrbitNotFound"}


def _callables() -> list[str]:
    names = []
    for name in kernels.__all__:
        value = getattr(kernels, name)
        if name in SKIPPED or not callable(value):
            continue
        names.append(name)
    return names


CALLABLES = _callables()

_PARAMS = ModelParameters()
_DESIGN = StabilizingDesign(_PARAMS)
_CHAOS = kernels.chaos_trajectory()

#: A valid value per parameter name (a cheap one where the default is expensive: samples, impacts).
VALID = {
    "params": _PARAMS, "settings": SimulationSettings(max_impacts=20), "trajectory": _CHAOS, "design": _DESIGN,
    "x": [0.5], "v": [0.0], "x0": 0.5, "v0": 0.0, "t": 0.0, "v_pre": -1.0, "heights": [0.5],
    "time": 0.0, "post_velocity": 1.0, "position": 0.5, "velocity": 0.0, "stroke": 0.03, "acceleration": 19.62,
    "start_time": 0.0, "target_position": 0.0, "phase": 0.75, "orbit": "P11", "l": 1, "k": 1,
    "join_time": 0.0, "stabilizing_period": _DESIGN.period, "samples": 50, "burn_in": 5, "impacts": 200,
    "transient": 10, "max_impacts": 20, "codes": [1], "labels": np.zeros((4, 4), dtype=np.int8),
    "durations": [0.1] * 4, "accelerations": [1.0, -1.0, -1.0, 1.0],  # a cycle that closes from rest
    "restitution": 0.8, "gravity": 9.81,
    "nx": 8, "nv": 8,
}

#: Values nobody lists: every hostile family of the issue.
HOSTILE = st.one_of(
    st.sampled_from(EDGE_NUMBERS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**18), 10**18),
    st.sampled_from([10**9, 10**12, 2**63, -(2**63), 10**400]),
    st.booleans(), st.none(), st.text(max_size=8), st.binary(max_size=8),
    st.sampled_from(["s3://", "http://127.0.0.1:1/a.zarr", "/dev/full", "../../etc/hostname", "\x00", "a" * 300,
                     "nan", "inf", "1e999", "P99", "", " "]),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.sampled_from(EDGE_NUMBERS), max_size=4),
    st.just([]), st.just([[0.5, 0.1], [0.2]]), st.just(np.zeros((2, 3, 4))), st.just(np.array([np.nan])),
    st.just(np.zeros(0)), st.just(np.array(["a"])), st.just(np.arange(10, dtype=np.int8)),
    st.just([0.0] * 200_000), st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.just(object()), st.just(_PARAMS), st.just(_DESIGN), st.just(_CHAOS), st.just(SimulationSettings()),
)


def _parameters(name: str) -> list[inspect.Parameter]:
    signature = inspect.signature(getattr(kernels, name))
    return [parameter for parameter in signature.parameters.values()
            if parameter.kind not in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD) and parameter.name != "mapper"]


def _answer(function, args, kwargs):
    """``function(*args, **kwargs)``, with ``OrbitNotFound`` taken as an answer: Newton's documented result
    "no orbit from this guess" (for a valid guess that does not converge), not a refusal of an argument."""
    try:
        return function(*args, **kwargs)
    except kernels.OrbitNotFound as not_found:
        return not_found


def _call(name: str, data) -> None:
    function = getattr(kernels, name)
    parameters = _parameters(name)
    if not parameters:
        contract(function, names=["()"])
        return
    fuzzed = data.draw(st.sets(st.sampled_from([p.name for p in parameters]), min_size=1, max_size=2), label="fuzzed")
    args, kwargs = [], {}
    for parameter in parameters:
        if parameter.name in fuzzed:
            value = data.draw(HOSTILE, label=parameter.name)
        elif parameter.name in VALID:
            value = VALID[parameter.name]
        elif parameter.default is not inspect.Parameter.empty:
            continue
        else:  # a required argument without a known valid value: hostile too
            fuzzed = {*fuzzed, parameter.name}
            value = data.draw(HOSTILE, label=parameter.name)
        if parameter.kind == parameter.POSITIONAL_ONLY:
            args.append(value)
        else:
            kwargs[parameter.name] = value
    # A hostile size that the kernels' budget accepts may take one allocation of up to MAX_ALLOCATION_BYTES
    # (kernels.budget: 1 GiB), so each fuzzed argument adds that to the contract's base limit: a valid
    # nv=33,549,532 in default_grid is a 268 MB answer, not a breach.
    limit = MEMORY_LIMIT + len(fuzzed) * MAX_ALLOCATION_BYTES
    result, error = contract(lambda: _answer(function, args, kwargs), names=sorted(fuzzed), memory_limit=limit)
    if error is None and isinstance(result, float):
        assert not math.isnan(result) or any(isinstance(kwargs.get(n), float) and math.isnan(kwargs[n])
                                             for n in fuzzed), f"{name} returned NaN for {kwargs}"


@pytest.mark.parametrize("name", CALLABLES)
@fuzz(QUICK)
def test_every_public_kernel_callable_keeps_the_contract(name, data):
    _call(name, data)


@pytest.mark.slow
@pytest.mark.parametrize("name", CALLABLES)
@fuzz(LONG_EXAMPLES)
def test_every_public_kernel_callable_keeps_the_contract_long(name, data):
    _call(name, data)


def test_the_list_of_callables_is_every_public_kernel_name():
    # A new public kernel callable is fuzzed unless it is named in SKIPPED with its reason above.
    public = {name for name in kernels.__all__ if callable(getattr(kernels, name))}
    assert public == set(CALLABLES) | (SKIPPED & public)
    assert len(CALLABLES) >= 30
