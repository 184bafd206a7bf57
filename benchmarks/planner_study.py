"""The planner against the ideal planner on the five four-orbit patterns (issue 20), with a process pool.

    python -m benchmarks.planner_study ATLAS --seeds 20 --processes 2 --out planner_study.json

Every seed of every pattern is planned twice on the same atlas and seeds: by the planner with its
defaults ("predicted", noise 1e-3, restitution spread 0.005, 300 s give-up) and by the ideal
planner (true states and restitutions, first instant whose true outcome matches).  Every success
is the re-simulation of each ball's true state with its true restitution (``plan`` verifies it).
The output holds every run's success, time to pattern, retries, each attempt's predicted success
and outcome (the calibration table) and each ball's restitution estimate and its error.
"""

import argparse
import json
import multiprocessing
import time

import numpy as np

from basin_atlas.atlas.patterns import all_patterns

FOUR_ORBIT_PATTERNS = ("P11,P12A,P12B,P13", "P11,P12A,P12B,P21", "P11,P12A,P13,P21", "P11,P12B,P13,P21",
                       "P12A,P12B,P13,P21")
_ATLAS = None


def _init(path):
    global _ATLAS
    from basin_atlas import atlas

    _ATLAS = atlas.open(path)


def _one(job):
    from basin_atlas.atlas.planner import plan

    pattern, seed, ideal, noise, give_up, threshold, fuse = job
    started = time.perf_counter()
    extra = {} if threshold is None or ideal else {"threshold": threshold}
    result = plan(_ATLAS, pattern, seed=seed, give_up=give_up, ideal=ideal, measurement_noise=noise,
                  fuse_impacts=fuse, **extra)
    return {"pattern": pattern, "seed": seed, "planner": "ideal" if ideal else "planner", "noise": noise,
            "fuse_impacts": fuse,
            "success": result.success, "time_to_pattern": result.time_to_pattern if result.success else None,
            "retries": result.retries, "decisions": result.decisions, "wall_s": time.perf_counter() - started,
            "attempts": [{"predicted_success": a.predicted_success, "success": a.success,
                          "observed_ok": a.observed is not None and list(a.observed) == list(a.predicted)}
                         for a in result.attempts],
            "estimate_errors": [b.estimated_restitution - b.restitution for b in result.balls],
            "estimate_stds": [b.restitution_std for b in result.balls]}


def summary(rows):
    """Per (pattern, planner, noise): success rate, median and 90th-percentile time to pattern, mean retries."""
    table = {}
    for row in rows:
        table.setdefault((row["pattern"], row["planner"], row["noise"]), []).append(row)
    out = []
    for (pattern, planner, noise), runs in sorted(table.items()):
        times = np.array([r["time_to_pattern"] for r in runs if r["success"]])
        out.append({"pattern": pattern, "planner": planner, "noise": noise, "seeds": len(runs),
                    "success_rate": float(np.mean([r["success"] for r in runs])),
                    "median_s": float(np.median(times)) if times.size else None,
                    "p90_s": float(np.quantile(times, 0.9)) if times.size else None,
                    "mean_retries": float(np.mean([r["retries"] for r in runs])),
                    "never_switched": int(sum(not r["attempts"] for r in runs))})
    return out


def calibration(rows, edges=(0.0, 0.25, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)):
    """Every planner switch's predicted success against its verified outcome, in bins of the prediction."""
    attempts = [(a["predicted_success"], a["success"]) for r in rows if r["planner"] == "planner"
                for a in r["attempts"] if a["predicted_success"] is not None and np.isfinite(a["predicted_success"])]
    table = []
    for low, high in zip(edges[:-1], edges[1:]):
        inside = [(p, s) for p, s in attempts if low <= p < high or (high == 1.0 and p == 1.0)]
        if inside:
            table.append({"bin": [low, high], "attempts": len(inside), "mean_predicted": float(np.mean([p for p, _ in inside])),
                          "observed": float(np.mean([s for _, s in inside]))})
    return table


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("atlas")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--noise", type=float, default=1e-3)
    parser.add_argument("--give-up", type=float, default=300.0)
    parser.add_argument("--no-ideal", action="store_true")
    parser.add_argument("--no-planner", action="store_true", help="the ideal planner only")
    parser.add_argument("--no-fusion", action="store_true",
                        help="the planner judges the measured states alone (no impact-time state estimate)")
    parser.add_argument("--threshold", default=None,
                        help="the planner's predicted-success threshold START,END (default: plan's)")
    parser.add_argument("--patterns", default=";".join(FOUR_ORBIT_PATTERNS),
                        help="patterns separated by ';', or 'all' for the 125 patterns of 1-4 balls")
    parser.add_argument("--out", default="planner_study.json")
    args = parser.parse_args()
    patterns = ([",".join(p) for p in all_patterns()] if args.patterns == "all" else args.patterns.split(";"))
    threshold = None if args.threshold is None else tuple(float(t) for t in args.threshold.split(","))
    kinds = ((False,) if args.no_ideal else (False, True)) if not args.no_planner else (True,)
    jobs = [(p, s, ideal, args.noise, args.give_up, threshold, not args.no_fusion) for p in patterns
            for s in range(args.seeds) for ideal in kinds]
    started = time.perf_counter()
    with multiprocessing.Pool(args.processes, initializer=_init, initargs=(args.atlas,)) as pool:
        rows = []
        for row in pool.imap_unordered(_one, jobs):
            rows.append(row)
            print(json.dumps({k: row[k] for k in ("pattern", "seed", "planner", "success", "time_to_pattern")}),
                  flush=True)
    result = {"atlas": args.atlas, "seeds": args.seeds, "processes": args.processes, "noise": args.noise,
              "threshold": threshold, "fuse_impacts": not args.no_fusion,
              "wall_s": time.perf_counter() - started, "summary": summary(rows), "calibration": calibration(rows),
              "rows": rows}
    with open(args.out, "w") as handle:
        json.dump(result, handle, indent=1)
    for line in result["summary"] + result["calibration"]:
        print(line)


if __name__ == "__main__":
    main()
