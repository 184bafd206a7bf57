"""The checksum manifest of a publication, ``MANIFEST.sha256``, in ``sha256sum -c`` format.

One line ``<sha256 hex>  <path>`` per file, paths relative to the publication directory. It is
the last file a publish writes, so a publication without it is an interrupted one.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import os
import re
from pathlib import Path

from .layout import MANIFEST_NAME, files_below

__all__ = ["confined", "parse_checksum_manifest", "sha256_of", "write_checksum_manifest"]

_LINE = re.compile(r"([0-9a-f]{64})  (\S.*)")


def sha256_of(handle) -> str:
    """The SHA-256 hex digest of everything ``handle`` (a binary file object) still has to read, in 1 MiB blocks."""
    hasher = hashlib.sha256()
    for block in iter(lambda: handle.read(1 << 20), b""):
        hasher.update(block)
    return hasher.hexdigest()


def _sha256_file(path: Path) -> str:
    with open(path, "rb") as handle:
        return sha256_of(handle)


def write_checksum_manifest(root: Path) -> list[str]:
    """Write ``MANIFEST.sha256`` over every other file below ``root`` (atomically, by rename); return those files."""
    files = [name for name in files_below(root) if name != MANIFEST_NAME]
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        hashes = list(pool.map(lambda name: _sha256_file(root / name), files))
    text = "".join(f"{digest}  {name}\n" for digest, name in zip(hashes, files))
    temporary = root / (MANIFEST_NAME + ".tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, root / MANIFEST_NAME)
    return files


def confined(name: str) -> bool:
    """Whether manifest path ``name`` names a file inside the publication: relative, POSIX, no ``..``,
    no empty or ``.`` part, no backslash, drive or control character."""
    parts = name.split("/")
    return (bool(name) and not name.startswith("/") and "\\" not in name and ":" not in parts[0]
            and all(part not in ("", ".", "..") for part in parts)
            and not any(ord(char) < 0x20 or ord(char) == 0x7F for char in name))


def parse_checksum_manifest(text: str) -> tuple[dict[str, str], list[str]]:
    """``(path -> sha256 hex, problems)`` of a manifest's text; each malformed line is one problem, not an error.

    A path outside the publication (absolute, with ``..``, :func:`confined`) is a problem, never
    listed: verify must not read files outside the publication on a manifest's word. A path listed
    twice is a problem too.
    """
    listed, problems = {}, []
    for number, line in enumerate(text.splitlines(), start=1):
        match = _LINE.fullmatch(line)
        if match is None:
            problems.append(f"{MANIFEST_NAME} line {number} is malformed: {line[:80]!r}")
        elif not confined(match[2]):
            problems.append(f"{MANIFEST_NAME} line {number} names {match[2][:80]!r}, a path outside the publication: "
                            "the manifest was edited")
        elif match[2] in listed:
            problems.append(f"{MANIFEST_NAME} line {number} lists {match[2][:80]!r} a second time")
        else:
            listed[match[2]] = match[1]
    return listed, problems
