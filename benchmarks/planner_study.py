"""The planner against the ideal planner on the five four-orbit patterns (issue 20), with a process pool.

    python -m benchmarks.planner_study ATLAS --seeds 20 --processes 2 --out planner_study.json

Every seed of every pattern is planned twice on the same atlas and seeds: by the planner with its
defaults ("predicted", noise 1e-3, restitution spread 0.005, 300 s give-up) and by the ideal
planner (true states and restitutions, first instant whose true outcome matches).  Every success
is the re-simulation of each ball's true state with its true restitution (``plan`` verifies it).
The output holds every run's success, time to pattern, retries, each attempt's predicted success
and outcome (the calibration table) and each ball's restitution estimate and its error.

    python -m benchmarks.planner_study ATLAS --patterns all --seeds 20 --refine 100 --markdown table.md

``--refine N`` is the 125-pattern check of issue 20 ("none that the ideal reaches in >= 95 % falls
below 90 %") in rounds, since the ideal matters only where the planner falls short: the planner on
every pattern at ``--seeds``; the ideal on the patterns where the planner fell below 90 %; then
both extended to N seeds on the patterns where the planner is below 90 % and the ideal at 95 % or
more (at 20 seeds one failure is 5 points).  The verdict per pattern uses the most seeds run.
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

    pattern, seed, ideal, noise, give_up, threshold, fuse, *rest = job
    average = rest[0] if rest else True
    started = time.perf_counter()
    extra = {} if threshold is None or ideal else {"threshold": threshold}
    result = plan(_ATLAS, pattern, seed=seed, give_up=give_up, ideal=ideal, measurement_noise=noise,
                  fuse_impacts=fuse, average_measurements=average, **extra)
    return {"pattern": pattern, "seed": seed, "planner": "ideal" if ideal else "planner", "noise": noise,
            "fuse_impacts": fuse, "average_measurements": average,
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
                    "mean_retries": _mean([r.get("retries") for r in runs]),
                    "never_switched": int(sum(not r["attempts"] for r in runs if "attempts" in r))})
    return out


def _mean(values):
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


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


def _run(pool, jobs):
    rows = []
    for row in pool.imap_unordered(_one, jobs):
        rows.append(row)
        print(json.dumps({k: row[k] for k in ("pattern", "seed", "planner", "success", "time_to_pattern")}),
              flush=True)
    return rows


def _rates(rows):
    """{(pattern, planner): (success rate, seeds)} over every row."""
    return {(r["pattern"], r["planner"]): (r["success_rate"], r["seeds"]) for r in summary(rows)}


def refined(pool, patterns, seeds, refine, job, ideal_rows=()):
    """The rounds of ``--refine``: planner everywhere, ideal where it falls short, both extended where it matters.

    ``ideal_rows``: ideal runs of an earlier study on the same atlas and seeds, used instead of running
    them again (the ideal planner does not depend on the planner's settings).
    """
    rows = _run(pool, [job(p, s, False) for p in patterns for s in range(seeds)])
    short = [p for p in patterns if _rates(rows)[(p, "planner")][0] < 0.9]
    known = {(r["pattern"], r["seed"]): r for r in ideal_rows if r["planner"] == "ideal"}
    rows += [known[p, s] for p in short for s in range(seeds) if (p, s) in known]
    rows += _run(pool, [job(p, s, True) for p in short for s in range(seeds) if (p, s) not in known])
    rates = _rates(rows)
    doubtful = [p for p in short if rates[(p, "ideal")][0] >= 0.95]
    rows += _run(pool, [job(p, s, ideal) for p in doubtful for s in range(seeds, refine) for ideal in (False, True)])
    return rows


def markdown(rows, patterns):
    """The per-pattern table of a refined study and its verdict lines."""
    table = {(r["pattern"], r["planner"]): r for r in summary(rows)}
    lines = ["| pattern | planner success (seeds) | median [s] | p90 [s] | mean retries | ideal success (seeds) "
             "| ideal median [s] | ideal >= 95 % and planner < 90 % |", "|---|---|---|---|---|---|---|---|"]
    failing = []

    def cell(value, digits=1):
        return "-" if value is None else f"{value:.{digits}f}"

    for p in patterns:
        planner, ideal = table[(p, "planner")], table.get((p, "ideal"))
        bad = ideal is not None and ideal["success_rate"] >= 0.95 and planner["success_rate"] < 0.9
        failing += [p] if bad else []
        lines.append(f"| {p} | {planner['success_rate']:.0%} ({planner['seeds']}) | {cell(planner['median_s'])} | "
                     f"{cell(planner['p90_s'])} | {cell(planner['mean_retries'], 2)} | "
                     + (f"{ideal['success_rate']:.0%} ({ideal['seeds']}) | {cell(ideal['median_s'])}"
                        if ideal else "not run (planner >= 90 %) | -") + f" | {'**yes**' if bad else ''} |")
    lines += ["", f"{len(patterns)} patterns; ideal >= 95 % and planner < 90 %: {len(failing)}"
              + (f" ({'; '.join(failing)})" if failing else "")]
    return "\n".join(lines) + "\n"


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
    parser.add_argument("--no-averaging", action="store_true",
                        help="the fused state uses the instant's measurement alone, not every one of the flight")
    parser.add_argument("--threshold", default=None,
                        help="the planner's predicted-success threshold START,END (default: plan's)")
    parser.add_argument("--patterns", default=";".join(FOUR_ORBIT_PATTERNS),
                        help="patterns separated by ';', or 'all' for the 125 patterns of 1-4 balls")
    parser.add_argument("--refine", type=int, default=None, metavar="N",
                        help="rounds: the planner at --seeds, the ideal where it is below 90 %%, both to N seeds "
                             "where the ideal is >= 95 %% and the planner below 90 %% (the 125-pattern check)")
    parser.add_argument("--markdown", default=None, help="write the per-pattern table here (with --refine)")
    parser.add_argument("--reuse-ideal", default=None, metavar="JSON",
                        help="with --refine: an earlier study's JSON (or a JSON list of rows) whose ideal runs on "
                             "the same atlas and seeds are used instead of running them again")
    parser.add_argument("--out", default="planner_study.json")
    args = parser.parse_args()
    patterns = ([",".join(p) for p in all_patterns()] if args.patterns == "all" else args.patterns.split(";"))
    threshold = None if args.threshold is None else tuple(float(t) for t in args.threshold.split(","))
    kinds = ((False,) if args.no_ideal else (False, True)) if not args.no_planner else (True,)

    def job(pattern, seed, ideal):
        return (pattern, seed, ideal, args.noise, args.give_up, threshold, not args.no_fusion, not args.no_averaging)

    started = time.perf_counter()
    with multiprocessing.Pool(args.processes, initializer=_init, initargs=(args.atlas,)) as pool:
        if args.refine is not None:
            reused = []
            if args.reuse_ideal is not None:
                with open(args.reuse_ideal) as handle:
                    loaded = json.load(handle)
                reused = loaded["rows"] if isinstance(loaded, dict) else loaded
            rows = refined(pool, patterns, args.seeds, max(args.refine, args.seeds), job, reused)
        else:
            rows = _run(pool, [job(p, s, ideal) for p in patterns for s in range(args.seeds) for ideal in kinds])
    result = {"atlas": args.atlas, "seeds": args.seeds, "processes": args.processes, "noise": args.noise,
              "threshold": threshold, "fuse_impacts": not args.no_fusion,
              "average_measurements": not args.no_averaging,
              "wall_s": time.perf_counter() - started, "summary": summary(rows), "calibration": calibration(rows),
              "rows": rows}
    with open(args.out, "w") as handle:
        json.dump(result, handle, indent=1)
    if args.markdown is not None and args.refine is not None:
        with open(args.markdown, "w") as handle:
            handle.write(markdown(rows, patterns))
    for line in result["summary"] + result["calibration"]:
        print(line)


if __name__ == "__main__":
    main()
