"""Storm hazards against their closed forms, and the impact speed that lifts the rear wheels.

Prints the tables of docs/validation.md ("Storm hazards"):

1. the wind at which a braked carriage starts to slide, simulated with a slow wind ramp, next to
   ``v = sqrt(2 F_hold / (rho sum(C A)))`` with ``F_hold`` from the static loads of the braked
   wheels: trolley (wind along the girder, gate hoisted), gantry (wind along the rails, wet
   rail) with brakes only, with clamps, and with the storm pin;
2. a linear buffer (no damping) hit at speed ``v`` by mass ``m``: peak force against
   ``v sqrt(k m)`` and stroke against ``v sqrt(m / k)``;
3. impact speeds into the trolley's end buffer with the 20 t gate hoisted: which wheels lift;
4. the paper's hazardous case with and without the travel range (where the runaway ends).

    python benchmarks/storm_validation.py
"""

from __future__ import annotations

import math

import numpy as np

from cranesense.physics.simulation import nominal_wheel_loads_for, payload_mass, simulate
from cranesense.safety import storm
from cranesense.safety.storm_criteria import impacts
from cranesense.scenario import storm_ramp
from cranesense.spec import WHEELS, load_crane, load_scenario, parse_scenario

CRANE = load_crane()


def onset(run, carriage: str) -> float:
    v = np.abs(run[f"{carriage}_speed"])
    return float(run["wind_speed"][np.argmax(v > 0.01)]) if v.max() > 0.01 else math.nan


def slide_table() -> None:
    print("1. Slide onset of a braked carriage (slow wind ramp over 300 s, no gusts)")
    print(f"{'case':44s} {'F_hold kN':>10s} {'closed form':>12s} {'simulated':>10s} {'diff':>7s}")
    cases = [
        ("trolley, gate hoisted, dry rail", "trolley", 35.0, {}),
        ("gantry, gate hoisted, wet rail (0.55)", "gantry", 60.0,
         {"track": {"adhesion_factor": 0.55}}),
        ("gantry, dry rail", "gantry", 80.0, {}),
        ("gantry, wet rail, rail clamps", "gantry", 120.0,
         {"track": {"adhesion_factor": 0.55}, "gantry": {"rail_clamps": True}}),
        ("gantry, wet rail, storm pin", "gantry", 90.0,
         {"track": {"adhesion_factor": 0.55}, "gantry": {"storm_pin": True}}),
    ]  # fmt: skip
    for label, carriage, top, sections in cases:
        sc = storm_ramp(carriage, top, **sections)
        hoisted = payload_mass(CRANE, sc)
        factor = sc.track.adhesion_factor
        if carriage == "trolley":
            loads = nominal_wheel_loads_for(CRANE, hoisted)
            hold = storm.trolley_hold(CRANE, [loads[w] for w in WHEELS], True, factor)
        else:
            g = sc.gantry
            hold = storm.gantry_hold(CRANE, hoisted, True, g.rail_clamps, g.storm_pin, factor)
        area = storm.drag_area(CRANE, carriage, hoisted)
        expected = storm.sliding_wind_speed(CRANE, hold, area)
        got = onset(simulate(sc, CRANE), carriage)
        print(
            f"{label:44s} {hold / 1e3:10.1f} {expected:10.2f} m/s {got:8.2f} m/s "
            f"{(got / expected - 1) * 100:+6.1f}%"
        )


def buffer_run(carriage: str, speed: float, crane, duration: float = 2.0):
    end = (crane.trolley if carriage == "trolley" else crane.gantry).travel_range[1]
    sc = parse_scenario(
        {
            "name": "impact",
            "duration": duration,
            "output_rate": 1000.0,
            "payload": {"mass": 0.0, "rope_length": 12.0},
            "trolley": {"brake": carriage != "trolley"},
            "gantry": {"brake": carriage != "gantry"},
            carriage: {"brake": False, "position0": end - 0.2, "speed0": speed},
        }
    )
    return simulate(sc, crane)


def buffer_table() -> None:
    print("\n2. Linear buffer, no damping, no load on the rope")
    print(f"{'carriage':9s} {'v m/s':>6s} {'F_max kN':>9s} {'v sqrt(km)':>11s} "
          f"{'stroke mm':>10s} {'v sqrt(m/k)':>12s}")  # fmt: skip
    for carriage in ("trolley", "gantry"):
        spec = CRANE.trolley if carriage == "trolley" else CRANE.gantry
        buf = spec.buffer.model_copy(update={"damping": 0.0})
        crane = CRANE.with_values(
            **{carriage: {"buffer": buf.model_dump()}}, hoist={"lifting_beam_mass": 0.0}
        )
        r = buffer_run(carriage, 0.5, crane)
        (_, v, _, _), *_ = impacts(r.time, r[f"{carriage}_speed"], r[f"buffer_stroke_{carriage}"])
        m = crane.trolley.mass + (crane.gantry.mass if carriage == "gantry" else 0.0)
        f, s = r[f"buffer_force_{carriage}"].max(), r[f"buffer_stroke_{carriage}"].max()
        fc, sc = v * math.sqrt(buf.stiffness * m), v * math.sqrt(m / buf.stiffness)
        print(
            f"{carriage:9s} {v:6.3f} {f / 1e3:9.1f} {fc / 1e3:9.1f} ({(f / fc - 1) * 100:+.1f}%) "
            f"{s * 1e3:8.1f} {sc * 1e3:10.1f} ({(s / sc - 1) * 100:+.1f}%)"
        )


def liftoff_table() -> None:
    print("\n3. The trolley into its end buffer with the 20 t gate hoisted (coasting, no wind)")
    print(f"{'impact m/s':>10s} {'buffer kN':>10s} {'stroke mm':>10s} {'min load / nominal':>28s}")
    for speed in (0.5, 0.75, 1.0, 1.2, 1.3, 1.4, 1.5, 2.0, 3.0):
        sc = parse_scenario(
            {
                "name": "impact-gate",
                "duration": 3.0,
                "output_rate": 500.0,
                "payload": {"mass": 20000.0, "rope_length": 12.0},
                "trolley": {"brake": False, "position0": 5.8, "speed0": speed},
                "gantry": {"brake": True},
            }
        )
        r = simulate(sc, CRANE)
        loads = r.wheel_loads()
        n0 = np.array([r.nominal_wheel_load[w] for w in WHEELS])
        low = loads.min(axis=0) / n0
        (_, v, _, _), *_ = impacts(r.time, r["trolley_speed"], r["buffer_stroke_trolley"])
        lifted = [w for w, x in zip(WHEELS, low, strict=True) if x <= 0.0]
        print(
            f"{v:10.2f} {r['buffer_force_trolley'].max() / 1e3:10.0f} "
            f"{r['buffer_stroke_trolley'].max() * 1e3:10.1f} "
            f"  FL {low[0]:.2f} FR {low[1]:.2f} RL {low[2]:.2f} RR {low[3]:.2f}"
            f"  lifted: {', '.join(lifted) or '-'}"
        )


def paper_table() -> None:
    print("\n4. paper-hazard with and without the trolley's travel range")
    sc = load_scenario("paper-hazard")
    unbounded = CRANE.with_values(trolley={"travel_range": None})
    for label, crane in (("travel range [-6, 6] m", CRANE), ("unbounded girder", unbounded)):
        r = simulate(sc, crane)
        loads = r.wheel_loads()
        n0 = np.array([r.nominal_wheel_load[w] for w in WHEELS])
        hits = impacts(r.time, r["trolley_speed"], r["buffer_stroke_trolley"])
        first = f"t = {hits[0][0]:.2f} s at {hits[0][1]:.2f} m/s" if hits else "none"
        lift = [
            f"{w} at {r.time[np.argmax(loads[:, j] <= 0)]:.2f} s"
            for j, w in enumerate(WHEELS)
            if loads[:, j].min() <= 0
        ]
        print(
            f"{label:24s} top speed {np.abs(r['trolley_speed']).max():.2f} m/s; "
            f"first impact {first}; largest change "
            f"{np.max(np.abs(loads / n0 - 1)) * 100:.1f}%; lifted: {', '.join(lift) or 'none'}"
        )


def wind_table() -> None:
    print("\n5. The paper's run (torque 0 -> 11,000 N*m, 20 t gate, from mid-span) at other winds")
    print(f"{'wind m/s':>8s} {'impact':>22s} {'rear wheels lift':>18s}")
    base = load_scenario("paper-hazard")
    for wind in (18.0, 20.0, 22.0, 24.0, 27.0):
        sc = base.replace(
            duration=15.0, wind={"mean_speed": [[0.0, 9.2], [3.0, wind], [15.0, wind]]}
        )
        r = simulate(sc, CRANE)
        hits = impacts(r.time, r["trolley_speed"], r["buffer_stroke_trolley"])
        loads = r.wheel_loads()
        rear = [j for j in (2, 3) if loads[:, j].min() <= 0]
        when = f"t = {r.time[np.argmax(loads[:, 2] <= 0)]:.2f} s" if rear else "no"
        hit = f"{hits[0][1]:.2f} m/s at {hits[0][0]:.1f} s" if hits else "none"
        print(f"{wind:8.1f} {hit:>22s} {when:>18s}")


if __name__ == "__main__":
    slide_table()
    buffer_table()
    liftoff_table()
    paper_table()
    wind_table()
