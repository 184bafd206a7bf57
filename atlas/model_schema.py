"""The schema of the model sections every spec shares: ``[model]``, ``[stabilizing]``, ``[chaos]``,
``[transition]`` and ``[simulation]``, one :class:`kernels.arguments.Key` per key.

The atlas spec (:data:`pipeline.schema_spec.SPEC_KEYS`) and the study specs
(:mod:`atlas.study_spec`) both read these sections through :data:`MODEL_SECTION_KEYS`, so a key
means the same and is checked the same in both. The ranges are those of
:class:`kernels.ModelParameters` and :class:`kernels.SimulationSettings`, which refuse the same
values (``tests/test_schema.py`` checks that they agree).
"""

from __future__ import annotations

from ..kernels.arguments import Choice, Integer, Key, Optional, Real
from ..kernels.params import CLASSIFICATIONS
from .model import MODEL_KEYS, OPTIONAL_MODEL_KEYS, SIMULATION_KEYS

__all__ = ["MODEL_SECTION_KEYS", "PARAMETER_KINDS", "SIMULATION_KINDS"]

_UNIT_INTERVAL = Real(0.0, 1.0, low_open=True, high_open=True)
_POSITIVE = Real(0.0, low_open=True)

#: Field of kernels.ModelParameters -> (kind, default, unit, meaning).
PARAMETER_KINDS: dict[str, tuple] = {
    "gravity": (_POSITIVE, 9.81, "m/s^2", "gravitational acceleration g"),
    "restitution": (_UNIT_INTERVAL, 0.8, "-", "coefficient of restitution e of the ball"),
    "design_restitution": (Optional(_UNIT_INTERVAL), None, "-",
                           "the restitution the stabilizing design is made for; absent: [model] restitution"),
    "apex_height": (_POSITIVE, 0.1, "m", "h1, apex of the P11 orbit above the nominal impact"),
    "impact_acceleration": (Real(high=0.0, high_open=True), -4.905, "m/s^2",
                            "a_p, paddle acceleration on the impact piece (negative)"),
    "start_velocity_factor": (Real(1.0, low_open=True), 3.5, "-",
                              "c: the impact piece starts at c times the nominal paddle impact velocity"),
    "stroke": (_POSITIVE, 0.03, "m", "A, amplitude of the chaos stroke"),
    "chaos_acceleration": (_POSITIVE, 19.62, "m/s^2", "a_c, paddle acceleration of the chaos stroke"),
    "transition_acceleration": (_POSITIVE, 19.62, "m/s^2", "a_t, bound of the time-optimal transfer"),
}

#: Key of [simulation] (a field of kernels.SimulationSettings) -> (kind, default, unit, meaning).
SIMULATION_KINDS: dict[str, tuple] = {
    "max_impacts": (Integer(1, 32767), 100, "impacts",
                    "impact budget; a ball unclassified after it is UNRESOLVED (steps are stored as int16)"),
    "rest_interval": (Real(0.0), 1e-3, "s", "two impacts closer than this mean REST"),
    "height_limit": (_POSITIVE, 2.0, "m", "a flight whose apex exceeds it is TOO_HIGH; h_max of the set R"),
    "orbit_tolerance": (_UNIT_INTERVAL, 1e-5, "-", "relative tolerance of the periodic-orbit test"),
    # New specs are certified (issue 25: a proof at every step, paid once, faster end to end); the
    # kernels' SimulationSettings() and atlases stored before the key existed stay "model".
    "classification": (Choice(CLASSIFICATIONS), "certified", "-",
                       "'certified' (MODEL.md 4 plus proven early decisions, MODEL.md 9; the default) or "
                       "'model' (MODEL.md 4 exactly)"),
}


def _keys() -> tuple[Key, ...]:
    keys = []
    for (section, name), field in MODEL_KEYS.items():
        kind, default, unit, meaning = PARAMETER_KINDS[field]
        if (section, name) in OPTIONAL_MODEL_KEYS and not isinstance(kind, Optional):
            kind = Optional(kind)
        keys.append(Key(section, name, kind, default, unit, meaning))
    # Section order as in the spec file: [model] keys first even if MODEL_KEYS lists one later.
    order = list(dict.fromkeys(section for section, _ in MODEL_KEYS))
    keys.sort(key=lambda key: order.index(key.section))
    for name in SIMULATION_KEYS:
        kind, default, unit, meaning = SIMULATION_KINDS[name]
        keys.append(Key("simulation", name, kind, default, unit, meaning))
    return tuple(keys)


#: The model sections' keys, in spec file order ([model], [stabilizing], [chaos], [transition], [simulation]).
MODEL_SECTION_KEYS: tuple[Key, ...] = _keys()
