"""The demo's second half: the paper's scenario through the real service, verdicts as they come.

A ``fast`` surrogate is trained on the fly on the paper's 48-run design (reduced model), kept in
the demo folder for the next time, put behind ``cranesense serve``'s service on loopback, and
fed by the emulator; the verdict datagrams are printed as they arrive.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

from rich.console import Console

from cranesense.advisory import Advisor
from cranesense.doe.dataset import generate_dataset
from cranesense.doe.designs import make_design
from cranesense.doe.parallel import make_executor
from cranesense.doe.runner import RunOptions
from cranesense.fusion.plant import plant_channels
from cranesense.fusion.surrogate_estimator import SurrogateEstimator
from cranesense.spec import CraneSpec, load_scenario
from cranesense.store.database import SQLiteStore
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator
from cranesense.stream.service import VERDICT_COLUMNS, CraneService, ServiceConfig
from cranesense.surrogate import ArtifactError, load_model, train_fast

TRAIN_SECONDS = 90.0
"""Training budget of the demo's fast model [s]."""
PLAY_SPEED = 2.0
"""How much faster than real time the demo plays the scenario to the service."""


def demo_model(folder: Path, crane: CraneSpec, out: Console) -> Path:
    """A fast model for ``crane`` in ``folder/model``: reused if valid, else trained now."""
    model_dir = folder / "model"
    if (model_dir / "model.json").exists():
        try:
            load_model(model_dir, spec_hash=crane.spec_hash())
            out.print(f"using the fast surrogate in {model_dir}", markup=False)
            return model_dir
        except ArtifactError as exc:
            out.print(f"retraining: {exc}", markup=False)
    data = folder / "dataset"
    t0 = time.monotonic()
    design = make_design("paper", crane, seed=0)
    with make_executor(workers=1) as executor:
        report = generate_dataset(data, design, crane, options=RunOptions(), executor=executor)
    out.print(
        f"simulated the paper's {report.runs}-run design in "
        f"{time.monotonic() - t0:.1f} s -> {data}",
        markup=False,
    )
    t0 = time.monotonic()
    out.print(f"training a fast surrogate (at most {TRAIN_SECONDS:g} s)...", markup=False)
    train_fast(data, model_dir, max_time=TRAIN_SECONDS)
    out.print(f"trained in {time.monotonic() - t0:.1f} s -> {model_dir}", markup=False)
    return model_dir


class _Verdicts(asyncio.DatagramProtocol):
    def __init__(self, out: Console, start: float) -> None:
        self.out, self.start = out, start
        self.last: tuple | None = None
        self.count: dict[str, int] = {}
        self.shown_at = -1.0

    def datagram_received(self, data: bytes, addr: object) -> None:
        msg = proto.decode(data)
        if not isinstance(msg, proto.VerdictMessage):
            return
        self.count[msg.verdict.name] = self.count.get(msg.verdict.name, 0) + 1
        key = (msg.verdict, msg.criteria, msg.flags)
        t = time.monotonic() - self.start
        if key != self.last or t - self.shown_at >= 1.0:
            loads = [msg.indicators[f"wheel_load_{w}"] / 1e3 for w in ("FL", "FR", "RL", "RR")]
            advice = ", STOP recommended" if "stop_recommended" in msg.flags else ""
            self.out.print(
                f"  {t:5.2f} s  crane {msg.crane_id}  {msg.verdict.name:<7}  wheel loads "
                + " ".join(f"{x:5.1f}" for x in loads)
                + f" kN  {', '.join(msg.criteria) or 'no criterion'}{advice}",
                markup=False,
            )
            self.last, self.shown_at = key, t


async def _through_service(
    model_dir: Path, crane: CraneSpec, folder: Path, out: Console, speed: float
) -> None:
    loop = asyncio.get_running_loop()
    start = time.monotonic()
    transport, printer = await loop.create_datagram_endpoint(
        lambda: _Verdicts(out, start), local_addr=("127.0.0.1", 0)
    )
    store = SQLiteStore(
        folder / "service.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS)
    )
    estimator = SurrogateEstimator.from_artifact(model_dir, crane)
    service = CraneService(
        estimator,
        crane,
        store,
        ServiceConfig(
            listen=("127.0.0.1", 0),
            http=None,
            stale_periods=30.0,
            verdict_to=transport.get_extra_info("sockname")[:2],
        ),
        advisor=Advisor(crane),
    )
    await service.start()
    try:
        channels = plant_channels(load_scenario("paper-hazard"), crane)
        sent = await Emulator(channels, crane_ids=[1]).play(service.listen_address, speed)
        await asyncio.sleep(0.5)
        q = service.latency_quantiles()
    finally:
        await service.stop()
        store.close()
        transport.close()
    counts = ", ".join(f"{n} {v}" for v, n in sorted(printer.count.items()))
    out.print(
        f"service: {sent} datagrams, verdicts {counts}; receipt-to-verdict latency "
        f"p50 {1e3 * (q['p50'] or 0):.2f} ms, p99 {1e3 * (q['p99'] or 0):.2f} ms; "
        f"stored in {folder / 'service.db'}",
        markup=False,
    )


def run_through_service(
    crane: CraneSpec, folder: Path, out: Console, speed: float | None = None
) -> None:
    """Train (or reuse) the demo model and play ``paper-hazard`` through the service."""
    speed = PLAY_SPEED if speed is None else speed
    folder.mkdir(parents=True, exist_ok=True)
    model_dir = demo_model(folder, crane, out)
    out.print(
        f"paper-hazard through the real service (UDP on 127.0.0.1, {speed:g}x real time), "
        "verdicts as they arrive:",
        markup=False,
    )
    asyncio.run(_through_service(model_dir, crane, folder, out, speed))
