"""Store-damage fuzz (issue 21, items 5 and 6): damage every object kind of a build store and of a
publication, and assert that verify names it.

An *object kind* is every file a store or publication holds: each array's metadata (``zarr.json``)
and chunks (tiles, margin, the orbit catalogue, certificates, coordinates), the root metadata with
its attributes and consolidated metadata, the tile-hash manifest; for a publication also its data
card, DataCite and STAC documents, the manifest and the zip. The damages are those a disk, a
transfer or a hand makes: flip a byte in the payload, truncate, delete, and for JSON documents edit
a value that carries meaning (shape, data type, fill value, the classification, spec and hash
attributes). verify must report the damage (not ``ok``) and name the object (its array or file), or
refuse the store with one ``BasinAtlasError``; never pass it.

Default suite: a few cases (hypothesis picks object and damage); ``-m slow``: every object kind (each
array's metadata and a chunk, every other file) with a damage, the damages in turn. The build files (ledger, lock) are not atlas data and are not damaged here.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from basin_atlas import publication
from basin_atlas.kernels.errors import BasinAtlasError
from basin_atlas.pipeline import verify_store

QUICK = int(os.environ.get("BASIN_ATLAS_DAMAGE_QUICK", "6"))
BUILD_FILES = ("build-ledger", "build.lock", ".partial")


def _objects(root: Path) -> list[str]:
    return sorted(path.relative_to(root).as_posix() for path in root.rglob("*")
                  if path.is_file() and not any(mark in path.name for mark in BUILD_FILES))


def _kinds(root: Path) -> list[str]:
    """One object of each kind: every array's metadata and its first chunk, and every other file."""
    kinds, seen = [], set()
    for name in _objects(root):
        parts = name.split("/")
        chunk = "/c/" in f"/{name}" and not name.endswith("zarr.json")
        key = ("/".join(parts[: parts.index("c")]), "chunk") if chunk else (name, "file")
        if key not in seen:
            seen.add(key)
            kinds.append(name)
    return kinds


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    position = len(data) // 2
    data[position] ^= 0x5A
    path.write_bytes(bytes(data))


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _edit_json(path: Path) -> None:
    """Edit a value that carries meaning: an array's shape, or the root's classification and spec hash."""
    document = json.loads(path.read_text())
    if "shape" in document:
        document["shape"] = [size + 1 for size in document["shape"]]
    elif "attributes" in document and "classification" in document["attributes"]:
        attributes = document["attributes"]
        attributes["classification"] = "certified" if attributes["classification"] == "model" else "model"
    elif "tiles" in document:
        first = sorted(document["tiles"])[0]
        document["tiles"][first] = "0" * 64
    elif isinstance(document, dict) and document:
        first = sorted(document)[0]
        document[first] = "edited"
    path.write_text(json.dumps(document))


DAMAGES = {"flip": _flip, "truncate": _truncate, "delete": Path.unlink, "edit": _edit_json}


def _applicable(name: str, damage: str) -> bool:
    return damage != "edit" or name.endswith(".json")


def _named(findings: str, name: str) -> bool:
    """Whether ``findings`` name the damaged object: its array (top folder) or its file."""
    parts = name.split("/")
    if parts[0] == "atlas.zarr" and len(parts) > 1:
        parts = parts[1:]
    if len(parts) == 1:  # a root file: named by itself or by what it holds
        return name in findings or any(word in findings for word in ("zarr.json", "attribute", "manifest", "spec",
                                                                     "metadata", "tile", "MANIFEST"))
    if parts[0] in ("label", "steps") and parts[1:2] == ["c"]:  # a tile's chunk is named by its tile id
        return ".".join(parts[2:]) in findings or name in findings
    return parts[0] in findings or name in findings


def _verify_store(store: Path) -> tuple[bool, str]:
    try:
        report = verify_store(store, threads=2)
    except BasinAtlasError as error:
        return False, str(error)
    return report.ok, "\n".join(report.findings())


def _verify_publication(folder: Path) -> tuple[bool, str]:
    try:
        report = publication.verify_publication(folder)
    except BasinAtlasError as error:
        return False, str(error)
    return report.ok, "\n".join(report.findings())


@pytest.fixture(scope="module")
def published(small_store, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("damage") / "pub"
    from basin_atlas.workflows.cli import main

    result = CliRunner().invoke(main, ["publish", str(small_store), "--out", str(out), "--zip", "--creator",
                                       "A Tester <a@example.org>", "--no-figures"])
    assert result.exit_code == 0, result.output
    return out


def _damage_store(small_store, tmp_path, name, damage) -> None:
    store = tmp_path / f"store-{damage}"
    shutil.rmtree(store, ignore_errors=True)
    shutil.copytree(small_store, store)
    DAMAGES[damage](store / name)
    ok, findings = _verify_store(store)
    assert not ok, f"verify passed a store whose {name} was damaged ({damage})"
    assert _named(findings, name), f"{damage} of {name} is not named: {findings}"


def _damage_publication(published, tmp_path, name, damage) -> None:
    folder = tmp_path / f"pub-{damage}"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(published, folder)
    DAMAGES[damage](folder / name)
    ok, findings = _verify_publication(folder)
    assert not ok, f"verify passed a publication whose {name} was damaged ({damage})"
    assert _named(findings, name), f"{damage} of {name} is not named: {findings}"


def test_intact_copies_verify(small_store, published):
    assert _verify_store(small_store)[0] and _verify_publication(published)[0]


@settings(max_examples=QUICK, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_verify_names_a_damaged_store_object(small_store, tmp_path, data):
    name = data.draw(st.sampled_from(_objects(small_store)), label="object")
    damage = data.draw(st.sampled_from([d for d in DAMAGES if _applicable(name, d)]), label="damage")
    _damage_store(small_store, tmp_path, name, damage)


@settings(max_examples=QUICK, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_verify_names_a_damaged_publication_object(published, tmp_path, data):
    name = data.draw(st.sampled_from(_objects(published)), label="object")
    damage = data.draw(st.sampled_from([d for d in DAMAGES if _applicable(name, d)]), label="damage")
    _damage_publication(published, tmp_path, name, damage)


def _rotation(kinds: list[str]) -> list[tuple[str, str]]:
    """Every object kind with one damage, the damages taken in turn, and every damage on some kind of each
    family (metadata, chunk, root file): a minute or two of verifies in all, not one per byte."""
    cases = []
    for position, name in enumerate(kinds):
        damages = [damage for damage in DAMAGES if _applicable(name, damage)]
        cases.append((name, damages[position % len(damages)]))
    return cases


@pytest.mark.slow
def test_verify_names_a_damage_of_every_store_object_kind(small_store, tmp_path):
    for name, damage in _rotation(_kinds(small_store)):
        _damage_store(small_store, tmp_path, name, damage)


@pytest.mark.slow
def test_verify_names_a_damage_of_every_publication_object_kind(published, tmp_path):
    for name, damage in _rotation(_kinds(published)):
        _damage_publication(published, tmp_path, name, damage)


def test_a_query_on_a_damaged_publication_is_one_error(published, tmp_path):
    # Issue 21: basin_atlas.open(publication).classify(...) after a flipped byte raised ArrayNotFoundError.
    import basin_atlas

    folder = tmp_path / "pub-query"
    shutil.copytree(published, folder)
    _flip(folder / "atlas.zarr" / "label" / "c" / "1" / "0" / "0" / "0" / "0" / "0" / "0" / "0")
    atlas = basin_atlas.open(folder)
    with pytest.raises(BasinAtlasError, match="damaged"):
        atlas.classify([0.5], [0.0], orbit="P11", method="nna", restitution=0.8)


MEANING_EDITS = {
    "kernels_fingerprint": lambda value: "0123456789abcdef" if value != "0123456789abcdef" else "fedcba9876543210",
    "classification": lambda value: "certified" if value == "model" else "model",
    "design_restitution": lambda value: 0.5 if value != 0.5 else 0.6,
}


@pytest.mark.parametrize("name", sorted(MEANING_EDITS))
def test_verify_names_an_edited_meaning_attribute(small_store, tmp_path, name):
    # Issue 21: a kernels_fingerprint edited to another well-formed fingerprint passed verify; finalize now
    # records the meaning attributes in tile_hashes.json, and verify compares the root's against them.
    store = tmp_path / "store"
    shutil.copytree(small_store, store)
    assert "meaning" in json.loads((store / "tile_hashes.json").read_text())
    path = store / "zarr.json"
    document = json.loads(path.read_text())
    document["attributes"][name] = MEANING_EDITS[name](document["attributes"].get(name))
    path.write_text(json.dumps(document))
    ok, findings = _verify_store(store)
    assert not ok
    assert f"root attribute {name!r}" in findings and "recorded at finalize" in findings, findings


def test_verify_against_the_source_names_an_edited_fingerprint_in_the_read_copy(small_store, published, tmp_path):
    import hashlib

    folder = tmp_path / "pub-meaning"
    shutil.copytree(published, folder)
    path = folder / "atlas.zarr" / "zarr.json"
    document = json.loads(path.read_text())
    document["attributes"]["kernels_fingerprint"] = MEANING_EDITS["kernels_fingerprint"](
        document["attributes"]["kernels_fingerprint"])
    path.write_text(json.dumps(document))
    manifest = folder / "MANIFEST.sha256"
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    manifest.write_text("".join(f"{digest}  atlas.zarr/zarr.json\n" if line.endswith("  atlas.zarr/zarr.json") else
                                f"{line}\n" for line in manifest.read_text().splitlines()))
    report = publication.verify_publication(folder, source=small_store)
    assert not report.ok
    assert any("root attribute 'kernels_fingerprint'" in line for line in report.findings()), report.findings()
