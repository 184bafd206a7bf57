"""Options and arguments shared by several commands, defined once."""

from __future__ import annotations

import json
from typing import Any

import click

__all__ = ["DECISION_METHOD_CHOICES", "echo_json", "json_option", "open_store", "seed_option", "store_argument"]

#: The decision methods of the planner and the studies (atlas.switching.DECISION_METHODS), for --method.
DECISION_METHOD_CHOICES = ("nna", "waa", "ca", "ra", "margin", "thesis", "direct")

#: STORE: a local directory, a zip, or an fsspec URL (s3://..., https://...); checked when opened.
store_argument = click.argument("store", metavar="STORE")

json_option = click.option("--json", "as_json", is_flag=True, default=False,
                           help="Print one JSON document on stdout instead of the text summary.")


def seed_option(help_text: str = "Seed of every random draw, for reproducible runs."):
    return click.option("--seed", default=0, show_default=True, type=int, help=help_text)


def method_option(default: str = "ra"):
    return click.option(
        "--method", default=default, show_default=True, type=click.Choice(DECISION_METHOD_CHOICES, case_sensitive=False),
        help="How a switching decision is made: an atlas look-up (nna, waa, ca, ra, margin), 'thesis' (RA, "
             "WAA for P21) or 'direct' (simulate the measured state).",
    )


def open_store(store: str):
    """``basin_atlas.open(store)`` after checking that STORE is an atlas (one clear line if not)."""
    from ..atlas import open_atlas
    from ..pipeline.store import check_store_exists

    check_store_exists(store)
    return open_atlas(store)


def echo_json(payload: Any) -> None:
    """Print ``payload`` as indented JSON (numpy scalars become numbers)."""
    click.echo(json.dumps(payload, indent=2, sort_keys=True, default=_plain))


def _plain(value: Any):
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    raise TypeError(f"cannot write {value!r} as JSON")
