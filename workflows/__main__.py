"""``python -m basin_atlas.workflows``: the ``basin-atlas`` command line."""

from .cli import main

main(prog_name="basin-atlas")
