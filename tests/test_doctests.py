"""The library's doctests: every ``>>>`` example in the installed package runs and prints what it shows.

Run through :mod:`doctest` on the imported modules (``basin_atlas.kernels.tile`` and so on), not
through ``pytest --doctest-modules`` on the files: the package folders sit at the repository root
and import each other relatively as ``basin_atlas.*``, which only the installed names resolve. An
example that needs a built store or a cluster carries ``# doctest: +SKIP``.
"""

from __future__ import annotations

import doctest
import importlib
import tomllib

import pytest

from conftest import REPOSITORY

_CONFIG = tomllib.loads((REPOSITORY / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
MODULES = sorted(
    f"{package}.{path.stem}" if path.stem != "__init__" else package
    for package in _CONFIG["packages"]
    for path in (REPOSITORY / _CONFIG["package-dir"][package]).glob("*.py")
    if path.stem != "__main__"
)
OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _examples(module_name: str) -> list[doctest.DocTest]:
    module = importlib.import_module(module_name)
    return [test for test in doctest.DocTestFinder(exclude_empty=True).find(module, module_name) if test.examples]


@pytest.mark.parametrize("module_name", MODULES or [None])
def test_doctests_pass(module_name):
    if module_name is None:
        pytest.fail("no library module found")
    runner = doctest.DocTestRunner(optionflags=OPTIONS)
    for test in _examples(module_name):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} doctest examples of {module_name} failed"


def test_the_library_has_running_doctests():
    """Not vacuous: examples exist, and most of them run (are not all skipped)."""
    attempted = 0
    for module_name in MODULES:
        for test in _examples(module_name):
            attempted += sum(not example.options.get(doctest.SKIP, False) for example in test.examples)
    assert attempted >= 10, f"only {attempted} doctest examples run in the library"
