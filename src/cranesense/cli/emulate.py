"""``cranesense emulate``: play a scenario, or the fusion plant, as a real UDP sensor stream."""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path
from typing import Annotated

import typer

from cranesense.cli._common import console, fail, user_errors
from cranesense.cli._net import parse_address, read_key
from cranesense.cli.simulate import resolve_crane
from cranesense.fusion.plant import Plant, plant_channels
from cranesense.spec import load_scenario
from cranesense.stream.emulator import Emulator, Faults, state_channels
from cranesense.stream.portal import portal_channels

PLANT = "plant"
"""``cranesense emulate plant``: the fusion plant's sensors instead of a scenario."""


def emulate(
    scenario: Annotated[
        str,
        typer.Argument(
            help="Built-in scenario name or scenario TOML file, or 'plant' for the fusion "
            "plant (noisy sensors at their own rates, moves, --plant-fault)."
        ),
    ],
    to: Annotated[str, typer.Option("--to", metavar="HOST:PORT", help="The service.")] = (
        "127.0.0.1:47800"
    ),
    rate: Annotated[float, typer.Option("--rate", help="Samples per second per crane.")] = 100.0,
    crane_id: Annotated[int, typer.Option("--crane-id", help="First crane id.")] = 1,
    cranes: Annotated[int, typer.Option("--cranes", help="Cranes, ids from --crane-id.")] = 1,
    fault: Annotated[
        list[str] | None,
        typer.Option(
            "--fault",
            help="drop=F, duplicate=F, reorder=F, corrupt=F, nan=F, stop-after=S (repeatable).",
        ),
    ] = None,
    key_file: Annotated[Path | None, typer.Option("--key-file", help="Shared HMAC key.")] = None,
    speed: Annotated[
        str, typer.Option("--speed", help="realtime, max, or a factor such as 10.")
    ] = "realtime",
    crane: Annotated[str | None, typer.Option("--crane", metavar="NAME|FILE")] = None,
    plant_fault: Annotated[
        list[str] | None,
        typer.Option(
            "--plant-fault",
            help="With 'plant': settlement=RL:0.005, gate-mass=1.2, gate-area=F, stiffness=F, "
            "sensor=CHANNEL:KIND[:VALUE[:START]] (repeatable).",
        ),
    ] = None,
    duration: Annotated[
        float, typer.Option("--duration", help="With 'plant': seconds of moves.", min=1.0)
    ] = 60.0,
    onset: Annotated[
        float, typer.Option("--onset", help="With 'plant': time the faults appear [s].", min=0.0)
    ] = 0.0,
    model_rate: Annotated[
        float, typer.Option("--model-rate", help="With 'plant': the model's step rate [Hz].")
    ] = 50.0,
    seed: Annotated[int, typer.Option("--seed", help="With 'plant': moves, gusts, noise.")] = 0,
) -> None:
    """Simulate SCENARIO (or the fusion plant) and send it, sample by sample, as cranesense
    datagrams."""
    target = parse_address(to, "--to", to=True)
    key = read_key(key_file)
    if not (math.isfinite(rate) and rate > 0) or cranes < 1 or crane_id < 0:
        fail(f"--rate {rate} / --cranes {cranes} / --crane-id {crane_id}: must be positive")
    if not (math.isfinite(model_rate) and model_rate > 0):
        fail(f"--model-rate {model_rate}: must be a positive rate [Hz]")
    if crane_id + cranes > 1 << 32:
        fail(f"--crane-id {crane_id} + --cranes {cranes}: crane ids end at {(1 << 32) - 1}")
    factor = {"realtime": 1.0, "max": None}.get(speed, speed)
    if isinstance(factor, str):
        try:
            factor = float(factor)
        except ValueError:
            fail(f"--speed = {speed!r}: expected realtime, max or a number")
        if not (math.isfinite(factor) and factor > 0):
            fail(f"--speed = {speed!r}: must be a positive number")
    try:
        faults = Faults.parse(fault or [])
    except ValueError as exc:
        fail(str(exc))
    if plant_fault and scenario != PLANT:
        fail("--plant-fault is used with the 'plant' stream only")
    ids = range(crane_id, crane_id + cranes)
    if scenario == PLANT:
        from cranesense.scenario import FaultError, parse_faults
        from cranesense.spec import load_crane

        try:
            plant_faults = parse_faults(plant_fault or [], onset=onset)
        except FaultError as exc:
            fail(str(exc))
        with user_errors():
            spec = load_crane(crane)
            try:
                plant = Plant(spec, plant_faults, model_rate=model_rate, seed=seed)
            except FaultError as exc:
                fail(f"--plant-fault: {exc}")
            except ValueError as exc:
                fail(f"--model-rate {model_rate:g}: {exc}")
            emulator = Emulator.from_plant(plant.run(duration), ids, key, faults, seed)
        name = f"plant ({plant_faults.label()})"
    else:
        with user_errors():
            sc = load_scenario(scenario)
            spec = resolve_crane(sc, crane, scenario)
            # the corner load cells and girder-top anemometer where the crane has a portal
            channels = portal_channels(spec, state_channels(sc, plant_channels(sc, spec)))
        emulator = Emulator(channels, rate, ids, key, faults, sc.seed)
        name = sc.name
    out = console()
    out.print(
        f"sending {name} ({emulator.duration:g} s, {cranes} crane(s) at {emulator.rate:g} Hz) "
        f"to {target[0]}:{target[1]}",
        markup=False,
    )
    start = time.monotonic()
    try:
        sent = asyncio.run(emulator.play(target, factor))
    except KeyboardInterrupt:
        fail("interrupted", 130)
    except OSError as exc:
        fail(f"--to {to}: {exc.strerror or exc}")
    wall = time.monotonic() - start
    out.print(f"sent {sent} datagrams in {wall:.2f} s", markup=False)
