"""The package's shape: the import-layer contract, no cycles, no private names across modules.

import-linter (pyproject ``[tool.importlinter]``, run through :mod:`import_contract`) checks the
layers workflows -> publication -> pipeline -> atlas -> kernels and that the modules of each package
import each other without cycles, function-level imports included. The AST checks here add what
import-linter does not express: a library module never imports a project module inside a function
(that is how cycles hid), and no module imports another module's private name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import import_contract

ROOT = Path(__file__).resolve().parents[1]
#: The library packages, whose modules import each other only at module level. workflows/ is not
#: one of them: its click commands import their study inside the command, so `basin-atlas --help`
#: does not load numba kernels, xarray and matplotlib (it imports only higher-layer code there).
LIBRARY = ("kernels", "atlas", "pipeline", "publication")


def _modules(*folders: str) -> list[Path]:
    return sorted(path for folder in folders for path in (ROOT / folder).glob("*.py"))


def _is_project_import(node: ast.ImportFrom | ast.Import) -> bool:
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == "basin_atlas"
    return any(alias.name.split(".")[0] == "basin_atlas" for alias in node.names)


def _imports_inside_functions(path: Path) -> list[str]:
    found = []
    for function in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(function):
                if isinstance(node, ast.Import | ast.ImportFrom) and _is_project_import(node):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} ({ast.unparse(node)}) in {function.name}()")
    return found


def test_the_import_contract_holds():
    result = import_contract.run_contracts(capture=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_library_modules_import_project_modules_only_at_module_level():
    found = sorted({line for path in _modules(*LIBRARY) for line in _imports_inside_functions(path)})
    assert not found, "function-level imports of project modules:\n" + "\n".join(found)


@pytest.mark.parametrize("folders", [("kernels", "atlas", "pipeline", "publication", "workflows", "basin_atlas"),
                                     ("benchmarks",), ("tests",)], ids=["library", "benchmarks", "tests"])
def test_no_private_name_is_imported_from_another_module(folders):
    """``from module import _name``: a private name is the module's own; import a public one instead."""
    found = []
    for path in _modules(*folders):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and _is_project_import(node) or (
                    isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "benchmarks"):
                private = [alias.name for alias in node.names if alias.name.startswith("_") and not alias.name.startswith("__")]
                if private:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {private} from {node.module!r}")
    assert not found, "\n".join(found)


def test_the_contract_sees_function_level_cycles(tmp_path):
    """The contract is not vacuous: a cycle closed by an import inside a function breaks it."""
    package = import_contract.lay_out_package(tmp_path)
    (package / "kernels" / "zz_probe_a.py").write_text("from . import zz_probe_b\n")
    (package / "kernels" / "zz_probe_b.py").write_text("def f():\n    from . import zz_probe_a\n")
    result = import_contract.lint_imports(tmp_path, capture=True)
    assert result.returncode != 0
    assert "zz_probe" in result.stdout
