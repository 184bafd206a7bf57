"""The one error family of basin-atlas (STYLE.md 13).

Every error that bad input, a bad spec or a bad store can cause derives from
:class:`BasinAtlasError`, so the CLI catches one type and prints one line. It lives in
``kernels`` (the bottom layer) because every package raises it; it is re-exported as
``basin_atlas.BasinAtlasError``. It derives from ``ValueError``: every such error is a
value the caller gave (an argument, a spec key, a store path) that cannot be used.
"""

__all__ = ["BasinAtlasError"]


class BasinAtlasError(ValueError):
    """Bad input to basin-atlas: the message names the argument, its value and what is valid."""
