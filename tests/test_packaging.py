"""One installable package: the wheel, its names, its import cost, and notebook-safe entry points."""

from __future__ import annotations

import asyncio
import builtins
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import numpy as np
import pytest

import basin_atlas

from conftest import REPOSITORY, SMALL_SPEC

#: The design card's folders; none may ever be installed or imported as a top-level module.
GENERIC_NAMES = ("kernels", "pipeline", "publication", "atlas", "workflows")


def _run(command, cwd, env=None, timeout=600):
    result = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, f"{command} failed:\n{result.stdout}\n{result.stderr}"
    return result.stdout


def test_every_module_imports_under_basin_atlas_only():
    import importlib
    import pkgutil

    names = []
    for package in ("kernels", "pipeline", "atlas", "workflows"):  # each its own folder (package-dir)
        module = importlib.import_module(f"basin_atlas.{package}")
        names += [info.name for info in pkgutil.walk_packages(module.__path__, f"basin_atlas.{package}.")
                  if not info.name.endswith("__main__")]
    assert {"basin_atlas.kernels.simulate", "basin_atlas.pipeline.driver", "basin_atlas.atlas.query",
            "basin_atlas.workflows.cli"} <= set(names)

    for name in names:
        importlib.import_module(name)
    assert not [name for name in GENERIC_NAMES if name in sys.modules]


def test_star_import_shadows_no_builtin_and_the_surface_is_there():
    namespace: dict = {}
    exec("from basin_atlas import *", namespace)
    exported = set(namespace) - {"__builtins__"}
    assert not exported & set(dir(builtins)), "from basin_atlas import * must not shadow a builtin (open!)"
    assert {"build", "load_spec", "plan", "open_atlas", "__version__", "BasinAtlasError"} <= exported
    assert basin_atlas.open is basin_atlas.open_atlas
    assert issubclass(basin_atlas.BasinAtlasError, ValueError)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        basin_atlas.nothing  # noqa: B018


def test_builtin_specs_load_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # outside the checkout: no path "reference" or "reference.toml" here
    spec = basin_atlas.load_spec("reference")
    assert spec.spec_hash == basin_atlas.load_spec(REPOSITORY / "workflows" / "specs" / "reference.toml").spec_hash
    with pytest.raises(basin_atlas.BasinAtlasError, match="built-in atlas specs are \\['attractor', .*'metrics', .*'reference'"):
        basin_atlas.load_spec("referenc")


def _light_import_check(store: Path) -> str:
    return (
        "import sys, basin_atlas\n"
        f"a = basin_atlas.open({str(store)!r})\n"
        "s = a.slice(phase=0.75, restitution=0.8)\n"
        "member, unknown = s.classify_one(0.05, -0.5, orbit='P11', method='ra')\n"
        "heavy = sorted(m for m in ('distributed', 'matplotlib', 'click', 'tqdm') if m in sys.modules)\n"
        "print(heavy)\n"
    )


def test_a_query_only_user_loads_no_distributed_click_or_matplotlib(small_store):
    output = subprocess.run([sys.executable, "-c", _light_import_check(small_store)], capture_output=True, text=True,
                            cwd=small_store.parent, timeout=300)
    assert output.returncode == 0, output.stderr
    assert output.stdout.strip() == "[]"


def test_build_verify_and_classify_inside_a_running_event_loop(small_spec, tmp_path):
    """What a Jupyter user does: call the synchronous API from a thread whose event loop is running."""
    from basin_atlas.pipeline import verify_store

    store = tmp_path / "notebook.zarr"

    async def notebook_cell():
        assert asyncio.get_running_loop().is_running()
        report = basin_atlas.build(small_spec, store, workers=1, progress=False)
        verified = verify_store(store)
        atlas = basin_atlas.open(store)
        member, unknown = atlas.classify(np.array([0.05]), np.array([-0.5]), orbit="P11", method="nna",
                                         restitution=0.8)
        return report, verified, member, unknown

    report, verified, member, unknown = asyncio.run(notebook_cell())
    assert report.tiles_computed == report.tiles_total == 8
    assert verified.ok
    assert member.shape == unknown.shape == (1,)


def test_cli_errors_are_one_line_without_traceback(tmp_path, small_store):
    import zarr

    missing = tmp_path / "missing.zarr"
    plain = tmp_path / "plain.zarr"  # a zarr store, but not an atlas
    zarr.open_group(str(plain), mode="w").create_array("a", shape=(3,), dtype="i1")
    cases = {
        ("info", str(missing)): "does not exist",
        ("verify", str(missing)): "does not exist",
        ("build", "nonexistent-spec", "--store", str(tmp_path / "a.zarr")): "built-in atlas specs are",
        ("build", "reference", "--store", str(plain)): "basin-atlas build did not write",
        ("plot", str(plain), "--out", str(tmp_path / "a.png")): "not an atlas built by basin-atlas",
        ("plot", str(small_store), "--out", str(tmp_path / "a.txt"), "--restitution", "0.8"): "does not match",
        ("plot", str(small_store), "--out", str(tmp_path / "a.png"), "--restitution", "0.9"): "restitution=0.9 is not in",
        ("plan", str(small_store), "--pattern", "P99"): "is not an orbit",
        ("info", "zzz://nowhere/a.zarr"): "is not a store URL scheme",
        ("plan", str(small_store), "--pattern", "P11"): "the planner needs one paddle",
    }
    for arguments, message in cases.items():
        result = subprocess.run([sys.executable, "-m", "basin_atlas.workflows", "--log-level", "warning", *arguments],
                                capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert result.returncode == 1, (arguments, result)
        assert "Traceback" not in result.stderr
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("Error: ") and message in lines[0], (arguments, result.stderr)
    assert sorted(path.name for path in plain.iterdir()) == ["a", "zarr.json"]  # build wrote nothing into it
    # The swept axis chosen with its option, as for plot.
    chosen = subprocess.run([sys.executable, "-m", "basin_atlas.workflows", "plan", str(small_store), "--pattern", "P11",
                             "--restitution", "0.8", "--give-up", "5"], capture_output=True, text=True, timeout=120)
    assert chosen.returncode == 0 and "pattern P11 with PREDICTED, seed 0" in chosen.stdout, chosen.stderr


def test_cli_json_output(small_store):
    from click.testing import CliRunner

    from basin_atlas.workflows.cli import main

    info = CliRunner().invoke(main, ["info", str(small_store), "--json"])
    assert info.exit_code == 0, info.output
    document = json.loads(info.stdout)
    assert document["tiles_present"] == document["tiles_total"] == 8 and document["finalized"]
    assert document["dimensions"]["restitution"] == 2
    assert abs(sum(document["label_fractions"].values()) - 1.0) < 1e-12
    verify = CliRunner().invoke(main, ["verify", str(small_store), "--json"])
    assert verify.exit_code == 0, verify.output
    assert json.loads(verify.stdout)["ok"] is True


def test_help_imports_no_command_module():
    code = ("import sys\nfrom basin_atlas.workflows.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in sys.modules if m.startswith('basin_atlas.workflows.') or m in "
            "('numpy', 'numba', 'dask', 'zarr', 'xarray', 'matplotlib')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    # workflows.errors (the boundary's error translation, stdlib and click only) loads with the group.
    assert result.stdout.strip().splitlines()[-1] == "['basin_atlas.workflows.cli', 'basin_atlas.workflows.errors']"


@pytest.mark.slow
def test_wheel_installs_one_package_and_works_outside_the_checkout(tmp_path):
    """Build the wheel, install it into a fresh venv, and use it from a directory outside the checkout."""
    # Build from a copy: setuptools writes build/ beside the sources, which must not litter the checkout.
    source = tmp_path / "source"
    shutil.copytree(REPOSITORY, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "*.egg-info", "*.zarr", "__pycache__", ".hypothesis", ".pytest_cache"))
    wheels = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(source)], cwd=tmp_path)
    (wheel,) = wheels.glob("basin_atlas-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        top_level = {name.split("/")[0] for name in archive.namelist()}
        members = archive.namelist()
    assert {name for name in top_level if not name.endswith(".dist-info")} == {"basin_atlas"}
    assert "basin_atlas/workflows/specs/reference.toml" in members
    assert not [name for name in members if "/tests/" in name or "/benchmarks/" in name or name.endswith(".zarr")]

    fresh = tmp_path / "fresh"
    venv.create(fresh, with_pip=True)
    python = fresh / "bin" / "python"
    _run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], cwd=tmp_path)
    # The dependencies come from this test environment through a .pth line (a plain path entry: the
    # editable install's own .pth hook there is not run, so only the wheel provides basin_atlas).
    fresh_site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                           cwd=tmp_path).strip())
    (fresh_site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    installed = {path.name for path in fresh_site.iterdir()}
    assert not installed & set(GENERIC_NAMES), f"generic top-level names installed: {installed & set(GENERIC_NAMES)}"

    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH",)}
    where = _run([str(python), "-c", "import basin_atlas; print(basin_atlas.__file__)"], cwd=outside, env=env)
    assert Path(where.strip()).is_relative_to(fresh_site), where
    (outside / "small.toml").write_text(SMALL_SPEC)
    cli = fresh / "bin" / "basin-atlas"
    _run([str(cli), "build", "small.toml", "--store", "small.zarr", "--no-progress"], cwd=outside, env=env)
    info = json.loads(_run([str(cli), "info", "small.zarr", "--json"], cwd=outside, env=env))
    assert info["finalized"] and info["basin_atlas_version"] == basin_atlas.__version__
    # A built-in spec by name, from the installed wheel (its default 512 x 512 grid).
    _run([str(cli), "build", "reference", "--store", "reference.zarr", "--no-progress", "--workers", "2"],
         cwd=outside, env=env)
    assert "OK:" in _run([str(cli), "verify", "reference.zarr"], cwd=outside, env=env)
    assert _run([str(python), "-c", _light_import_check(outside / "small.zarr")], cwd=outside, env=env).strip() == "[]"


def test_every_option_of_every_command_has_help_text():
    import click

    from basin_atlas.workflows.cli import COMMANDS, main

    context = click.Context(main)
    assert main.list_commands(context) == list(COMMANDS)
    missing = []
    for name in COMMANDS:
        command = main.get_command(context, name)
        assert command.help, f"{name} has no help text"
        missing += [f"{name} {parameter.opts}" for parameter in command.params
                    if isinstance(parameter, click.Option) and not parameter.help]
    missing += [f"basin-atlas {p.opts}" for p in main.params if isinstance(p, click.Option) and not p.help]
    assert not missing, f"options without help text: {missing}"


def test_read_only_commands_take_fsspec_urls(small_store, tmp_path):
    """``file://`` goes through fsspec exactly as ``s3://`` or ``https://`` do."""
    from click.testing import CliRunner

    from basin_atlas.workflows.cli import main

    url = small_store.resolve().as_uri()
    assert url.startswith("file://")
    runner = CliRunner()
    info = runner.invoke(main, ["info", url, "--json"])
    assert info.exit_code == 0, info.output
    assert json.loads(info.stdout)["finalized"] is True
    verify = runner.invoke(main, ["verify", url])
    assert verify.exit_code == 0 and "OK: 8 tiles" in verify.stdout, verify.output
    figure = tmp_path / "url.png"
    plot = runner.invoke(main, ["plot", url, "--out", str(figure), "--restitution", "0.8"])
    assert plot.exit_code == 0 and figure.stat().st_size > 1000, plot.output
    attractor = runner.invoke(main, ["attractor", url, "--out", str(tmp_path / "attractor"), "--samples", "50",
                                     "--lyapunov-impacts", "50", "--no-progress"])
    assert attractor.exit_code == 0, attractor.output
    assert (tmp_path / "attractor" / "attractor.md").is_file()
    missing = runner.invoke(main, ["info", url.replace("small.zarr", "absent.zarr")])
    assert missing.exit_code == 1 and "absent.zarr' does not exist" in missing.stderr, missing.output


def test_a_missing_optional_dependency_names_its_extra(small_store, tmp_path):
    """``plot`` without matplotlib (the [plots] extra) is one line that says what to install."""
    code = ("import sys; sys.modules['matplotlib'] = None\n"  # makes `import matplotlib` fail as if absent
            "from basin_atlas.workflows.cli import main\n"
            f"main(['plot', {str(small_store)!r}, '--out', {str(tmp_path / 'a.png')!r}, '--restitution', '0.8'])")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result
    assert result.stderr.strip().splitlines()[-1] == "Error: this command needs matplotlib: pip install 'basin-atlas[plots]'"
    assert "Traceback" not in result.stderr
