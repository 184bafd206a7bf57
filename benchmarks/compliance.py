"""IOOS compliance-checker (CF 1.10 and ACDD 1.3) on a netCDF export of one atlas slice: the scores.

Run ``python -m benchmarks.compliance`` (builds a small atlas) or ``--store PATH`` (a built or
published atlas, its first slice). It prints a Markdown table of the scored and possible points per
test suite and lists every failed high-priority check. Needs the ``compliance-checker`` package
(``pip install compliance-checker``); the standard-name table is the one it ships (no network).
"""

import argparse
import json
import tempfile
import warnings
from pathlib import Path

from basin_atlas.atlas.export import export_slice
from basin_atlas.atlas.query import open_atlas

SUITES = ("cf:1.10", "acdd:1.3")


def check(path: Path, report: Path) -> dict:
    """Run the checker on ``path``: suite -> (scored, possible, failed high-priority checks)."""
    from compliance_checker.runner import CheckSuite, ComplianceChecker

    CheckSuite.load_all_available_checkers()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the offline fall-back to the packaged standard-name table
        ComplianceChecker.run_checker(str(path), list(SUITES), 0, "normal", output_filename=str(report),
                                      output_format="json")
    results = json.loads(report.read_text())
    return {suite: (results[suite]["scored_points"], results[suite]["possible_points"],
                    [f"{item['name']} {item['msgs']}" for item in results[suite]["high_priorities"]
                     if item["value"][0] != item["value"][1]]) for suite in SUITES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", help="atlas to export (default: build a small one)")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        store = arguments.store
        if store is None:
            from basin_atlas.pipeline import build, parse_spec

            store = scratch / "small.zarr"
            build(parse_spec("[grid]\nx = { n = 32 }\nv = { n = 32 }\n[tiles]\nx = 16\nv = 16\n", source="small"),
                  store, workers=1, progress=False)
        atlas = open_atlas(store)
        first = {dim: float(atlas.dataset[dim].values[0]) for dim in ("restitution", "apex_height",
                                                                       "impact_acceleration", "stroke",
                                                                       "chaos_acceleration")}
        path = export_slice(store, scratch / "slice.nc", format="netcdf",
                            phase=float(atlas.dataset.phase.values[0]), **first)
        scores = check(path, scratch / "report.json")
    print("| suite | scored | possible | failed high-priority checks |")
    print("|---|---|---|---|")
    for suite, (scored, possible, failed) in scores.items():
        print(f"| {suite} | {scored} | {possible} | {len(failed)} |")
    for suite, (_, _, failed) in scores.items():
        for item in failed:
            print(f"- {suite}: {item}")


if __name__ == "__main__":
    main()
