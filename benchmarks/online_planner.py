"""Decision time of the online planner for four balls, against the real-time budget of 0.1 ms per decision.

    python -m benchmarks.online_planner --store planner.zarr [--rounds 5]

A real chaos run of four balls (seeded, at the planner atlas's phases) gives the measured states
at 2,000 consecutive candidate instants.  Each round replays them through fresh planners, one
candidate per ``decide`` call as a control loop would, and times:

* ``decide`` of the default method "predicted" (each ball's state from its last observed flight
  fused with the measured state, :mod:`atlas.ball_state`; the screen on every candidate; the
  simulated score where the screen passes), with the threshold at 1.0 so that it never switches
  and every candidate is decided, one candidate per call and in batches of 64; the run's observed
  impacts (times with 1e-4 s noise) are fed before each candidate, outside the clock; the
  estimates are settled (each ball's e known, as after the P11 impacts before chaos, which leave
  an sd of about 5e-5);
* the screen alone (``OnlinePlanner.screen``), and one simulated score (``success_chances``);
* ``observe_impact`` (the restitution estimate and bookkeeping) per impact;
* ``decide`` is timed over its calls alone: the planner is built and its slices' margins loaded
  before the clock starts, as a controller does before chaos;
* the baseline in the same rounds: the thesis's RA look-up of the same four states
  (``AtlasSlice.classify_one`` per ball and orbit), what the old planner did per candidate.

Rounds interleave the measurements (forward, then backward); medians over rounds.  The machine is
shared, so absolute times are noisy; the ratio to the baseline is measured in the same rounds.
"""

import argparse
import statistics
import time

import numpy as np

from basin_atlas import atlas
from basin_atlas.atlas.online import OnlinePlanner
from basin_atlas.atlas.planner import initial_balls
from basin_atlas.atlas.truth import SegmentTruth

PATTERN = "P12A,P12B,P13,P21"


def _states(planner, candidates):
    """True states of four balls at the first ``candidates`` switching instants of the planner's chaos run,
    and the run's observed impacts ``[(time [s], ball)]`` (1e-4 s noise), in time order."""
    x0, v0, e = initial_balls(planner.design, 4, 0, restitution_noise=0.005, start_perturbation=1e-6,
                              nominal=planner.nominal)
    times, index = planner.candidates(planner.deadline)
    times, index = times[:candidates], index[:candidates]
    leave = planner.segments[-1][0]
    common = dict(gravity=planner.params.gravity, rest_interval=planner.settings.rest_interval)
    first = SegmentTruth(planner.segments[0][2], 0.0, x0, v0, e, release_at_rest=False,
                         max_impacts=int(leave / planner.design.period) + 10, **common)
    x, v = first.states(np.array([leave]))
    chaos = SegmentTruth(planner.segments[-1][2], leave, x[:, 0], v[:, 0], e, release_at_rest=True,
                         max_impacts=int(100 * (times[-1] - leave)) + 200, **common)
    rng = np.random.default_rng(2)
    impacts = []
    for truth, start, end in ((first, 0.0, leave), (chaos, leave, times[-1])):
        for b, seq in enumerate(truth.sequences):
            seen = np.sort(seq.times[(seq.times >= start) & (seq.times < end)])
            seen = np.sort(seen + 1e-4 * rng.standard_normal(seen.size))
            impacts += [(float(t), b) for t in np.unique(seen)]
    x, v = chaos.states(times)
    return times, index, x, v, e, sorted(impacts)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", required=True)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--candidates", type=int, default=2000)
    args = parser.parse_args(argv)
    opened = atlas.open(args.store)
    first = OnlinePlanner(opened, PATTERN, threshold=1.0)
    times, index, x, v, e, impacts = _states(first, args.candidates)
    impact_times = np.array([t for t, _ in impacts])
    # Per candidate: the impacts observed before it (fed outside the clock).
    fed_before = np.searchsorted(impact_times, times)
    # Settled estimates, as after the P11 impacts before chaos (sd ~5e-5): two slices around each ball's e.
    settled = {"threshold": 1.0, "known_restitution": e}
    probe = OnlinePlanner(opened, PATTERN, **settled)
    rng = np.random.default_rng(1)
    x, v = x + 1e-3 * rng.standard_normal(x.shape), v + 1e-3 * rng.standard_normal(v.shape)
    ra_slices = [opened.slice(phase=p, restitution=probe.nominal) for p in probe.config.phases]
    orbits = sorted(set(PATTERN.split(",")))

    def fresh():
        # A planner with its slices' margins stacked (a controller builds it before chaos starts).
        planner = OnlinePlanner(opened, PATTERN, **settled)
        planner.screen(times[:1], index[:1], x[:, :1], v[:, :1])  # decides nothing; loads what the screen reads
        return planner

    def feed(planner, fed, upto):
        for j in range(fed, upto):
            planner.observe_impact(impacts[j][1], impacts[j][0])
        return upto

    def decide_all():
        planner, fed, spent = fresh(), 0, 0.0
        for k in range(times.size):
            fed = feed(planner, fed, fed_before[k])
            start = time.perf_counter()
            planner.decide(times[k], index[k], x[:, k], v[:, k])
            spent += time.perf_counter() - start
        return spent

    def decide_batches():
        planner, fed, spent = fresh(), 0, 0.0
        for k in range(0, times.size, 64):
            fed = feed(planner, fed, fed_before[k])
            start = time.perf_counter()
            planner.decide(times[k:k + 64], index[k:k + 64], x[:, k:k + 64], v[:, k:k + 64])
            spent += time.perf_counter() - start
        return spent

    def screen_all():
        for k in range(times.size):
            probe.screen(times[k:k + 1], index[k:k + 1], x[:, k:k + 1], v[:, k:k + 1])

    def score_some():
        for k in range(200):
            probe.success_chances(int(index[k]), x[:, k], v[:, k])

    def observe_all():
        planner = OnlinePlanner(opened, PATTERN)
        for t, b in impacts:
            planner.observe_impact(b, t)

    def ra_all():
        for k in range(times.size):
            atlas_slice = ra_slices[index[k]]
            for b in range(4):
                for orbit in orbits:
                    atlas_slice.classify_one(float(x[b, k]), float(v[b, k]), orbit=orbit,
                                             method="waa" if orbit == "P21" else "ra")

    measurements = {"decide": decide_all, "decide, batches of 64": decide_batches, "screen": screen_all, "score": score_some, "observe": observe_all,
                    "ra baseline": ra_all}
    for function in measurements.values():  # compile, load the slices
        function()
    seconds = {name: [] for name in measurements}
    names = list(measurements)
    for r in range(args.rounds):
        for name in names if r % 2 == 0 else names[::-1]:
            start = time.perf_counter()
            inner = measurements[name]()  # a float: the function timed its own loop (planner set-up excluded)
            seconds[name].append(inner if isinstance(inner, float) else time.perf_counter() - start)
    median = {name: statistics.median(values) for name, values in seconds.items()}
    counted, fed = fresh(), 0
    for k in range(times.size):
        fed = feed(counted, fed, fed_before[k])
        counted.decide(times[k], index[k], x[:, k], v[:, k])
    passing = counted.decisions
    fused = counted.state_estimates(times[-1:], x[:, -1:], v[:, -1:])[2].sum()
    scored = int(probe.screen_passes(times, index, x, v).sum())
    per = {"decide": median["decide"] / times.size,
           "decide, batches of 64": median["decide, batches of 64"] / times.size, "screen": median["screen"] / times.size,
           "score": median["score"] / 200, "observe": median["observe"] / len(impacts),
           "ra baseline": median["ra baseline"] / times.size}
    print(f"Online planner, pattern {PATTERN}, {times.size} candidates, median of {args.rounds} interleaved rounds "
          f"(shared machine; ratios are same-run)\n")
    print("| quantity | per call [ms] | / RA baseline |\n|---|---|---|")
    for name, value in per.items():
        print(f"| {name} | {1e3 * value:.4f} | {value / per['ra baseline']:.2f} |")
    print(f"\ncandidates decided: {passing}; screened into the simulated score: {scored} "
          f"({100 * scored / times.size:.1f} %); impacts fed: {len(impacts)}; balls whose flight estimate "
          f"applied at the last candidate: {fused} of 4")


if __name__ == "__main__":
    main()
