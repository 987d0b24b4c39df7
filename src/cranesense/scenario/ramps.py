"""The paper's kind of operation: drive torque and mean wind ramped up together from rest.

SI units: m/s, N*m, kg, rad, s.
"""

from __future__ import annotations

import math

from cranesense.spec import Scenario, parse_scenario


def ramp_scenario(
    wind_speed: float,
    torque: float,
    payload_mass: float,
    direction: float = 0.0,
    duration: float = 10.0,
    turbulence: str = "paper",
    intensity: float = 0.1,
    seed: int = 0,
    ramp: float = 3.0,
    rope_length: float = 12.0,
    output_rate: float = 50.0,
    name: str | None = None,
    description: str = "",
    trolley_position: float = 0.0,
) -> Scenario:
    """Trolley from rest, torque 0 -> ``torque`` and mean wind 0.34 x -> ``wind_speed`` in
    ``ramp`` seconds, then held (paper section 4: 0 -> 11,000 N*m, 9.2 -> 27 m/s).

    The trolley starts at ``trolley_position`` from mid-span (the paper's runs: 0).

    ``name`` defaults to ``ramp-<wind>-<torque>-<mass>``.
    """
    ramp = min(ramp, duration)
    return parse_scenario(
        {
            "name": name
            if name is not None
            else f"ramp-{wind_speed:g}-{torque:g}-{payload_mass:g}",
            "description": description,
            "duration": duration,
            "output_rate": output_rate,
            "seed": seed,
            "payload": {"mass": payload_mass, "rope_length": rope_length},
            "trolley": {
                "torque": [[0.0, 0.0], [ramp, torque]],
                "position0": trolley_position,
            },
            "wind": {
                "mean_speed": [[0.0, 0.34 * wind_speed], [ramp, wind_speed]],
                "direction": direction,
                "turbulence": turbulence,
                "intensity": intensity,
            },
        },
        source="ramp scenario",
    )


def storm_ramp(
    carriage: str,
    top: float,
    duration: float = 300.0,
    payload_mass: float = 20000.0,
    output_rate: float = 20.0,
    **sections: dict,
) -> Scenario:
    """Both carriages on their brakes, a steady wind ramping 0 -> ``top`` along a carriage's
    rails (the trolley's girder, ``x``, or the gantry's runway, ``y``) over ``duration``.

    Slow enough that the load hangs in equilibrium: the slide onset of the brakes can be held
    to its closed form. ``sections`` are merged into the scenario's tables (e.g.
    ``track={"adhesion_factor": 0.55}``).
    """
    if carriage not in ("trolley", "gantry"):
        raise ValueError(f"carriage must be 'trolley' or 'gantry', got {carriage!r}")
    data: dict = {
        "name": f"storm-ramp-{carriage}",
        "duration": duration,
        "output_rate": output_rate,
        "payload": {"mass": payload_mass, "rope_length": 12.0},
        "trolley": {"brake": True},
        "gantry": {"brake": True},
        "wind": {
            "mean_speed": [[0.0, 0.0], [duration, top]],
            "direction": 0.0 if carriage == "trolley" else math.pi / 2,
        },
    }
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return parse_scenario(data, source=data["name"])
