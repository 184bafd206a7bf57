"""Run import-linter's contracts (pyproject.toml ``[tool.importlinter]``) on basin_atlas as it installs.

grimp, import-linter's graph builder, finds a package's modules by walking its folder. In this
repository ``basin_atlas/`` holds only ``__init__.py``: ``[tool.setuptools] package-dir`` maps the
root folders (kernels/, atlas/, ...) into the package, and an editable install resolves them through
an import hook that grimp does not follow. So this script lays the package out in a temporary folder
as a wheel would (read from the same package-dir table, so a new subpackage is linted as soon as it
is packaged), and runs ``lint-imports`` there. grimp reads every import statement, function-level
ones included, so a cycle closed inside a function breaks the contract too.

Usage: ``python tests/import_contract.py`` (exit status of lint-imports; CI runs it).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def package_source(package: str, package_dirs: dict[str, str]) -> Path:
    """The folder of ``package`` as setuptools resolves it: its own package-dir entry, or its nearest
    listed parent's folder followed by the remaining name parts (``basin_atlas.workflows.specs`` is
    ``workflows/specs``)."""
    parts = package.split(".")
    for cut in range(len(parts), 0, -1):
        parent = ".".join(parts[:cut])
        if parent in package_dirs:
            return Path(package_dirs[parent]).joinpath(*parts[cut:])
    return Path(*parts)


def lay_out_package(destination: Path, root: Path = ROOT) -> Path:
    """Copy the ``basin_atlas`` package of the checkout ``root`` into ``destination`` in its installed layout.

    Returns the package folder ``destination/basin_atlas``. Package data (the spec files) comes along.
    """
    config = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    package_dirs = config["package-dir"]
    for package in config["packages"]:
        source = root / package_source(package, package_dirs)
        target = destination.joinpath(*package.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for module in source.glob("*.py"):
            shutil.copy2(module, target / module.name)
        for data in config.get("package-data", {}).get(package, []):
            for path in source.glob(data):
                (target / path.relative_to(source)).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, target / path.relative_to(source))
    return destination / "basin_atlas"


def lint_imports(folder: Path, *, capture: bool = False) -> subprocess.CompletedProcess:
    """Run ``lint-imports`` with this repository's contracts on the package laid out in ``folder``."""
    executable = Path(sys.executable).with_name("lint-imports")
    # The working directory and PYTHONPATH are the copy, so `import basin_atlas` finds it and not
    # the checkout (whose basin_atlas/ folder lacks the subpackages) or the editable install.
    environment = {**os.environ, "PYTHONPATH": str(folder)}
    return subprocess.run([str(executable), "--no-cache", str(ROOT / "pyproject.toml")], cwd=folder,
                          env=environment, capture_output=capture, text=True, check=False)


def run_contracts(*, capture: bool = False) -> subprocess.CompletedProcess:
    """Lay the package out in a temporary folder and run ``lint-imports`` over it."""
    with tempfile.TemporaryDirectory(prefix="basin-atlas-imports-") as folder:
        lay_out_package(Path(folder))
        return lint_imports(Path(folder), capture=capture)


if __name__ == "__main__":
    sys.exit(run_contracts().returncode)
