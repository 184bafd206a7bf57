"""The study results name their figures by the name of an :mod:`atlas.figures` function (``FigureFile.function``),
resolved only when the figures are written: every name a study module can give must be a function there."""

import ast
from pathlib import Path

import pytest

ATLAS = Path(__file__).resolve().parents[1] / "atlas"


def _figure_function_names() -> dict[str, str]:
    """Figure function name -> where a ``FigureFile(...)`` call in the atlas's modules names it."""
    names = {}
    for path in sorted(ATLAS.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "FigureFile"):
                continue
            given = {keyword.arg: keyword.value for keyword in node.keywords}
            function = node.args[2] if len(node.args) > 2 else given.get("function")
            where = f"{path.name}:{node.lineno}"
            # a name computed at run time could not be checked here: the studies give it as a literal
            assert isinstance(function, ast.Constant) and isinstance(function.value, str), \
                f"{where}: FigureFile's function is not a string literal"
            names[function.value] = where
    return names


def test_every_figure_a_study_names_is_a_figure_function():
    figures = pytest.importorskip("basin_atlas.atlas.figures")
    names = _figure_function_names()
    # reliability, patterns, attractor (5), metrics, feasibility, stability (3)
    assert len(names) >= 12, names
    missing = {name: where for name, where in names.items() if not callable(getattr(figures, name, None))}
    assert not missing, f"FigureFile names no function of atlas.figures: {missing}"
