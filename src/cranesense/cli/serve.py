"""``cranesense serve``: the real-time service."""

from __future__ import annotations

import asyncio
import gc
import signal
from pathlib import Path
from typing import Annotated

import typer

from cranesense.advisory import Advisor
from cranesense.cli._common import console, fail, user_errors
from cranesense.cli._net import parse_address, read_key
from cranesense.fusion import Estimator
from cranesense.fusion.bank import FusionBank
from cranesense.fusion.gap_estimator import RailGapEstimator
from cranesense.spec import CraneSpec, load_crane
from cranesense.store.database import StoreError
from cranesense.store.open import Store, open_store
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS, CraneService, ServiceConfig
from cranesense.web import live

PHYSICS_MODEL = "gaps"
"""``--model gaps``: wheel loads from the rail-gap sensors and the wheel stiffness (no training)."""


def load_estimator(model: str, crane: CraneSpec, rate: float) -> Estimator:
    """The model behind ``--model``: a surrogate artifact folder, or ``gaps``."""
    if model == PHYSICS_MODEL:
        return RailGapEstimator(crane, sample_rate=rate)
    from cranesense.fusion.surrogate_estimator import SurrogateEstimator
    from cranesense.surrogate import ArtifactError

    try:
        return SurrogateEstimator.from_artifact(Path(model), crane)
    except ArtifactError as exc:
        fail(f"--model {model}: {exc}")


def load_fusion(model: str, crane: CraneSpec, history_dir: Path | None):
    """``--fusion``: every crane runs the data-model fusion loop on the surrogate ``model``."""
    from cranesense.fusion.bank import FusionBank
    from cranesense.fusion.retrain import load_history
    from cranesense.surrogate import ArtifactError, DatasetError, load_model

    if model == PHYSICS_MODEL:
        fail("--fusion needs a surrogate artifact as --model, not 'gaps'")
    try:
        surrogate = load_model(Path(model), spec_hash=crane.spec_hash())
    except (ArtifactError, OSError, ValueError) as exc:
        fail(f"--model {model}: {exc}")
    history = None
    if history_dir is not None:
        try:
            history = load_history(surrogate, history_dir)
        except DatasetError as exc:
            fail(f"--history {history_dir}: {exc}")
    return FusionBank(surrogate, crane, history=history)


class StoreCollector:
    """``/metrics`` of the store: rows spooled, rows dropped (spool full), connected."""

    def __init__(self, store: Store) -> None:
        self.store = store

    def collect(self):
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

        store = self.store
        spooled = GaugeMetricFamily(
            "cranesense_store_spooled_rows", "Rows waiting in the local spool"
        )
        spooled.add_metric([], getattr(store, "spooled", 0))
        yield spooled
        dropped = CounterMetricFamily(
            "cranesense_store_dropped_rows",
            "Rows lost: the database away and the spool full",
            labels=["table"],
        )
        for table, n in getattr(store, "dropped", {}).items():
            dropped.add_metric([table], n)
        yield dropped
        up = GaugeMetricFamily("cranesense_store_connected", "Whether the database is reachable")
        up.add_metric([], float(getattr(store, "connected", True)))
        yield up


def serve(
    model: Annotated[
        str,
        typer.Option(
            "--model",
            metavar="MODEL_DIR|gaps",
            help="Surrogate artifact folder, or 'gaps' for the rail-gap physics estimate.",
        ),
    ],
    listen: Annotated[str, typer.Option("--listen", metavar="HOST:PORT")] = "127.0.0.1:47800",
    http: Annotated[str, typer.Option("--http", metavar="HOST:PORT")] = "127.0.0.1:8080",
    db: Annotated[
        str,
        typer.Option(
            "--db",
            metavar="FILE|postgresql://USER@HOST:PORT/DB",
            help="SQLite database (WAL), or the fleet's PostgreSQL (password from PGPASSFILE "
            "or --db-password-file).",
        ),
    ] = "cranesense.db",
    station: Annotated[
        str | None,
        typer.Option("--station", help="This station's name in the database [default: host name]."),
    ] = None,
    spool: Annotated[
        Path,
        typer.Option("--spool", help="With PostgreSQL: local spool while the database is away."),
    ] = Path("cranesense-spool.db"),
    db_password_file: Annotated[
        Path | None,
        typer.Option("--db-password-file", help="With PostgreSQL: a file holding the password."),
    ] = None,
    key_file: Annotated[Path | None, typer.Option("--key-file", help="Shared HMAC key.")] = None,
    verdict_to: Annotated[
        str | None, typer.Option("--verdict-to", metavar="HOST:PORT", help="Verdict datagrams.")
    ] = None,
    crane: Annotated[str | None, typer.Option("--crane", metavar="NAME|FILE")] = None,
    rate: Annotated[float, typer.Option("--rate", help="Sensor rate per crane [Hz].")] = 100.0,
    stale_periods: Annotated[
        float, typer.Option("--stale-periods", help="Sample periods without data -> UNKNOWN.")
    ] = 3.0,
    advice: Annotated[
        bool, typer.Option("--advice/--no-advice", help="Publish torque and speed advice.")
    ] = True,
    fusion: Annotated[
        bool,
        typer.Option(
            "--fusion/--no-fusion",
            help="Data-model fusion per crane: filtered sensors, physics correction, drift "
            "detection and retraining (needs a surrogate --model).",
        ),
    ] = False,
    history: Annotated[
        Path | None,
        typer.Option(
            "--history",
            metavar="DATASET_DIR",
            help="With --fusion: the training dataset, mixed into retraining.",
        ),
    ] = None,
) -> None:
    """Receive sensor datagrams, judge every crane, publish and store the verdicts."""
    config = ServiceConfig(
        listen=parse_address(listen, "--listen"),
        http=parse_address(http, "--http"),
        verdict_to=parse_address(verdict_to, "--verdict-to") if verdict_to else None,
        key=read_key(key_file),
        sample_rate=rate,
        stale_periods=stale_periods,
    )
    if rate <= 0 or stale_periods <= 0:
        fail(f"--rate {rate} and --stale-periods {stale_periods} must be positive")
    with user_errors():
        spec = load_crane(crane)
        if history is not None and not fusion:
            fail("--history is used with --fusion only")
        estimator = (
            load_fusion(model, spec, history) if fusion else load_estimator(model, spec, rate)
        )
        advisor = Advisor(spec) if advice else None
    try:
        store = open_store(
            db,
            [c.name for c in proto.CHANNELS],
            list(VERDICT_COLUMNS),
            station=station,
            spool=spool,
            password_file=db_password_file,
        )
    except StoreError as exc:
        fail(str(exc))
    try:
        asyncio.run(_run(estimator, spec, store, config, advisor))
    finally:
        store.close()


async def _run(
    estimator: Estimator | FusionBank,
    crane: CraneSpec,
    store: Store,
    config: ServiceConfig,
    advisor: Advisor | None,
) -> None:
    service = CraneService(estimator, crane, store, config, advisor=advisor)
    service.metrics.registry.register(StoreCollector(store))
    service.add_routes(lambda app: live.mount(app, service.snapshot, store))
    try:
        await service.start()
    except OSError as exc:
        fail(
            f"cannot listen on {config.listen[0]}:{config.listen[1]} or "
            f"{config.http[0] if config.http else ''}: {exc.strerror or exc}"
        )
    out = console()
    host, port = service.listen_address
    web = (
        f", HTTP on http://{service.http_address[0]}:{service.http_address[1]}"
        if (service.http_address)
        else ""
    )
    fused = ", data-model fusion" if service.fusing else ""
    # the libraries and the model are loaded for good: out of the collector's sight, a full
    # collection no longer walks torch's heap (a pause of 0.2 s, every few seconds at load)
    gc.collect()
    gc.freeze()
    out.print(
        f"cranesense serve: UDP on {host}:{port}{web}, model version "
        f"{estimator.version}{fused}; Ctrl-C stops",
        markup=False,
    )
    done = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, done.set)
    await done.wait()
    await service.stop()
    out.print(
        f"stopped; {store.committed['samples']} samples and "
        f"{store.committed['verdicts']} verdicts stored in {store.path}",
        markup=False,
    )
