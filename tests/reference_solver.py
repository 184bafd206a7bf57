"""A slow, obviously-correct next-impact solver: sample every piece, bracket the first sign change, bisect.

It shares no code with the kernels: the paddle is integrated here from the durations and
accelerations, and the gap is evaluated point by point.
"""


import numpy as np

G = 9.81
#: With ``contact``, sample points this close after t0 [s] are not trusted as roots (round-off).
CONTACT_BLIND_TIME = 1e-9


def paddle_pieces(traj, until):
    """Yield (start, end, x_start, v_start, acceleration) of every piece up to time ``until``, integrating here."""
    t, x, v = traj.start_time, traj.start_position, traj.start_velocity
    durations = list(traj.durations)
    accelerations = list(traj.accelerations)
    order = list(range(len(durations)))
    cycle = order[traj.n_prefix :] if traj.periodic else []
    index = 0
    while t < until:
        if index < len(order):
            i = order[index]
        elif cycle:
            i = cycle[(index - len(order)) % len(cycle)]
        else:
            return
        d, a = durations[i], accelerations[i]
        yield t, t + d, x, v, a
        x, v, t = x + v * d + 0.5 * a * d * d, v + a * d, t + d
        index += 1


def next_impact(traj, t0, x0, v0, *, contact, gravity=G, horizon=30.0):
    """First time after ``t0`` at which the ball (free flight from t0, x0, v0) meets the paddle, or None.

    With ``contact`` the ball sits on the paddle at t0 and the root at t0 itself is not counted.
    """
    for start, end, xs, vs, a in paddle_pieces(traj, t0 + horizon):
        if end <= t0:
            continue
        s = max(start, t0)
        if contact and start <= t0 < end:
            # Re-anchor the ball on this file's own paddle, so that the gap at t0 is exactly 0 here too.
            rel0 = t0 - start
            x0 = xs + vs * rel0 + 0.5 * a * rel0 * rel0

        def gap(t):
            fly = t - t0
            rel = t - start
            return (x0 + v0 * fly - 0.5 * gravity * fly * fly) - (xs + vs * rel + 0.5 * a * rel * rel)

        # A departing ball is on the paddle at t0; a piece boundary within round-off of t0 is not a new contact.
        if not (contact and s - t0 < 1e-9) and gap(s) <= 0.0:
            return s
        # Samples: dense near the start (a departing ball may come back soon), uniform, and the gap's vertex.
        u = np.concatenate([np.geomspace(1e-12, 1e-2, 11), np.linspace(0.0, 1.0, 97)[1:]])
        points = list(s + (end - s) * u)
        relative_velocity = (v0 - gravity * (s - t0)) - (vs + a * (s - start))
        curvature = gravity + a
        if curvature != 0.0:
            vertex = s + relative_velocity / curvature
            if s < vertex < end:
                points.append(vertex)
        points.sort()
        previous = s
        for q in points:
            if contact and q - t0 < CONTACT_BLIND_TIME:
                # Within round-off of the departure: a ball leaving at w m/s is w * 1e-12 m above the
                # paddle 1e-12 s later, below the ulp of positions ~2 m up (4e-16 m), so the sampled gap
                # can read <= 0 there. A real return takes 2 w / (g + a) >= 1e-9 s for every departure
                # the tests compare (w >= 1e-4 m/s; slower ones are checked against the factored root).
                previous = q
                continue
            if gap(q) <= 0.0:
                lo, hi = previous, q
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    if mid <= lo or mid >= hi:
                        break
                    if gap(mid) <= 0.0:
                        hi = mid
                    else:
                        lo = mid
                return hi
            previous = q
    return None
