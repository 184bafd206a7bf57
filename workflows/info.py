"""``basin-atlas info STORE``: dimensions, parameter values, completeness and label fractions.

The command's imports sit inside functions so that ``basin-atlas --help`` loads no xarray or zarr; they
import the layers below (the pipeline's store status, the atlas's summary), never to dodge a cycle.
"""

from __future__ import annotations

import click

from ._options import echo_json, json_option, store_argument

__all__ = ["command", "summary"]


def summary(store: str) -> dict:
    """Everything ``info`` reports, as plain data (the ``--json`` document)."""
    return _store_summary(store).to_json()


def _store_summary(store: str):
    from ..atlas.info import store_summary
    from ..pipeline.verify import store_status

    status = store_status(store)
    return store_summary(store, tiles_total=len(status.plan.tiles),
                         tiles_present=len(status.plan.tiles) - len(status.missing), finalized=status.finalized)


@click.command("info")
@store_argument
@json_option
def command(store: str, as_json: bool) -> None:
    """Summarize the atlas in STORE (a local directory or an fsspec URL)."""
    result = _store_summary(store)
    if as_json:
        echo_json(result.to_json())
        return
    for line in result.lines():
        click.echo(line)
