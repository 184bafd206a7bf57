"""The balls' state estimate from their impact times, fused with the measured state, against the truth (issue 20).

    python -m benchmarks.state_estimator --seeds 20 --chaos 60 [--noise 1e-3 1e-2] [--out estimator.json]

Each seed starts four balls in P11 (each with its own e ~ N(0.8, 0.005^2), as ``plan`` does), juggles
them for 3 s, then runs the chaos paddle for ``--chaos`` seconds.  The truth is one realization
(:class:`atlas.truth.SegmentTruth`); the robot sees each impact's time with 1e-4 s noise, and at
every switching instant (``--phases`` per chaos period, default 64) each ball's measured state (truth plus
``--noise``).  At every instant it reports, against the truth, the error of

* the measured state,
* the impact-time estimate alone (:mod:`atlas.ball_state`, with the online restitution estimate),
* the two fused (the planner's state),

as the median, 90th percentile and maximum of |x error| [m] and |v error| [m/s], the fraction of
errors inside 2 reported sds (per component) and inside the 2-D 95 % ellipse (Mahalanobis), and
the fraction of (ball, instant) pairs where the impact estimate applied.
"""

import argparse
import json
import time

import numpy as np

from basin_atlas.atlas.ball_state import BallStateEstimator, cholesky_covariance
from basin_atlas.atlas.planner import initial_balls
from basin_atlas.atlas.restitution import RestitutionEstimator
from basin_atlas.atlas.truth import SegmentTruth
from basin_atlas.kernels import ModelParameters, StabilizingDesign, chaos_paddle, chaos_trajectory

#: The 2-D chi-square 95 % quantile (Mahalanobis distance squared).
CHI2_95 = 5.991464547107979


def run(seed, noise, chaos_seconds, time_noise=1e-4, phases=16, balls=4):
    """Errors of one seeded chaos run: dict of arrays over the (ball, instant) pairs."""
    params = ModelParameters()
    design = StabilizingDesign(params)
    rng = np.random.default_rng([seed, 7])
    x0, v0, e = initial_balls(design, balls, seed, restitution_noise=0.005, start_perturbation=1e-6)
    period = design.period
    leave = np.ceil(3.0 / period - 1e-9) * period
    chaos, chaos_begin = chaos_paddle(params, leave)
    segments = [(0.0, "stabilizing", design.from_bottom(0.0)), (leave, "chaos", chaos)]
    common = dict(gravity=params.gravity, rest_interval=1e-3)
    first = SegmentTruth(segments[0][2], 0.0, x0, v0, e, release_at_rest=False, max_impacts=int(3.0 / period) + 10,
                         **common)
    x1, v1 = first.states(np.array([leave]))
    second = SegmentTruth(chaos, leave, x1[:, 0], v1[:, 0], e, release_at_rest=True,
                          max_impacts=int(100 * (chaos_begin + chaos_seconds - leave)) + 200, **common)
    impacts = []
    for truth, end in ((first, leave), (second, np.inf)):
        for b, seq in enumerate(truth.sequences):
            seen = np.sort(seq.times + time_noise * rng.standard_normal(seq.times.size))
            impacts += [(float(t), b) for t, true in zip(seen, seq.times) if true < end]
    impacts.sort()
    estimators = [RestitutionEstimator(0.8, 0.005, time_noise) for _ in range(balls)]
    states = BallStateEstimator(balls, time_noise, **common)
    chaos_period = chaos_trajectory(params.stroke, params.chaos_acceleration).period
    candidates = chaos_begin + np.arange(1, int(chaos_seconds / chaos_period) * phases) * chaos_period / phases
    true_x, true_v = second.states(candidates)
    seen_x = true_x + noise * rng.standard_normal(true_x.shape)
    seen_v = true_v + noise * rng.standard_normal(true_v.shape)
    out = {f"{q}_{name}": [] for name in ("imp", "fused", "single") for q in ("dx", "dv", "sx", "sv", "m2")}
    out |= {"dx_meas": [], "dv_meas": [], "used": []}
    last_seen = {b: -np.inf for b in range(balls)}
    k = 0
    for t, b in impacts + [(np.inf, -1)]:
        # Decide the instants before this impact with every impact observed so far.
        stop = int(np.searchsorted(candidates, t))
        if stop > k:
            cols = slice(k, stop)
            estimates = [est.estimate() for est in estimators]
            results = {}
            # "fused": every measurement of the flight so far, kept across calls as the planner's decisions
            # keep them; "single": the instant's measurement alone (the estimate before averaging).
            for name, var, how in (("imp", np.inf, {}), ("single", noise**2, {"average": False}),
                                   ("fused", noise**2, {"accumulate": True})):
                results[name] = states.fused(segments, estimates, candidates[cols], np.ascontiguousarray(seen_x[:, cols]),
                                             np.ascontiguousarray(seen_v[:, cols]), var, **how)
            used = results["imp"][2]
            out["used"].append(used.ravel())
            out["dx_meas"].append((seen_x[:, cols] - true_x[:, cols]).ravel())
            out["dv_meas"].append((seen_v[:, cols] - true_v[:, cols]).ravel())
            for name, (mean, chol, _) in results.items():
                cov = cholesky_covariance(chol)
                dx, dv = mean[..., 0] - true_x[:, cols], mean[..., 1] - true_v[:, cols]
                out[f"dx_{name}"].append(dx.ravel())
                out[f"dv_{name}"].append(dv.ravel())
                out[f"sx_{name}"].append(np.sqrt(cov[..., 0, 0]).ravel())
                out[f"sv_{name}"].append(np.sqrt(cov[..., 1, 1]).ravel())
                xv = cov[..., :2, :2]
                det = xv[..., 0, 0] * xv[..., 1, 1] - xv[..., 0, 1] ** 2
                with np.errstate(divide="ignore", invalid="ignore"):
                    m2 = (xv[..., 1, 1] * dx * dx - 2 * xv[..., 0, 1] * dx * dv + xv[..., 0, 0] * dv * dv) / det
                out[f"m2_{name}"].append(m2.ravel())
            k = stop
        if b < 0 or k >= candidates.size:
            break
        if t <= last_seen[b]:
            continue
        last_seen[b] = t
        segment = segments[1] if t >= leave else segments[0]
        xp, up, ap = segment[2].state(t)
        estimators[b].observe(t, xp, up, ap)
        states.observe(b, t, xp, up, ap)
    return {key: np.concatenate(values) for key, values in out.items()}


def summary(rows):
    """Error statistics of the measurement, the impact estimate (where it applied) and the fused state."""
    used = rows["used"]
    table = {"pairs": int(used.size), "impact_estimate_applied": float(used.mean())}
    for name, mask in (("meas", np.ones_like(used)), ("imp", used), ("single", np.ones_like(used)),
                       ("fused", np.ones_like(used)), ("fused_where_applied", used)):
        key = "fused" if name.startswith("fused") else name
        dx, dv = np.abs(rows[f"dx_{key}"][mask]), np.abs(rows[f"dv_{key}"][mask])
        entry = {"x_median_m": float(np.median(dx)), "x_p90_m": float(np.quantile(dx, 0.9)), "x_max_m": float(dx.max()),
                 "v_median_m_per_s": float(np.median(dv)), "v_p90_m_per_s": float(np.quantile(dv, 0.9)),
                 "v_max_m_per_s": float(dv.max())}
        if key != "meas":
            sx, sv = rows[f"sx_{key}"][mask], rows[f"sv_{key}"][mask]
            entry |= {"x_sd_median_m": float(np.median(sx)), "v_sd_median_m_per_s": float(np.median(sv)),
                      "x_inside_2sd": float(np.mean(dx <= 2 * sx)), "v_inside_2sd": float(np.mean(dv <= 2 * sv)),
                      "inside_95_ellipse": float(np.mean(rows[f"m2_{key}"][mask] <= CHI2_95))}
        table[name] = entry
    return table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--chaos", type=float, default=60.0, help="chaos seconds per seed")
    parser.add_argument("--noise", type=float, nargs="+", default=[1e-3, 1e-2])
    parser.add_argument("--phases", type=int, default=64, help="switching instants per chaos period")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    report = {}
    for noise in args.noise:
        started = time.perf_counter()
        runs = [run(seed, noise, args.chaos, phases=args.phases) for seed in range(args.seeds)]
        rows = {key: np.concatenate([r[key] for r in runs]) for key in runs[0]}
        report[f"{noise:g}"] = summary(rows) | {"wall_s": time.perf_counter() - started}
    print(f"State estimate against the truth: {args.seeds} seeds x {args.chaos:g} s of chaos, 4 balls, "
          f"{args.phases} instants per chaos period, impact-time noise 1e-4 s\n")
    print("| noise | state | applied | median abs x err [m] | p90 | max | median abs v err [m/s] | p90 | max "
          "| x in 2 sd | v in 2 sd | in 95 % ellipse |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    for noise, table in report.items():
        for name, label in (("meas", "measured"), ("imp", "impact times alone"),
                            ("single", "fused with the instant's measurement alone"), ("fused", "fused"),
                            ("fused_where_applied", "fused, where the impacts applied")):
            e = table[name]
            applied = f"{table['impact_estimate_applied']:.3f}" if name != "meas" else "-"
            extra = (f"{e['x_inside_2sd']:.3f} | {e['v_inside_2sd']:.3f} | {e['inside_95_ellipse']:.3f}"
                     if "x_inside_2sd" in e else "- | - | -")
            print(f"| {noise} | {label} | {applied} | {e['x_median_m']:.2e} | {e['x_p90_m']:.2e} | {e['x_max_m']:.2e} | "
                  f"{e['v_median_m_per_s']:.2e} | {e['v_p90_m_per_s']:.2e} | {e['v_max_m_per_s']:.2e} | {extra} |")
    if args.out:
        with open(args.out, "w") as handle:
            json.dump(report, handle, indent=1)


if __name__ == "__main__":
    main()
