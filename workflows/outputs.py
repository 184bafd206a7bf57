"""What a command wrote, printed for its user: each figure's absolute path and size.

Imports click and the standard library only, so that a command using it keeps a fast ``--help``
(``workflows._options`` loads numba through ``atlas.switching``).
"""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["IMAGE_SUFFIXES", "echo_figures", "file_description"]

#: Image suffixes matplotlib writes: what a command's --out may name, and how its figures are told from its tables.
IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp")


def file_description(path) -> str:
    """``/abs/path/fig.png (123 KiB)``: where a written file is and how big, so that a user knows what to open."""
    target = Path(path)
    if not target.is_file():
        return str(target.resolve())
    size = target.stat().st_size
    return f"{target.resolve()} ({size / 1024:.0f} KiB)" if size >= 1024 else f"{target.resolve()} ({size} bytes)"


def echo_figures(paths) -> None:
    """Print ``wrote PATH (SIZE)`` for each figure (a file with one of :data:`IMAGE_SUFFIXES`) among ``paths``."""
    for path in paths:
        if Path(path).suffix.lower() in IMAGE_SUFFIXES:
            click.echo(f"wrote {file_description(path)}")
