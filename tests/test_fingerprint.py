"""Tests of kernels/fingerprint.py: the fingerprint follows the code of the stored-value modules, not their text."""

import ast
import re
import shutil
from pathlib import Path

import pytest

from basin_atlas.kernels import fingerprint
from basin_atlas.kernels.fingerprint import FINGERPRINT_MODULES, code_fingerprint, kernels_fingerprint

KERNELS = Path(fingerprint.__file__).resolve().parent
#: Kernel modules that no stored value depends on (see the FINGERPRINT_MODULES comment).
# errors, budget and arguments only refuse input before any work: no stored value depends on them.
NOT_FINGERPRINTED = {"errors.py", "budget.py", "arguments.py", "chaos.py", "fingerprint.py", "__init__.py", "lazy.py",
                     "continuation.py", "feasibility.py", "impact_basin.py",  # studies, not stored in an atlas
                     # The online planner's decision screen: reads an atlas, writes none.
                     "screen.py"}


@pytest.fixture
def copy(tmp_path):
    """A copy of the fingerprinted modules in a temporary folder; returns that folder."""
    for name in FINGERPRINT_MODULES:
        shutil.copy(KERNELS / name, tmp_path / name)
    return tmp_path


def rewrite_text(source):
    """``source`` with every docstring replaced, a comment before each, and comments and blank lines added."""
    lines = source.splitlines()
    documented = [
        node.body[0]
        for node in ast.walk(ast.parse(source))
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and ast.get_docstring(node, clean=False) is not None
    ]
    assert documented, "the module should have docstrings to rewrite"
    for statement in sorted(documented, key=lambda s: s.lineno, reverse=True):
        indent = " " * statement.col_offset
        lines[statement.lineno - 1 : statement.end_lineno] = [
            f"{indent}# A comment that was not there.",
            f'{indent}"""A different docstring.',
            "",
            f'{indent}It spans lines now."""',
        ]
    return "# A new first line.\n\n" + "\n".join(lines) + "\n\n# A comment at the end.\n"


def test_the_public_fingerprint_hashes_the_kernels_folder():
    value = kernels_fingerprint()
    assert re.fullmatch(r"[0-9a-f]{16}", value)
    assert value == code_fingerprint(KERNELS, FINGERPRINT_MODULES)
    assert kernels_fingerprint() is value  # cached


def test_comments_and_docstrings_do_not_change_the_fingerprint(copy):
    for name in FINGERPRINT_MODULES:
        path = copy / name
        edited = rewrite_text(path.read_text())
        assert edited != path.read_text()
        path.write_text(edited)
    assert code_fingerprint(copy, FINGERPRINT_MODULES) == kernels_fingerprint()


@pytest.mark.parametrize("name", FINGERPRINT_MODULES)
def test_a_code_change_in_any_listed_module_changes_the_fingerprint(copy, name):
    path = copy / name
    path.write_text(path.read_text() + "\n_PROBE = 0\n")
    assert code_fingerprint(copy, FINGERPRINT_MODULES) != kernels_fingerprint()


def test_a_changed_constant_or_operation_order_changes_the_fingerprint(copy):
    path = copy / "simulate.py"
    source = path.read_text()
    law = "-restitution * velocity_before + (1.0 + restitution) * paddle_velocity"
    assert source.count(law) == 1
    path.write_text(source.replace(law, "(1.0 + restitution) * paddle_velocity - restitution * velocity_before"))
    reordered = code_fingerprint(copy, FINGERPRINT_MODULES)
    assert reordered != kernels_fingerprint()
    path.write_text(re.sub(r"(?m)^BOUNDARY_SLACK = .*$", "BOUNDARY_SLACK = 2e-13", source))
    assert code_fingerprint(copy, FINGERPRINT_MODULES) not in (reordered, kernels_fingerprint())


def test_the_module_list_and_order_count(copy):
    assert code_fingerprint(copy, FINGERPRINT_MODULES[:-1]) != kernels_fingerprint()
    assert code_fingerprint(copy, FINGERPRINT_MODULES[::-1]) != kernels_fingerprint()


def test_the_list_covers_every_module_a_stored_value_imports():
    """The relative-import closure of the stored-value producers is exactly the list (plus errors.py)."""

    def relative_imports(name):
        modules = set()
        for node in ast.walk(ast.parse((KERNELS / name).read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                if node.module:
                    modules.add(node.module.split(".")[0] + ".py")
                else:
                    modules.update(alias.name + ".py" for alias in node.names)
        return modules

    # tile.simulate_tile -> label, steps; interpolate.basin_margin -> margin; catalogue -> orbit variables.
    # An [excitation] atlas (MODEL.md 10): sinusoid's tile kernel -> label, steps; orbit_search -> its catalogue.
    closure, frontier = set(), ["tile.py", "interpolate.py", "catalogue.py", "sinusoid.py", "orbit_search.py",
                                "piecewise.py"]
    while frontier:
        name = frontier.pop()
        if name not in closure:
            closure.add(name)
            frontier.extend(relative_imports(name))
    refusals = {"errors.py", "budget.py", "arguments.py"}
    assert closure - refusals == set(FINGERPRINT_MODULES)
    assert not closure & (NOT_FINGERPRINTED - refusals)
    listed = {path.name for path in KERNELS.glob("*.py")}
    assert listed == set(FINGERPRINT_MODULES) | NOT_FINGERPRINTED, "a new kernel module: decide whether it is fingerprinted"


def test_a_syntax_error_names_the_file(copy):
    (copy / "tile.py").write_text("def broken(:\n")
    with pytest.raises(SyntaxError, match="tile.py"):
        code_fingerprint(copy, FINGERPRINT_MODULES)


@pytest.mark.parametrize("version", ["3.12", "3.13"])
def test_the_fingerprint_is_the_same_on_other_pythons(version):
    """A driver and its workers may run different Python versions; equal kernels must agree.

    kernels/fingerprint.py uses the standard library only, so another interpreter can load it alone.
    """
    import glob
    import os
    import subprocess

    # pyenv keeps other versions without putting them on PATH (its shims then refuse to run them).
    found = sorted(glob.glob(os.path.expanduser(f"~/.pyenv/versions/{version}.*/bin/python")))
    interpreter = found[-1] if found else shutil.which(f"python{version}")
    if interpreter is None:
        pytest.skip(f"no python{version} on this machine")
    code = ("import importlib.util, sys\n"
            f"spec = importlib.util.spec_from_file_location('fingerprint', {str(KERNELS / 'fingerprint.py')!r})\n"
            "module = importlib.util.module_from_spec(spec); spec.loader.exec_module(module)\n"
            f"print(module.code_fingerprint({str(KERNELS)!r}))")
    result = subprocess.run([interpreter, "-c", code], capture_output=True, text=True, timeout=120)
    if result.returncode != 0 and "pyenv: python" in result.stderr:
        pytest.skip(result.stderr.strip().splitlines()[0])
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == kernels_fingerprint()
