"""The kernels' numba cache is named by a digest of every kernel module (kernels._numba)."""

from pathlib import Path

from basin_atlas.kernels import simulate
from basin_atlas.kernels._numba import KERNELS_DIRECTORY, jit, kernel_cache_directory, kernel_sources_digest


def test_the_digest_changes_with_any_kernel_module(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 2\n")
    before = kernel_sources_digest(tmp_path)
    assert kernel_sources_digest(tmp_path) == before  # deterministic
    other = tmp_path / "other"
    other.mkdir()
    (other / "a.py").write_text("x = 1\n")
    (other / "b.py").write_text("y = 3\n")  # a helper module changed, its caller did not
    assert kernel_sources_digest(other) != before
    renamed = tmp_path / "renamed"
    renamed.mkdir()
    (renamed / "a.py").write_text("x = 1\n")
    (renamed / "c.py").write_text("y = 2\n")
    assert kernel_sources_digest(renamed) != before


def test_kernels_are_cached_under_the_digest_directory(monkeypatch, tmp_path):
    directory = kernel_cache_directory()
    assert directory.name == f"kernels-{kernel_sources_digest(KERNELS_DIRECTORY)}"
    dispatcher = next(value for value in vars(simulate).values() if hasattr(value, "_cache")
                      and getattr(value._cache, "_cache_path", None))
    assert Path(dispatcher._cache._cache_path).is_relative_to(directory)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert kernel_cache_directory().parent == tmp_path / "basin-atlas"


def test_a_jit_outside_the_decoration_keeps_numbas_own_cache_setting():
    from numba.core import config

    before = config.CACHE_DIR

    @jit
    def twice(x):
        return 2 * x

    assert twice(3) == 6
    assert config.CACHE_DIR == before
