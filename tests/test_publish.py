"""Publication: the read copy, its metadata and card, verify of a publication, reading it from anywhere, export."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
import zarr
from click.testing import CliRunner

from basin_atlas import BasinAtlasError, publication
from basin_atlas.atlas.schema import DATA_LICENSE, DIMS
from basin_atlas.pipeline.verify import verify_store
from basin_atlas.publication import publisher
from basin_atlas.workflows.cli import main

from conftest import read_arrays
from servers import s3_server, static_http_server

CREATOR = "Ada Lovelace <0000-0002-1825-0097>"
EXPECTED_TOP = {"atlas.zarr", "atlas.zarr.zip", "README.md", "MANIFEST.sha256", "datacite.json", "stac", "figures"}


@pytest.fixture(scope="module")
def published(small_store, tmp_path_factory):
    """The small atlas published once with --zip and figures; tests must copy it before changing it."""
    out = tmp_path_factory.mktemp("published") / "pub"
    report = publication.publish(small_store, out, zip_copy=True, creators=[CREATOR, "Bob Example <bob@example.org>"],
                                 version="1.2.0", license="CC-BY-4.0")
    assert report.tiles == 8
    return out


def _copy(published, tmp_path):
    target = tmp_path / "pub"
    shutil.copytree(published, target)
    return target


def test_publication_holds_exactly_the_named_files(published, small_store):
    assert {path.name for path in published.iterdir()} == EXPECTED_TOP
    assert [p.name for p in (published / "stac").iterdir()] == ["collection.json"]
    names = {p.name for p in (published / "atlas.zarr").rglob("*")}
    assert not names & {"build-ledger.jsonl", "build.lock", "build.lock.owner"}
    assert not [n for n in names if n.endswith((".partial", ".tmp"))]
    assert not [p for p in published.parent.iterdir() if p.name.startswith(".")], "staging left behind"


def test_read_copy_is_sharded_per_slice_checksummed_consolidated_and_identical(published, small_store):
    root = published / "atlas.zarr"
    for name in ("label", "steps", "margin"):
        metadata = json.loads((root / name / "zarr.json").read_text())
        shard_shape = metadata["chunk_grid"]["configuration"]["chunk_shape"]
        assert shard_shape[-2:] == [32, 32] and set(shard_shape[:-2]) == {1}, name
        (sharding,) = metadata["codecs"]
        assert sharding["name"] == "sharding_indexed"
        assert "crc32c" in [codec["name"] for codec in sharding["configuration"]["codecs"]]
        assert "crc32c" in [codec["name"] for codec in sharding["configuration"]["index_codecs"]]
    # one shard file per variable and slice: 2 slices of label and steps, 7 orbits x 2 slices of margin
    assert len(list((root / "label" / "c").rglob("*"))) - len([p for p in (root / "label" / "c").rglob("*") if p.is_dir()]) == 2
    assert "consolidated_metadata" in json.loads((root / "zarr.json").read_text())
    copy, original = read_arrays(root), read_arrays(small_store)
    assert copy.keys() == original.keys() == {"label", "steps", "margin"}
    for name in copy:
        np.testing.assert_array_equal(copy[name], original[name])
        assert copy[name].dtype == original[name].dtype
    # every value of the zip is the same too
    zipped = zarr.open_group(zarr.storage.ZipStore(published / "atlas.zarr.zip", mode="r"), mode="r")
    np.testing.assert_array_equal(zipped["label"][...], original["label"])


def test_copy_metadata_coordinates_history_and_licence(published, small_store):
    dataset = xr.open_zarr(published / "atlas.zarr")
    for dim in (*DIMS, "orbit"):
        assert "_FillValue" not in dataset[dim].attrs and "_FillValue" not in dataset[dim].encoding, dim
    assert dataset.orbit.dtype == np.int8
    assert dataset.orbit.attrs["flag_meanings"].split() == ["P11", "P12A", "P12B", "P13A", "P13B", "P13C", "P21"]
    assert json.loads((published / "atlas.zarr" / "orbit" / "zarr.json").read_text())["data_type"] == "int8"
    for name in ("label", "steps", "margin"):
        assert dataset[name].attrs["valid_min"] <= dataset[name].attrs["valid_max"]
    history = dataset.attrs["history"].splitlines()
    assert "created" in history[0] and "finalized" in history[-2] and "published as version 1.2.0" in history[-1]
    assert dataset.attrs["license"] == "CC-BY-4.0" and dataset.attrs["code_license"] == "MIT"
    assert dataset.attrs["creator_name"] == "Ada Lovelace, Bob Example"
    for key in ("id", "naming_authority", "keywords", "publisher_name", "date_modified", "creator_url"):
        assert dataset.attrs[key], key
    source = xr.open_zarr(small_store)
    assert "published" not in source.attrs["history"], "the store was changed"


def test_manifest_checks_with_sha256sum(published):
    lines = (published / "MANIFEST.sha256").read_text().splitlines()
    files = sorted(str(p.relative_to(published)) for p in published.rglob("*") if p.is_file())
    assert sorted(line.split("  ", 1)[1] for line in lines) == [f for f in files if f != "MANIFEST.sha256"]
    if shutil.which("sha256sum"):
        result = subprocess.run(["sha256sum", "-c", "--quiet", "MANIFEST.sha256"], cwd=published, capture_output=True)
        assert result.returncode == 0, result.stdout


def test_datacite_and_stac_are_valid_offline(published):
    record = json.loads((published / "datacite.json").read_text())
    publication.validate_datacite(record)
    from datacite import schema45

    assert schema45.validate(record)  # the datacite package's own validator
    assert record["version"] == "1.2.0" and record["rightsList"][0]["rightsIdentifier"] == "CC-BY-4.0"
    assert record["creators"][0]["nameIdentifiers"][0]["nameIdentifier"] == "https://orcid.org/0000-0002-1825-0097"
    broken = {**record, "creators": []}
    with pytest.raises(ValueError, match="DataCite"):
        publication.validate_datacite(broken)
    collection = json.loads((published / "stac" / "collection.json").read_text())
    publication.validate_stac(collection)
    assert set(collection["cube:dimensions"]) == {*DIMS, "orbit"}
    assert set(collection["cube:variables"]) >= {"label", "steps", "margin"}
    assert collection["assets"]["zarr"]["href"] == "../atlas.zarr"
    assert (published / "stac" / collection["assets"]["zarr"]["href"] / "zarr.json").exists()
    with pytest.raises(ValueError, match="not valid"):
        publication.validate_stac({**collection, "cube:dimensions": {"x": {"type": "spatial"}}})


def test_card_has_its_sections_figures_and_runnable_lines(published):
    card = (published / "README.md").read_text()
    for heading in ("## What it is", "## How it was computed", "## How it was validated", "## Label fractions per slice",
                    "## Basins", "## Open it", "## How to cite"):
        assert heading in card, heading
    figures = [line.split("](")[1].rstrip(")") for line in card.splitlines() if line.startswith("![")]
    assert len(figures) == 2 and all((published / f).read_bytes()[:4] == b"\x89PNG" for f in figures)
    assert "restitution=0.75" in card and "restitution=0.8" in card
    code = card.split("```python\n", 1)[1].split("```", 1)[0]
    assert len(code.strip().splitlines()) == 3
    namespace = {}
    cwd = os.getcwd()
    try:
        os.chdir(published)
        exec(code, namespace)  # the card's three lines open the copy
    finally:
        os.chdir(cwd)
    assert namespace["basin"].shape == (32, 32)
    # the fractions in the table are those of the store
    fractions = [line for line in card.splitlines() if line.startswith("| restitution=0.8 |")]  # named by its values
    assert len(fractions) == 1 and abs(sum(float(x) for x in fractions[0].split("|")[2:-1]) - 1) < 1e-3


def test_verify_accepts_a_publication_and_names_tampered_deleted_extra_and_edited_files(published, tmp_path):
    assert publication.verify_publication(published).ok
    with pytest.raises(BasinAtlasError, match="is a publication directory.*verify_publication"):
        verify_store(published)  # the pipeline's verify checks build stores only
    result = CliRunner().invoke(main, ["verify", str(published)])
    assert result.exit_code == 0 and result.output.startswith("OK")
    pub = _copy(published, tmp_path)
    shard = pub / "atlas.zarr" / "label" / "c" / "1" / "0" / "0" / "0" / "0" / "0" / "0" / "0"
    data = bytearray(shard.read_bytes())
    data[10] ^= 0xFF
    shard.write_bytes(bytes(data))
    (pub / "atlas.zarr" / "v" / "c" / "0").unlink()
    with open(pub / "README.md", "a") as card:
        card.write("edited\n")
    (pub / "notes.txt").write_text("extra")
    report = publication.verify_publication(pub)
    assert not report.ok
    assert report.missing == ("file atlas.zarr/v/c/0",)
    assert set(report.altered) >= {"file README.md", "file atlas.zarr/label/c/1/0/0/0/0/0/0/0"}
    assert any(key.startswith("tile 1.0.0.0.0.0.") for key in report.altered), report.altered  # crc32c names the tiles
    assert report.extra == ("file notes.txt",)
    result = CliRunner().invoke(main, ["verify", str(pub)])
    assert result.exit_code == 1
    for text in ("MISSING file atlas.zarr/v/c/0", "ALTERED file README.md", "EXTRA file notes.txt", "FAILED"):
        assert text in result.output


def test_a_consistently_rewritten_manifest_does_not_hide_changed_values(published, tmp_path):
    pub = _copy(published, tmp_path)
    group = zarr.open_group(pub / "atlas.zarr", mode="r+", use_consolidated=False)
    label = group["label"]
    block = label[1, 0, 0, 0, 0, 0]
    block[3, 4] = 2 if block[3, 4] != 2 else 3
    label[1, 0, 0, 0, 0, 0] = block
    publication.write_checksum_manifest(pub)
    report = publication.verify_publication(pub)
    # The tile's digest, and (with --zip) the zip member that no longer copies the edited shard.
    assert set(report.altered) - {"file atlas.zarr.zip"} == {"tile 1.0.0.0.0.0.0.0"}, report.altered


def test_bad_input_and_faults_are_refused(small_store, tmp_path, monkeypatch):
    def run(*arguments):
        return CliRunner().invoke(main, ["publish", str(small_store), *arguments])

    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "keep.txt").write_text("mine")
    result = run("--out", str(occupied), "--creator", CREATOR, "--no-figures")
    assert result.exit_code == 1 and "is not empty" in result.output and "--overwrite" in result.output
    assert (occupied / "keep.txt").read_text() == "mine"
    for bad, message in ((["--license", "GPL-3.0"], "not a known open data licence"),
                         (["--license", "MIT"], "not a known open data licence"),
                         (["--creator", "Ada Lovelace"], "is malformed"),
                         (["--creator", "Ada <0000-0002-1825-0098>"], "check digit"),
                         (["--creator", "Ada <not an id>"], "neither an ORCID"),
                         (["--version", "1 0"], "not a version label")):
        arguments = ["--out", str(tmp_path / "new"), *bad]
        if "--creator" not in bad:
            arguments += ["--creator", CREATOR]
        result = run(*arguments)
        assert result.exit_code == 1 and message in result.output, (bad, result.output)
    assert not (tmp_path / "new").exists()
    # --overwrite replaces what the directory held
    result = run("--out", str(occupied), "--creator", CREATOR, "--no-figures", "--overwrite")
    assert result.exit_code == 0, result.output
    assert not (occupied / "keep.txt").exists() and publication.verify_publication(occupied).ok
    # an incomplete store is refused
    broken = tmp_path / "broken.zarr"
    shutil.copytree(small_store, broken)
    shutil.rmtree(broken / "label" / "c" / "0")
    result = CliRunner().invoke(main, ["publish", str(broken), "--out", str(tmp_path / "x"), "--creator", CREATOR])
    assert result.exit_code == 1 and "incomplete" in result.output
    assert not (tmp_path / "x").exists()
    # an interrupted publish (here: killed while writing the manifest) leaves no publication
    def interrupted(root):
        (root / "MANIFEST.sha256.tmp").write_text("partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(publisher, "write_checksum_manifest", interrupted)
    with pytest.raises(KeyboardInterrupt):
        publication.publish(small_store, tmp_path / "cut", creators=[CREATOR], figures=False)
    assert not (tmp_path / "cut").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".cut")]


@pytest.mark.slow
def test_a_publish_killed_midway_leaves_nothing_that_verifies(small_store, tmp_path):
    import signal
    import time

    out = tmp_path / "pub"
    process = subprocess.Popen([sys.executable, "-c", "from basin_atlas.workflows.cli import main; main()", "publish",
                                str(small_store), "--out", str(out), "--creator", CREATOR, "--zip"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    staged = []
    while time.monotonic() < deadline and process.poll() is None and not staged:
        staged = [p for p in tmp_path.glob(".pub.*.publishing") if (p / "atlas.zarr" / "zarr.json").exists()]
        time.sleep(0.002)
    assert process.poll() is None and staged, "publish ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not out.exists()
    assert not publication.verify_publication(staged[0]).ok
    # the next publish into the same --out is not disturbed by the leftover staging directory
    publication.publish(small_store, out, creators=[CREATOR], figures=False)
    assert publication.verify_publication(out).ok


def test_a_staged_publication_without_its_manifest_does_not_verify(published, tmp_path):
    pub = _copy(published, tmp_path)
    (pub / "MANIFEST.sha256").unlink()
    report = publication.verify_publication(pub)
    assert not report.ok and "MANIFEST.sha256 is missing" in report.problems[0]
    result = CliRunner().invoke(main, ["verify", str(pub)])
    assert result.exit_code == 1 and "PROBLEM MANIFEST.sha256 is missing" in result.output


def _slice_answer(atlas):
    states = np.random.default_rng(1).uniform([-0.03, -6.0], [2.0, 6.0], size=(500, 2))
    member, unknown = atlas.slice(restitution=0.8).classify(states[:, 0], states[:, 1], orbit="P11", method="margin")
    return member, unknown


def test_open_from_directory_and_zip(published, small_store):
    import basin_atlas

    expected = _slice_answer(basin_atlas.open(small_store))
    for location in (published, published / "atlas.zarr", published / "atlas.zarr.zip"):
        got = _slice_answer(basin_atlas.open(location))
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])
    reference = xr.open_zarr(small_store).label.values
    for target in (str(published / "atlas.zarr"), zarr.storage.ZipStore(published / "atlas.zarr.zip", mode="r"),
                   f"zip::{published / 'atlas.zarr.zip'}"):
        np.testing.assert_array_equal(xr.open_zarr(target).label.values, reference)


def test_open_over_http_with_range_requests_one_object_per_slice(published, small_store):
    import basin_atlas

    expected = _slice_answer(basin_atlas.open(small_store))
    with static_http_server(published.parent) as (url, requests):
        atlas = basin_atlas.open(f"{url}/{published.name}/atlas.zarr")
        requests.clear()
        got = _slice_answer(atlas)
        # one label shard and one margin shard, whatever the number of tiles in the slice (4 here)
        assert requests.total() == 2, requests.counts
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])
        dataset = xr.open_zarr(f"{url}/{published.name}/atlas.zarr")
        np.testing.assert_array_equal(dataset.label.values, xr.open_zarr(small_store).label.values)
        # a range request is answered partially (the server supports Range)
        import fsspec

        with fsspec.open(f"{url}/{published.name}/MANIFEST.sha256", "rb") as handle:
            handle.seek(10)
            assert handle.read(5) == (published / "MANIFEST.sha256").read_bytes()[10:15]
        assert requests.ranged >= 1
        # verify over HTTP: no listing there, so the manifest's files and every tile are checked
        report = publication.verify_publication(f"{url}/{published.name}")
        assert report.ok and report.files_total > 60 and report.tiles_total == 8
    # the build store over HTTP costs one object per tile
    with static_http_server(small_store.parent) as (url, requests):
        build_atlas = basin_atlas.open(f"{url}/{small_store.name}")
        requests.clear()
        _slice_answer(build_atlas)
        assert requests.total() == 5, requests.counts  # 4 label tiles + 1 margin chunk


@pytest.mark.slow
def test_publish_to_s3_then_open_and_verify(small_store, monkeypatch):
    pytest.importorskip("moto")
    pytest.importorskip("s3fs")
    import basin_atlas

    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")
    monkeypatch.setenv("AWS_DEFAULT_REGION", "us-east-1")
    expected = _slice_answer(basin_atlas.open(small_store))
    with s3_server() as (endpoint, requests):
        monkeypatch.setenv("AWS_ENDPOINT_URL", endpoint)
        import s3fs

        s3fs.S3FileSystem.clear_instance_cache()
        s3fs.S3FileSystem().mkdir("atlases")
        result = CliRunner().invoke(main, ["publish", str(small_store), "--out", "s3://atlases/small", "--creator",
                                           CREATOR, "--no-figures", "--zip"])
        assert result.exit_code == 0, result.output
        assert publication.verify_publication("s3://atlases/small").ok
        result = CliRunner().invoke(main, ["publish", str(small_store), "--out", "s3://atlases/small", "--creator",
                                           CREATOR, "--no-figures"])
        assert result.exit_code == 1 and "is not empty" in result.output
        atlas = basin_atlas.open("s3://atlases/small/atlas.zarr")
        requests.clear()
        got = _slice_answer(atlas)
        objects = {path for _, path in requests.counts}
        assert len(objects) == 2, requests.counts  # the label and the margin shard of the slice
        np.testing.assert_array_equal(got[0], expected[0])
        dataset = xr.open_zarr("s3://atlases/small/atlas.zarr")
        np.testing.assert_array_equal(dataset.label.values, xr.open_zarr(small_store).label.values)
        s3fs.S3FileSystem.clear_instance_cache()


def test_publish_library_errors_name_the_argument():
    with pytest.raises(ValueError, match="--license 'Apache-2.0'"):
        publication.check_license("Apache-2.0")
    assert publication.check_license("cc0-1.0") == "CC0-1.0"
    assert publication.parse_creator("Josiah Carberry <https://orcid.org/0000-0002-1825-0097>").orcid == \
        "0000-0002-1825-0097"
    assert publication.parse_creator("  A. B.  <a.b@example.org> ").email == "a.b@example.org"
    assert DATA_LICENSE in publication.DATA_LICENSES  # the default licence of every built atlas is a known one


if sys.platform == "win32":  # pragma: no cover
    pytestmark = pytest.mark.skip("POSIX rename semantics")
