"""Declarative argument kinds: one table entry per argument gives its type, unit, range and meaning,
and the checks, their error messages and the reference tables of the docs are generated from it.

Two uses, one vocabulary:

- a *spec schema* (:class:`Key` entries: section, key, kind, default, unit, meaning), read from
  parsed TOML by :func:`read_tables` (unknown sections and keys, wrong types, values out of range,
  each refused with one message that names the key, the value and what is valid), and rendered
  as Markdown by :func:`reference_table` (``pipeline.schema_spec``, ``atlas.study_spec``);
- the public kernel functions, which check each argument at their entry with :func:`check`
  (``check("samples", samples, Integer(1, 10**7))``) and get the same message form as the
  parameter bundles of :mod:`.params`: ``name=value is invalid: expected ...``.

The rules every kind keeps: a bool is never a number, a string never a number, a non-finite float
is refused unless the kind allows it, and an integer too large for a float is refused as such.
Lives in ``kernels`` (the bottom layer, stdlib and numpy only) because every layer checks arguments.

>>> check("samples", 10, Integer(1, 100))
10
>>> check("samples", True, Integer(1, 100))
Traceback (most recent call last):
...
basin_atlas.kernels.errors.BasinAtlasError: samples=True is invalid: expected an integer in [1, 100], got bool
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import BasinAtlasError
from .params import short_repr

__all__ = [
    "DERIVED",
    "Address",
    "Choice",
    "Flag",
    "Integer",
    "Invalid",
    "Key",
    "Kind",
    "Optional",
    "Real",
    "RealList",
    "Text",
    "TextList",
    "check",
    "check_instance",
    "read_tables",
    "reference_table",
]

#: Longest text a text kind accepts unless it says otherwise (a title, a queue name).
MAX_TEXT = 4096
#: Longest list a list kind accepts unless it says otherwise.
MAX_LIST = 100_000


class Invalid(Exception):  # noqa: N818 - a control-flow signal inside this module's kinds, never raised to users
    """Raised by :meth:`Kind.parse`: ``expected`` says what is valid (turned into a BasinAtlasError by the caller)."""

    def __init__(self, expected: str, where: str = "", item: Any = None):
        super().__init__(expected)
        self.expected = expected
        self.where = where  # an index suffix such as "[3]" for an element of a list ...
        self.item = item  # ... and that element

    def shown(self, value: Any) -> str:
        """The offending value as messages show it: the element when one is named, else ``value``."""
        return short_repr(self.item if self.where else value)


class Kind:
    """The type and range of one argument. ``parse`` returns the normalized value or raises :class:`Invalid`."""

    def parse(self, value: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError


def _unwrap(value: Any) -> Any:
    """A 0-d numpy array as its scalar (a 0-d array is a number to numpy users)."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value[()]
    return value


def _bound(value: float | None, default: str) -> str:
    if value is None:
        return default
    return repr(value) if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class Real(Kind):
    """A finite real number (int or float, never bool or str) in an interval; ends open unless closed."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    finite: bool = True

    def parse(self, value: Any) -> float:
        value = _unwrap(value)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            raise Invalid(f"expected {self.describe()}, got {type(value).__name__}")
        try:
            number = float(value)
        except (OverflowError, TypeError, ValueError):
            raise Invalid(f"expected {self.describe()}; it is too large for a float") from None
        if math.isnan(number) or (self.finite and math.isinf(number)):
            raise Invalid(f"expected {self.describe()}")
        low_bad = self.low is not None and (number <= self.low if self.low_open else number < self.low)
        high_bad = self.high is not None and (number >= self.high if self.high_open else number > self.high)
        if low_bad or high_bad:
            raise Invalid(f"expected {self.describe()}")
        return number

    def describe(self) -> str:
        what = "a finite number" if self.finite else "a number (not NaN)"
        if self.low is None and self.high is None:
            return what
        left = "(" if self.low_open or self.low is None else "["
        right = ")" if self.high_open or self.high is None else "]"
        return f"{what} in {left}{_bound(self.low, '-inf')}, {_bound(self.high, 'inf')}{right}"


@dataclass(frozen=True)
class Integer(Kind):
    """An integer (Python or numpy, never bool or float) in ``[low, high]``."""

    low: int | None = None
    high: int | None = None

    def parse(self, value: Any) -> int:
        value = _unwrap(value)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
            raise Invalid(f"expected {self.describe()}, got {type(value).__name__}")
        number = int(value)
        if (self.low is not None and number < self.low) or (self.high is not None and number > self.high):
            raise Invalid(f"expected {self.describe()}")
        return number

    def describe(self) -> str:
        if self.low is None and self.high is None:
            return "an integer"
        return f"an integer in [{_bound(self.low, '-inf')}, {_bound(self.high, 'inf')}]"


@dataclass(frozen=True)
class Flag(Kind):
    """``true`` or ``false`` (a bool; never a number or a string)."""

    def parse(self, value: Any) -> bool:
        value = _unwrap(value)
        if not isinstance(value, (bool, np.bool_)):
            raise Invalid(f"expected true or false, got {type(value).__name__}")
        return bool(value)

    def describe(self) -> str:
        return "true or false"


@dataclass(frozen=True)
class Text(Kind):
    """A string of at most ``max_length`` characters, non-empty unless ``empty``, without control characters
    unless ``control``."""

    max_length: int = MAX_TEXT
    empty: bool = True
    control: bool = False

    def parse(self, value: Any) -> str:
        if not isinstance(value, str):
            raise Invalid(f"expected {self.describe()}, got {type(value).__name__}")
        if len(value) > self.max_length:
            raise Invalid(f"expected {self.describe()}; it has {len(value)} characters")
        if not self.empty and not value.strip():
            raise Invalid(f"expected {self.describe()}")
        if not self.control and any(ord(char) < 0x20 and char not in "\t\n" for char in value):
            raise Invalid(f"expected {self.describe()}; it holds a control character")
        return value

    def describe(self) -> str:
        return f"{'a non-empty' if not self.empty else 'a'} string of at most {self.max_length} characters"


@dataclass(frozen=True)
class Choice(Kind):
    """One of a fixed set of strings."""

    values: tuple[str, ...]

    def parse(self, value: Any) -> str:
        if not isinstance(value, str) or value not in self.values:
            got = "" if isinstance(value, str) else f", got {type(value).__name__}"
            raise Invalid(f"expected {self.describe()}{got}")
        return value

    def describe(self) -> str:
        return "one of " + ", ".join(repr(value) for value in self.values)


@dataclass(frozen=True)
class Optional(Kind):
    """``kind``, or absent (``None``): the key may be left out, and nothing else means "absent"."""

    kind: Kind

    def parse(self, value: Any) -> Any:
        return None if value is None else self.kind.parse(value)

    def describe(self) -> str:
        return f"{self.kind.describe()}, or left out"


@dataclass(frozen=True)
class Address(Kind):
    """A network address ``scheme://host:port`` (or ``host:port``, scheme ``default``): a scheme of
    ``schemes``, a host of letters, digits, ``.-_`` or a bracketed IPv6 address, a port in [1, 65535]."""

    schemes: tuple[str, ...] = ("tcp",)
    default: str = "tcp"
    port_required: bool = False

    def parse(self, value: Any) -> str:
        if not isinstance(value, str):
            raise Invalid(f"expected {self.describe()}, got {type(value).__name__}")
        scheme, sep, rest = value.partition("://")
        if not sep:
            scheme, rest = self.default, value
        if scheme not in self.schemes:
            raise Invalid(f"expected {self.describe()}; the scheme {scheme!r} is not one of them")
        host, port = rest, None
        if rest.startswith("["):
            host, _, tail = rest[1:].partition("]")
            port = tail[1:] if tail.startswith(":") else (None if not tail else "")
            valid_host = bool(host) and all(char in "0123456789abcdefABCDEF:." for char in host)
        else:
            if ":" in rest:
                host, _, port = rest.rpartition(":")
            valid_host = bool(host) and all(char.isalnum() or char in ".-_" for char in host) and host.isascii()
        if not valid_host or len(value) > 1024:
            raise Invalid(f"expected {self.describe()}; {rest!r} has no valid host name")
        if port is None:
            if self.port_required:
                raise Invalid(f"expected {self.describe()}; the port is missing")
        elif not (port.isdigit() and port.isascii() and 1 <= int(port) <= 65535):
            raise Invalid(f"expected {self.describe()}; the port {port!r} is not in [1, 65535]")
        return value

    def describe(self) -> str:
        return f"an address scheme://host:port with scheme {' or '.join(self.schemes)} (e.g. tcp://host:8786)"


def _sequence(value: Any, kind: Kind) -> Sequence:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise Invalid(f"expected {kind.describe()}, got {type(value).__name__}")
    if isinstance(value, np.ndarray) and value.ndim != 1:
        raise Invalid(f"expected {kind.describe()}, got a {value.ndim}-d array")
    return value


@dataclass(frozen=True)
class RealList(Kind):
    """A list of ``item`` numbers, ``min_length`` to ``max_length`` long, strictly increasing if ``increasing``."""

    item: Real = field(default_factory=Real)
    min_length: int = 1
    max_length: int = MAX_LIST
    increasing: bool = False
    integers: bool = False  # items are integers (Integer(item.low, item.high) semantics)

    def parse(self, value: Any) -> tuple:
        items = _sequence(value, self)
        if not self.min_length <= len(items) <= self.max_length:
            raise Invalid(f"expected {self.describe()}; it has {len(items)} items")
        element = Integer(None if self.item.low is None else math.ceil(self.item.low),
                          None if self.item.high is None else math.floor(self.item.high)) if self.integers else self.item
        numbers_ = []
        for position, item in enumerate(items):
            try:
                numbers_.append(element.parse(item))
            except Invalid as error:
                raise Invalid(error.expected, where=f"[{position}]", item=item) from None
        if self.increasing and any(b <= a for a, b in zip(numbers_, numbers_[1:])):
            raise Invalid(f"expected {self.describe()}; the values are not strictly increasing")
        return tuple(numbers_)

    def describe(self) -> str:
        order = " strictly increasing" if self.increasing else ""
        item = (Integer(self.item.low, self.item.high) if self.integers else self.item).describe()
        size = (f"{self.min_length}" if self.min_length == self.max_length
                else f"{self.min_length} to {self.max_length}")
        return f"a list of {size}{order} items, each {item}"


@dataclass(frozen=True)
class TextList(Kind):
    """A list of strings, each ``item`` (a :class:`Text` or a :class:`Choice`), at most ``max_length`` long."""

    item: Kind = field(default_factory=Text)
    min_length: int = 0
    max_length: int = 1000
    unique: bool = False

    def parse(self, value: Any) -> tuple:
        items = _sequence(value, self)
        if not self.min_length <= len(items) <= self.max_length:
            raise Invalid(f"expected {self.describe()}; it has {len(items)} items")
        texts = []
        for position, item in enumerate(items):
            try:
                texts.append(self.item.parse(item))
            except Invalid as error:
                raise Invalid(error.expected, where=f"[{position}]", item=item) from None
        if self.unique and len(set(texts)) != len(texts):
            raise Invalid(f"expected {self.describe()}; an item repeats")
        return tuple(texts)

    def describe(self) -> str:
        unique = " distinct" if self.unique else ""
        return f"a list of {self.min_length} to {self.max_length}{unique} items, each {self.item.describe()}"


def check(name: str, value: Any, kind: Kind) -> Any:
    """``value`` checked and normalized by ``kind``; a :class:`BasinAtlasError` naming ``name`` if invalid.

    The message form is that of the parameter bundles: ``name=value is invalid: expected ...``.
    """
    try:
        return kind.parse(value)
    except Invalid as error:
        raise BasinAtlasError(f"{name}{error.where}={error.shown(value)} is invalid: {error.expected}") from None


def check_instance(name: str, value: Any, cls: type | tuple[type, ...], what: str) -> Any:
    """``value`` if it is an instance of ``cls``; else a :class:`BasinAtlasError` saying what to pass."""
    if not isinstance(value, cls):
        raise BasinAtlasError(f"{name}={short_repr(value)} is not {what} (got {type(value).__name__})")
    return value


#: Marks a default computed from other keys; the Key's ``derived`` text says how.
DERIVED = object()


@dataclass(frozen=True)
class Key:
    """One key of a TOML spec: where it lives, its kind, default, unit and meaning.

    ``section`` is the table (``"model"``, ``"cluster.slurm"``; ``""`` for the top level); ``name``
    is the key inside it, dotted for an inline table (``"x.min"`` is ``x = { min = ... }``), quoted
    for a key that holds dots (``'"model.restitution"'`` in ``[sweep]``).
    ``default`` is the value a missing key takes, :data:`DERIVED` (computed from other keys, as the
    ``derived`` text says) or ``None`` (left out means absent; the kind is then :class:`Optional`).
    ``hashed`` keys are part of the atlas's content (and its hash); the others are execution settings.
    """

    section: str
    name: str
    kind: Kind
    default: Any
    unit: str = ""
    meaning: str = ""
    hashed: bool = True
    derived: str = ""

    @property
    def label(self) -> str:
        """How messages name the key: ``[model] gravity``, ``[grid] x.min``, ``title``."""
        return f"[{self.section}] {self.name}" if self.section else self.name

    @property
    def path(self) -> tuple[str, ...]:
        """The TOML table path to the key; a quoted name (``'"model.restitution"'``) is one key."""
        name = (self.name[1:-1],) if self.name.startswith('"') else tuple(self.name.split("."))
        return (*(self.section.split(".") if self.section else ()), *name)


def _sub_tables(keys: Sequence[Key]) -> dict[tuple[str, ...], tuple[str, ...]]:
    """Every table path -> the names it may hold (keys and sub-tables), in schema order."""
    tables: dict[tuple[str, ...], dict[str, None]] = {(): {}}
    for key in keys:
        path = key.path
        for depth in range(len(path)):
            tables.setdefault(path[:depth], {})[path[depth]] = None
    return {table: tuple(names) for table, names in tables.items()}


def _table_label(path: tuple[str, ...], sections: set[str]) -> str:
    if not path:
        return "the top level"
    for cut in range(len(path), 0, -1):
        section = ".".join(path[:cut])
        if section in sections:
            rest = ".".join(path[cut:])
            return f"[{section}]" + (f" {rest}" if rest else "")
    return f"[{'.'.join(path)}]"


def read_tables(keys: Sequence[Key], data: Mapping[str, Any], source: str, *, error=BasinAtlasError,
                extra: Mapping[tuple[str, ...], Any] | None = None) -> dict[tuple[str, str], Any]:
    """Check parsed TOML ``data`` against the schema ``keys``; return ``(section, name) -> value``.

    Unknown sections and keys are refused (the message lists the valid ones there); a missing key
    takes its default (:data:`DERIVED` stays DERIVED for the caller to compute); every given value
    is parsed by its kind. ``extra`` maps a table path to a checker of tables the schema leaves
    open (the ``[sweep]`` section's keys are spec keys): ``extra[path](table) -> None`` raises itself.
    Errors are ``error(f"{source}: {message}")``.
    """
    tables = _sub_tables(keys)
    sections = {key.section for key in keys}
    open_tables = set(extra or ())

    def walk(table: Mapping[str, Any], path: tuple[str, ...]) -> None:
        if path in open_tables:
            return
        valid = tables.get(path, ())
        for name, value in table.items():
            if name not in valid:
                where = _table_label(path, sections)
                raise error(f"{source}: unknown key {name!r} in {where}; valid keys there are {list(valid)}")
            child = (*path, name)
            if child in tables:
                if not isinstance(value, Mapping):
                    label = _table_label(child, sections)
                    raise error(f"{source}: {label} = {short_repr(value)} is invalid: expected a table")
                walk(value, child)

    walk(data, ())
    values: dict[tuple[str, str], Any] = {}
    for key in keys:
        table: Any = data
        present = True
        for part in key.path[:-1]:
            table = table.get(part, {}) if isinstance(table, Mapping) else {}
        if not isinstance(table, Mapping) or key.path[-1] not in table:
            present = False
        if not present:
            values[key.section, key.name] = key.default
            continue
        value = table[key.path[-1]]
        try:
            values[key.section, key.name] = key.kind.parse(value)
        except Invalid as problem:
            shown = problem.shown(value)
            raise error(f"{source}: {key.label}{problem.where} = {shown} is invalid: {problem.expected}") from None
    for path, checker in (extra or {}).items():
        table = data
        for part in path:
            table = table.get(part, {}) if isinstance(table, Mapping) else {}
        if not isinstance(table, Mapping):
            raise error(f"{source}: {_table_label(path, sections)} = {short_repr(table)} is invalid: expected a table")
        checker(table)
    return values


def _markdown_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _default_text(key: Key) -> str:
    if key.default is DERIVED:
        return f"derived: {key.derived}" if key.derived else "derived"
    if key.default is None:
        return "(absent)"
    value = key.default
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_markdown_cell(repr(item)) for item in value) + "]"
    return repr(value)


def reference_table(keys: Sequence[Key]) -> str:
    """The Markdown reference table of ``keys``: key, type and valid range, default, unit, meaning."""
    lines = ["| key | type and valid range | default | unit | meaning |", "|---|---|---|---|---|"]
    for key in keys:
        cells = (f"`{key.label}`", key.kind.describe(), f"`{_default_text(key)}`", key.unit or "-",
                 key.meaning + ("" if key.hashed else " (execution setting, not hashed)"))
        lines.append("| " + " | ".join(_markdown_cell(cell) for cell in cells) + " |")
    return "\n".join(lines) + "\n"
