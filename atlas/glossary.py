"""What an atlas's numbers mean, in words for a reader who has no MODEL.md: the label codes, the state frame, units.

The data card of a publication (:mod:`publication.card`) and the exported C header (:mod:`atlas.export`) quote
these, so a controller engineer and a data user read the same sentences; MODEL.md sections 4 and 5 are the
source.
"""

from __future__ import annotations

from ..kernels import labels as L

__all__ = ["LABEL_MEANINGS", "STATE_FRAME", "UNITS", "VARIABLE_MEANINGS"]

#: Label code -> what it means (MODEL.md section 4; h1 is the P11 apex height, a period is the stabilizing
#: trajectory's period xi).
LABEL_MEANINGS = {
    L.OUTSIDE: "the state is not in the set R: its free flight would rise above the height limit h_max "
               "(|v| >= sqrt(2 g (h_max - x))); not simulated",
    L.UNRESOLVED: "no periodic orbit recognised within the impact budget (max_impacts)",
    L.P11: "P11: one impact per period, apex h1 above the impact",
    L.P12A: "P12A: one impact every 2 periods, apex 4 h1; impacts in even periods after the switch",
    L.P12B: "P12B: as P12A, impacts in odd periods",
    L.P13A: "P13A: one impact every 3 periods, apex 9 h1; impacts in periods m with m mod 3 = 0",
    L.P13B: "P13B: as P13A, m mod 3 = 1",
    L.P13C: "P13C: as P13A, m mod 3 = 2",
    L.P21: "P21: two impacts per period, two apex heights",
    L.OTHER: "another periodic orbit P_l^k (l impacts every k periods)",
    L.REST: "the ball came to rest on the paddle (two impacts closer than the rest interval)",
    L.TOO_HIGH: "a flight rose above the height limit",
}

#: Where the state (x, v) is measured from.
STATE_FRAME = ("x [m] is the ball's position, measured upward from the paddle's position at the nominal P11 impact "
               "of the stabilizing trajectory (x = 0); the chaos stroke swings the paddle between -A and +A about "
               "it, so the grid starts at the chaos bottom point x = -A (-0.03 m for A = 0.03 m). v [m/s] is the "
               "ball's velocity, positive upward. Both are taken at the switching instant.")

#: Units of the state and the variables (SI; "1": a count or a code).
UNITS = {"x": "m", "v": "m/s", "label": "1 (a label code)", "steps": "1 (impacts)", "margin": "1 (grid cells)"}

#: Variable -> what its values mean.
VARIABLE_MEANINGS = {
    "label": "the orbit the ball reaches from the grid state after the switch: a label code of the table below",
    "steps": "the impact index n at which the label was decided (0 for OUTSIDE); a count of impacts",
    "margin": "per orbit, the Chebyshev distance in grid cells from the point to the nearest point outside the "
              "orbit's basin (0 outside it, 1 on its edge); margin >= k means the (2k-1) x (2k-1) block "
              "around the point lies in the basin",
}
