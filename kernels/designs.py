"""Constructors of the model's trajectories (MODEL.md sections 2.1-2.3).

* :func:`stabilizing_design` - the three-piece reference stabilizing trajectory.
* :func:`chaos_trajectory` - the two-piece chaos stroke (2.14-2.17).
* :func:`transfer_trajectory` - the time-optimal double-integrator transfer (2.3).
* :func:`switched_paddle` - chaos phase -> transfer -> stabilizing, what an atlas point is simulated on.
* :func:`chaos_paddle` - stabilizing bottom -> transfer -> chaos from its bottom, for the planner.
"""

import math

from .arguments import check_instance
from .errors import BasinAtlasError
from .params import ModelParameters, check_finite, check_range
from .trajectory import Trajectory

#: Phase of the chaos bottom point (x = -A, v = 0), where the thesis switches.
CHAOS_BOTTOM_PHASE = 0.75


class StabilizingDesign:
    """The reference stabilizing trajectory of MODEL.md section 2.1 and its derived quantities.

    Attributes:
        period: xi = 2 sqrt(2 h1 / g) [s].
        nominal_impact_velocity: v1 = g T (1 - e) / (1 + e) [m/s], paddle velocity at the P11 impact, with
            e = ``params.stabilizing_restitution`` (the design's restitution).
        trajectory: periodic :class:`Trajectory` in the phase-0 frame (nominal P11 impact at t = 0, x = 0),
            starting with the impact piece at t = -p.
        impact_piece_start: -p [s], the start of the impact piece.
        top_time: q [s], the top of the stroke.
        fall_velocity: u [m/s].
        motor_acceleration: a_m [m/s^2].
        bottom_time: the bottom of the stroke (v = 0) [s].
        bottom_position: the paddle position there [m].
        top_position: x(q) [m].
    """

    def __init__(self, params: ModelParameters, acceleration_limit=None):
        check_instance("params", params, ModelParameters, "a kernels.ModelParameters")
        if acceleration_limit is not None:
            acceleration_limit = check_range("acceleration_limit", acceleration_limit, 0.0)
        g, e = params.gravity, params.stabilizing_restitution  # the design's e, not the ball's (MODEL.md 2.1)
        h1, a_p, c = params.apex_height, params.impact_acceleration, params.start_velocity_factor
        self.params = params
        half_period = math.sqrt(2.0 * h1 / g)
        self.period = xi = 2.0 * half_period
        self.nominal_impact_velocity = v1 = g * half_period * (1.0 - e) / (1.0 + e)
        p = (c * v1 - v1) / (-a_p)
        q = v1 / (-a_p)
        x_start = -v1 * p + 0.5 * a_p * p * p
        x_top = v1 * q + 0.5 * a_p * q * q
        remaining = xi - p - q
        if remaining <= 0:
            raise BasinAtlasError(
                f"impact_acceleration={a_p!r} with start_velocity_factor={c!r}: the impact piece "
                f"({p + q!r} s) does not fit in the period {xi!r} s; use a larger |impact_acceleration| "
                "or a smaller start_velocity_factor"
            )
        drop = x_start - x_top
        # 2u^2 + (4 drop / D) u + (2 drop c v1 / D - c^2 v1^2) = 0, positive root.
        b = 4.0 * drop / remaining
        cc = 2.0 * drop * c * v1 / remaining - c * c * v1 * v1
        disc = b * b - 8.0 * cc
        u = (-b + math.sqrt(disc)) / 4.0 if disc >= 0 else float("nan")
        if not u > 0:
            raise BasinAtlasError(
                f"no stabilizing design closes for apex_height={h1!r}, impact_acceleration={a_p!r}, "
                f"start_velocity_factor={c!r}: the fall velocity u has no positive root"
            )
        a_m = (c * v1 + 2.0 * u) / remaining
        self.impact_piece_start, self.top_time = -p, q
        self.top_position = x_top
        self.fall_velocity, self.motor_acceleration = u, a_m
        self.trajectory = Trajectory(
            [p + q, u / a_m, (c * v1 + u) / a_m],
            [a_p, -a_m, a_m],
            x_start,
            c * v1,
            -p,
            acceleration_limit=acceleration_limit,
            name="stabilizing trajectory (acceleration_limit)" if acceleration_limit is not None
            else "stabilizing trajectory",
        )
        self.bottom_time = q + 2.0 * u / a_m
        self.bottom_position = self.trajectory.state(self.bottom_time)[0]

    def from_bottom(self, start_time):
        """The stabilizing trajectory starting at its bottom, at time ``start_time`` [s]."""
        return self.trajectory.starting_at(self.bottom_time).shifted(start_time - self.bottom_time)

    def __repr__(self):
        return f"StabilizingDesign(period={self.period!r}, {self.params!r})"


def stabilizing_design(params=None, *, acceleration_limit=None, **parameters):
    """The reference stabilizing design for ``params`` (or keyword parameters of :class:`ModelParameters`).

    Args:
        params: :class:`ModelParameters` (default: built from ``parameters``).
        acceleration_limit: if given, the motor's bound [m/s^2]: a design whose pieces exceed it is refused.
        parameters: :class:`ModelParameters` fields, when ``params`` is not given.

    Raises:
        BasinAtlasError: parameters for which the design does not close or exceeds the limit.

    >>> round(stabilizing_design().period, 12)
    0.285568624585
    """
    params = params if params is not None else ModelParameters(**parameters)
    return StabilizingDesign(params, acceleration_limit)


def chaos_trajectory(stroke=0.03, acceleration=2 * 9.81, *, start_time=0.0):
    """The chaos stroke: -a_c then +a_c for T_c/2 each, from x = 0 moving up at v0 = sqrt(2 A a_c).

    Args:
        stroke: A [m], > 0; the paddle oscillates between +A (phase 0.25) and -A (phase 0.75).
        acceleration: a_c [m/s^2], > 0.
        start_time: when the stroke starts at x = 0 moving up (phase 0) [s].
    """
    stroke = check_range("stroke", stroke, 0.0)
    acceleration = check_range("chaos acceleration", acceleration, 0.0)
    period = math.sqrt(32.0 * stroke / acceleration)
    v0 = math.sqrt(2.0 * stroke * acceleration)
    if not (math.isfinite(period) and math.isfinite(v0) and period > 0 and math.isfinite(period * period * acceleration)):
        raise BasinAtlasError(f"stroke={stroke!r} with acceleration={acceleration!r}: the chaos period {period!r} s "
                              "or its velocity is not a finite positive float; give values of physical size")
    try:
        return Trajectory(
            [period / 2, period / 2], [-acceleration, acceleration], 0.0, v0, start_time, name="chaos trajectory"
        )
    except BasinAtlasError as error:  # e.g. a stroke so large that the cycle cannot close to 1e-9 m in floats
        raise BasinAtlasError(f"stroke={stroke!r} with acceleration={acceleration!r} and start_time={start_time!r}: "
                              f"{error}; give values of physical size") from None


def transfer_trajectory(position, velocity, target_position, acceleration, *, start_time=0.0):
    """Time-optimal |a| <= a_t transfer from (position, velocity) to (target_position, 0), MODEL.md 2.3.

    Args:
        position, velocity: the paddle's state at the start [m], [m/s].
        target_position: where the paddle comes to rest [m].
        acceleration: a_t [m/s^2], > 0, the transfer's acceleration bound.
        start_time: [s].

    Returns a one-shot :class:`Trajectory` of one or two pieces, or ``None`` when the start
    already is the target (no motion needed).
    """
    a_t = check_range("transition acceleration", acceleration, 0.0)
    position, velocity = check_finite("position", position), check_finite("velocity", velocity)
    target_position = check_finite("target_position", target_position)
    start_time = check_finite("start_time", start_time)
    # The pieces' durations must stay finite floats: |e0| a_t and v^2 far below the float range.
    for name, value in (("position", position), ("velocity", velocity), ("target_position", target_position)):
        if abs(value) > 1e100:
            raise BasinAtlasError(f"{name}={value!r} is invalid: expected |{name}| <= 1e100 (the transfer's "
                                  "durations would not be finite)")
    e0 = position - target_position
    stop_offset = e0 + velocity * abs(velocity) / (2.0 * a_t)
    if stop_offset > 0:
        r = math.sqrt(max(0.0, velocity * velocity / 2.0 + a_t * e0))
        durations, accelerations = [(velocity + r) / a_t, r / a_t], [-a_t, a_t]
    else:
        r = math.sqrt(max(0.0, velocity * velocity / 2.0 - a_t * e0))
        durations, accelerations = [(-velocity + r) / a_t, r / a_t], [a_t, -a_t]
    keep = [i for i in range(2) if durations[i] > 0]
    if not keep:
        return None
    try:
        return Trajectory(
            [durations[i] for i in keep],
            [accelerations[i] for i in keep],
            position,
            velocity,
            start_time,
            periodic=False,
            name="transfer",
        )
    except BasinAtlasError as error:  # e.g. durations beyond the float range at an extreme acceleration
        raise BasinAtlasError(f"the transfer from position={position!r}, velocity={velocity!r} to target_position="
                              f"{target_position!r} at acceleration={acceleration!r}: {error}; give values of "
                              "physical size") from None


class SwitchedPaddle:
    """Chaos at phase ``phase`` -> time-optimal transfer -> stabilizing trajectory from its bottom.

    Time 0 is the switching instant.  Attributes: ``trajectory`` (periodic after the prefix),
    ``join_time`` t_join [s], ``switch_position`` and ``switch_velocity`` (the chaos paddle state
    at the switch, [m], [m/s]), ``design`` (:class:`StabilizingDesign`), ``phase``.
    """

    def __init__(self, params: ModelParameters, phase):
        check_instance("params", params, ModelParameters, "a kernels.ModelParameters")
        phase = check_range("phase", phase, 0.0, 1.0, low_open=False)
        self.params, self.phase = params, phase
        self.design = design = StabilizingDesign(params)
        chaos = chaos_trajectory(params.stroke, params.chaos_acceleration)
        self.chaos_period = chaos.period
        self.switch_position, self.switch_velocity, _ = chaos.state(phase * chaos.period)
        transfer = transfer_trajectory(
            self.switch_position, self.switch_velocity, design.bottom_position, params.transition_acceleration
        )
        self.join_time = transfer.end_time if transfer is not None else 0.0
        stabilizing = design.from_bottom(self.join_time)
        self.transfer = transfer
        self.trajectory = _joined(transfer, stabilizing, params)


def switched_paddle(params=None, phase=CHAOS_BOTTOM_PHASE, **parameters):
    """The paddle an atlas point at switching phase ``phase`` in [0, 1) is simulated on.

    Args:
        params: :class:`ModelParameters` (default: built from ``parameters``).
        phase: the switching phase, a fraction of the chaos period (0.75 is the chaos bottom point).
        parameters: :class:`ModelParameters` fields, when ``params`` is not given.

    Returns:
        :class:`SwitchedPaddle`: the chaos stroke up to the switch, the transfer, then the stabilizing trajectory.
    """
    params = params if params is not None else ModelParameters(**parameters)
    return SwitchedPaddle(params, phase)


def chaos_paddle(params: ModelParameters, start_time, start_position=None, start_velocity=0.0):
    """Leave the stabilizing trajectory for chaos: transfer to the chaos bottom (-A, 0), then chaos from phase 0.75.

    Args:
        params: :class:`ModelParameters`: the stabilizing design, the chaos stroke and a_t.
        start_time: the switching instant [s] (the planner uses a stabilizing bottom point).
        start_position, start_velocity: paddle state at ``start_time``; defaults to the stabilizing bottom.

    Returns:
        ``(trajectory, chaos_start)``: the paddle from ``start_time`` on, and the time [s] at which
        the chaos trajectory starts at its bottom point (phase 0.75).
    """
    check_instance("params", params, ModelParameters, "a kernels.ModelParameters")
    # Physical bounds: beyond them the joins of transfer and chaos lose their 1e-9 precision in floats.
    start_time = check_range("start_time", start_time, -1e7, 1e7, low_open=False, high_open=False)
    start_velocity = check_range("start_velocity", start_velocity, -1e3, 1e3, low_open=False, high_open=False)
    if start_position is None:
        start_position = StabilizingDesign(params).bottom_position
    start_position = check_range("start_position", start_position, -1e3, 1e3, low_open=False, high_open=False)
    chaos = chaos_trajectory(params.stroke, params.chaos_acceleration)
    transfer = transfer_trajectory(
        start_position, start_velocity, -params.stroke, params.transition_acceleration, start_time=start_time
    )
    chaos_start = transfer.end_time if transfer is not None else start_time
    bottom = CHAOS_BOTTOM_PHASE * chaos.period
    rest = chaos.starting_at(bottom).shifted(chaos_start - bottom)
    return _joined(transfer, rest, params), chaos_start


def _joined(transfer, following, params):
    """``transfer.then(following)`` (``following`` alone without a transfer); a join that loses its 1e-9
    precision is refused naming a_t, which sets the transfer's length (a tiny a_t makes a transfer of
    astronomical duration whose end no float can place)."""
    if transfer is None:
        return following
    try:
        return transfer.then(following)
    except BasinAtlasError as error:
        raise BasinAtlasError(
            f"transition_acceleration={params.transition_acceleration!r} m/s^2 makes a transfer of "
            f"{transfer.end_time - transfer.start_time:.3g} s that does not join the next paddle trajectory "
            f"({error}); give a transition acceleration of physical size (the default is 2 g)") from None
