"""The plant: the real crane the service watches, emulated by the physics.

:func:`plant_channels` is one scenario's ideal channels (the service emulator). :class:`Plant`
is the fusion loop's real crane: a sequence of moves (each from rest, like the training runs) on
a crane that differs from the model as a :class:`~cranesense.scenario.PlantFaults` says, seen
through sensors with their own rates, noise and faults (:data:`SENSORS`). It also gives, for
evaluation only, the true wheel loads and those of the nominal model run on the declared moves.
SI units: m, s, kg, N, N*m, rad.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from cranesense.physics.simulation import payload_mass, simulate, simulate_batch
from cranesense.scenario import FaultError, PlantFaults, ramp_scenario
from cranesense.spec import WHEELS, CraneSpec, Scenario, load_crane

PLANT_RATE = 100.0
"""Rate the plant's physics is sampled at [Hz]; every sensor rate divides it."""


def plant_channels(scenario: Scenario, crane: CraneSpec | None = None) -> dict[str, np.ndarray]:
    """Every output channel of a run plus ``payload_mass`` and ``wind_direction``."""
    crane = crane if crane is not None else load_crane(scenario.crane)
    run = simulate(scenario, crane)
    channels = dict(run.channels)
    n = channels["time"].size
    channels["payload_mass"] = np.full(n, payload_mass(crane, scenario))
    channels["wind_direction"] = np.full(n, scenario.wind.direction)
    return channels


@dataclass(frozen=True)
class SensorSpec:
    """One measured channel: its rate [Hz], white-noise standard deviation [SI], the typical
    span of its values (spike size) and where the figures come from."""

    channel: str
    rate: float
    noise: float
    span: float
    source: str


_LASER = "laser distance sensor, SICK DL100 class: +-1 mm taken as 2 sigma; 50 Hz"
SENSORS: tuple[SensorSpec, ...] = (
    SensorSpec(
        "wind_speed", 4.0, 0.3, 30.0, "ultrasonic anemometer, Vaisala WXT520: +-0.3 m/s, 4 Hz"
    ),
    SensorSpec("wind_direction", 4.0, np.radians(3.0), np.pi, "WXT520 direction: +-3 deg, 4 Hz"),
    SensorSpec(
        "theta", 100.0, np.radians(0.05), 0.3, "inclinometer CiA 410: 100 Hz, 0.05 deg (assumed)"
    ),
    SensorSpec(
        "phi", 100.0, np.radians(0.05), 0.3, "inclinometer CiA 410: 100 Hz, 0.05 deg (assumed)"
    ),
    SensorSpec(
        "rope_tension", 100.0, 1000.0, 2e5, "sheave load pin CiA 459: 0.5% of 200 kN, 100 Hz"
    ),
    SensorSpec(
        "trolley_torque", 50.0, 100.0, 15000.0, "drive torque estimate: 1% of 10 kN*m (assumed)"
    ),
    SensorSpec(
        "gantry_torque", 50.0, 100.0, 15000.0, "drive torque estimate: 1% of 10 kN*m (assumed)"
    ),
    SensorSpec(
        "hoist_torque", 50.0, 100.0, 15000.0, "drive torque estimate: 1% of 10 kN*m (assumed)"
    ),
    SensorSpec("trolley_speed", 50.0, 0.002, 2.0, "drive encoder: 2 mm/s (assumed)"),
    SensorSpec("gantry_speed", 50.0, 0.002, 2.0, "drive encoder: 2 mm/s (assumed)"),
    SensorSpec("hoist_speed", 50.0, 0.001, 1.0, "hoist encoder: 1 mm/s (assumed)"),
    SensorSpec("rope_length", 50.0, 0.005, 20.0, "hoist drum encoder: 5 mm (assumed)"),
    SensorSpec("lateral_offset", 50.0, 0.5e-3, 10e-3, _LASER),
    *(SensorSpec(f"rail_gap_{w}", 50.0, 0.5e-3, 10e-3, _LASER) for w in WHEELS),
    # last, so that the other sensors' noise draws stay as they were
    SensorSpec(
        "trolley_x", 50.0, 0.005, 12.0, "trolley position: absolute encoder, 5 mm (assumed)"
    ),
)
"""The crane's sensors. The gap sensors are zeroed at commissioning on level track, so they
read the wheel's height above its rail without a mounting offset."""


def sensor(channel: str) -> SensorSpec:
    """The :class:`SensorSpec` of a channel."""
    for s in SENSORS:
        if s.channel == channel:
            return s
    raise KeyError(f"no sensor measures {channel!r}")


@dataclass(frozen=True)
class Sample:
    """What reaches the fusion loop in one model step.

    Attributes
    ----------
    time
        Plant time of the step [s].
    readings
        Per channel, the readings that arrived since the previous step (often none, one or two).
    payload_mass
        The hoisted mass the model is told (declared gate plus lifting beam) [kg].
    new_move
        True on the first step of a move (the crane at rest).
    """

    time: float
    readings: dict[str, tuple[float, ...]]
    payload_mass: float
    new_move: bool = False


@dataclass
class PlantRun:
    """A plant run, stepped at the model rate.

    Attributes
    ----------
    time
        Step times [s].
    truth
        True wheel loads ``(n, 4)`` [N] (evaluation only).
    physics
        Wheel loads of the nominal reduced model run on the declared moves ``(n, 4)`` [N]:
        level track, declared gate, the spec's crane.
    nominal
        Nominal wheel loads of the declared load on level track ``(4,)`` [N].
    move
        Move number of each step.
    faulty
        Whether the mechanical faults were present at each step.
    """

    time: np.ndarray
    truth: np.ndarray
    physics: np.ndarray
    nominal: np.ndarray
    move: np.ndarray
    faulty: np.ndarray
    declared_mass: float
    rate: float
    _readings: dict[str, tuple[np.ndarray, np.ndarray]] = field(repr=False)

    def samples(self) -> Iterator[Sample]:
        """The sensor stream, one :class:`Sample` per model step."""
        n = self.time.size
        bounds = {}
        for ch, (step, values) in self._readings.items():
            bounds[ch] = (np.searchsorted(step, np.arange(n + 1), side="left"), values)
        starts = np.r_[True, np.diff(self.move) != 0]
        for j in range(n):
            readings: dict[str, tuple[float, ...]] = {}
            for ch, (b, values) in bounds.items():
                a, c = b[j], b[j + 1]
                if c > a:
                    readings[ch] = tuple(values[a:c].tolist())
            yield Sample(float(self.time[j]), readings, self.declared_mass, bool(starts[j]))


def check_sensor_faults(faults: PlantFaults) -> None:
    """A :class:`FaultError` for a sensor fault on a channel the plant does not measure."""
    measured = [s.channel for s in SENSORS]
    for fault in faults.sensors:
        if fault.channel not in measured:
            raise FaultError(
                f"sensor fault on {fault.channel!r}: the plant measures {', '.join(measured)}"
            )


class Plant:
    """The real crane running moves, with its faults and sensors.

    Parameters
    ----------
    crane
        The crane as the model knows it (the spec).
    faults
        How the real crane and its sensors differ.
    gate_mass
        The declared gate mass [kg].
    move_duration
        Seconds per move [s]; each move starts from rest.
    model_rate
        The model's step rate [Hz] (divides :data:`PLANT_RATE`).
    seed
        Seeds the moves, the gusts and the sensor noise.
    """

    def __init__(
        self,
        crane: CraneSpec,
        faults: PlantFaults | None = None,
        gate_mass: float = 20000.0,
        move_duration: float = 10.0,
        model_rate: float = 50.0,
        seed: int = 0,
    ) -> None:
        self.crane = crane
        self.faults = faults if faults is not None else PlantFaults()
        self.gate_mass = gate_mass
        self.move_duration = move_duration
        self.model_rate = model_rate
        self.seed = seed
        if abs(PLANT_RATE / model_rate - round(PLANT_RATE / model_rate)) > 1e-9:
            raise ValueError(f"model rate {model_rate} Hz must divide {PLANT_RATE} Hz")
        check_sensor_faults(self.faults)

    def declared_moves(self, duration: float) -> list[Scenario]:
        """The moves as the operator declares them (what the model is told)."""
        n = max(1, int(np.ceil(duration / self.move_duration - 1e-9)))
        rng = np.random.default_rng(self.seed)
        out = []
        for k in range(n):
            out.append(
                ramp_scenario(
                    wind_speed=float(rng.uniform(9.2, 30.0)),
                    torque=float(rng.uniform(7500.0, 13000.0)),
                    payload_mass=self.gate_mass,
                    direction=float(rng.uniform(0.0, 2 * np.pi)),
                    duration=self.move_duration,
                    seed=self.seed * 100_000 + k,
                    rope_length=float(rng.uniform(8.0, 16.0)),
                    output_rate=PLANT_RATE,
                    name=f"move-{k}",
                )
            )
        return out

    def run(self, duration: float) -> PlantRun:
        """Simulate ``duration`` seconds of moves and the sensors' readings."""
        declared = self.declared_moves(duration)
        f = self.faults
        true_crane = f.crane(self.crane)
        starts = np.arange(len(declared)) * self.move_duration
        true = [
            f.scenario(sc, self.crane) if t0 >= f.onset else sc
            for sc, t0 in zip(declared, starts, strict=True)
        ]
        cranes_differ = true_crane is not self.crane
        if cranes_differ:
            before = [k for k, t0 in enumerate(starts) if t0 < f.onset]
            after = [k for k, t0 in enumerate(starts) if t0 >= f.onset]
            runs: list = [None] * len(true)
            for idx, cr in ((before, self.crane), (after, true_crane)):
                for k, r in zip(idx, simulate_batch([true[k] for k in idx], cr), strict=True):
                    runs[k] = r
        else:
            runs = simulate_batch(true, self.crane)
        nominal_runs = simulate_batch(declared, self.crane)

        per_move = round(self.move_duration * PLANT_RATE)
        dec = round(PLANT_RATE / self.model_rate)
        chans = {s.channel for s in SENSORS} - {"wind_direction"}
        full = {c: np.concatenate([r.channels[c][:per_move] for r in runs]) for c in chans}
        full["wind_direction"] = np.repeat([sc.wind.direction for sc in true], per_move)
        loads = np.concatenate([r.wheel_loads()[:per_move] for r in runs])
        phys = np.concatenate([r.wheel_loads()[:per_move] for r in nominal_runs])
        n_plant = loads.shape[0]
        ticks = np.arange(0, n_plant, dec)
        t_plant = np.arange(n_plant) / PLANT_RATE
        readings = self._sense(full, t_plant, dec, per_move)
        nominal = np.array([nominal_runs[0].nominal_wheel_load[w] for w in WHEELS])
        move = ticks // per_move
        return PlantRun(
            time=t_plant[ticks],
            truth=loads[ticks],
            physics=phys[ticks],
            nominal=nominal,
            move=move,
            faulty=(starts[move] >= f.onset) & f.mechanical,
            declared_mass=payload_mass(self.crane, declared[0]),
            rate=self.model_rate,
            _readings=readings,
        )

    def _sense(
        self, full: dict[str, np.ndarray], t: np.ndarray, dec: int, per_move: int
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per channel: the model step each reading arrives in, and the reading."""
        rng = np.random.default_rng(self.seed + 7_919)
        out = {}
        for s in SENSORS:
            every = round(PLANT_RATE / s.rate)
            idx = np.arange(int(rng.integers(every)), t.size, every)
            tr = t[idx]
            v = full[s.channel][idx] + rng.normal(0.0, s.noise, idx.size)
            keep = np.ones(idx.size, dtype=bool)
            for fault in self.faults.sensors:
                if fault.channel != s.channel:
                    continue
                on = tr >= fault.start
                if fault.kind == "bias":
                    v = np.where(on, v + fault.value, v)
                elif fault.kind == "drift":
                    v = np.where(on, v + fault.value * (tr - fault.start), v)
                elif fault.kind == "dropout":
                    keep &= ~(on & (rng.random(idx.size) < (fault.value or 0.2)))
                elif fault.kind == "dead":
                    keep &= ~on
                elif fault.kind == "stuck":
                    first = int(np.argmax(on)) if on.any() else idx.size
                    if first < idx.size:
                        v[first:] = v[max(first - 1, 0)]
                elif fault.kind == "spike":
                    hit = on & (rng.random(idx.size) < (fault.value or 0.05))
                    v = np.where(hit, v + rng.choice([-1.0, 1.0], idx.size) * s.span, v)
            # a reading belongs to the first model step at or after it; one taken at the very end
            # of a move would arrive in the next, whose crane restarts from rest: drop it
            step = np.ceil(idx / dec - 1e-9).astype(np.int64)
            keep &= step * dec // per_move == idx // per_move
            step = step[keep]
            out[s.channel] = (step, v[keep])
        return out
