"""``cranesense serve``: the real-time service."""

from __future__ import annotations

import asyncio
import functools
import gc
import ipaddress
import logging
import math
import signal
import socket
import ssl
from pathlib import Path
from typing import Annotated

import typer

from cranesense.advisory import Advisor
from cranesense.cli._common import console, fail, user_errors
from cranesense.cli._net import parse_address, read_key
from cranesense.fusion import Estimator
from cranesense.fusion.bank import FusionBank
from cranesense.fusion.gap_estimator import RailGapEstimator
from cranesense.interfaces import VerdictSink
from cranesense.spec import CraneSpec, load_crane
from cranesense.store.database import StoreError
from cranesense.store.process import StoreProcess
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS, CraneService, ServiceConfig
from cranesense.stream.workers import STEERING, WorkerPool, default_workers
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

    def __init__(self, store: StoreProcess) -> None:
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
    adhesion_factor: Annotated[
        float,
        typer.Option(
            "--adhesion-factor",
            help="Rail state for the brake margins, times the spec's adhesion: 1 dry "
            "(default), about 0.55 wet; within (0, 1].",
        ),
    ] = 1.0,
    history: Annotated[
        Path | None,
        typer.Option(
            "--history",
            metavar="DATASET_DIR",
            help="With --fusion: the training dataset, mixed into retraining.",
        ),
    ] = None,
    http_tokens: Annotated[
        Path | None,
        typer.Option(
            "--http-tokens",
            metavar="FILE",
            help="Bearer tokens (one per line) the HTTP API and live page require.",
        ),
    ] = None,
    tls_cert: Annotated[
        Path | None, typer.Option("--tls-cert", metavar="PEM", help="HTTPS certificate chain.")
    ] = None,
    tls_key: Annotated[
        Path | None, typer.Option("--tls-key", metavar="PEM", help="HTTPS private key.")
    ] = None,
    opcua: Annotated[
        str | None,
        typer.Option(
            "--opcua", metavar="opc.tcp://HOST:PORT", help="Serve OPC UA (OPC 40020 Cranes)."
        ),
    ] = None,
    opcua_users: Annotated[
        Path | None,
        typer.Option(
            "--opcua-users", metavar="USERS", help="OPC UA users ('cranesense users add')."
        ),
    ] = None,
    opcua_trust: Annotated[
        Path | None,
        typer.Option(
            "--opcua-trust", metavar="DIR", help="Trusted OPC UA client certificates (DER/PEM)."
        ),
    ] = None,
    opcua_cert: Annotated[
        Path | None,
        typer.Option("--opcua-cert", help="Server certificate (default: made in --data-dir)."),
    ] = None,
    opcua_key: Annotated[
        Path | None, typer.Option("--opcua-key", help="Server private key (PEM).")
    ] = None,
    opcua_insecure: Annotated[
        bool,
        typer.Option("--opcua-insecure", help="Also a None endpoint (test benches only)."),
    ] = False,
    opcua_deadband: Annotated[
        float,
        typer.Option(
            "--opcua-deadband",
            metavar="NEWTONS",
            help="Smallest wheel or corner load change written to OPC UA [N]; 0: every change.",
        ),
    ] = 100.0,
    mqtt: Annotated[
        str | None,
        typer.Option(
            "--mqtt", metavar="mqtt[s]://HOST:PORT", help="Sparkplug B edge node on a broker."
        ),
    ] = None,
    mqtt_credentials: Annotated[
        Path | None,
        typer.Option("--mqtt-credentials", metavar="FILE", help="One line user:password."),
    ] = None,
    mqtt_group: Annotated[
        str, typer.Option("--mqtt-group", help="Sparkplug group id.")
    ] = "cranesense",
    mqtt_node: Annotated[
        str | None,
        typer.Option("--mqtt-node", metavar="NAME", help="Sparkplug edge node id (default: host)."),
    ] = None,
    mqtt_ca: Annotated[
        Path | None, typer.Option("--mqtt-ca", help="CA certificates for mqtts:// (PEM).")
    ] = None,
    mqtt_buffer: Annotated[
        int, typer.Option("--mqtt-buffer", help="Changes kept while the broker is away.")
    ] = 50_000,
    publish_rate: Annotated[
        float, typer.Option("--publish-rate", help="OPC UA and Sparkplug updates [Hz].")
    ] = 10.0,
    data_dir: Annotated[
        Path,
        typer.Option(
            "--data-dir", help="Server certificate and key, Sparkplug bdSeq (made if missing)."
        ),
    ] = Path("cranesense-data"),
    workers: Annotated[
        int,
        typer.Option(
            "--workers",
            help="Worker processes judging the cranes, each crane on one; 0: one per core, "
            "leaving one for the store above two cores; 1 runs everything in this process.",
        ),
    ] = 1,
    steering: Annotated[
        str | None,
        typer.Option(
            "--steering",
            metavar="kernel|dispatcher",
            help="With --workers: how a crane's datagrams reach its worker. kernel: each "
            "worker reads its share of the port, picked by crane id (Linux; the dispatcher "
            "elsewhere); dispatcher: this process reads the port and forwards. "
            "[default: kernel]",
        ),
    ] = None,
) -> None:
    """Receive sensor datagrams, judge every crane, publish and store the verdicts."""
    if not 0.0 < adhesion_factor <= 1.0:
        fail(f"--adhesion-factor {adhesion_factor:g}: must be within (0, 1]")
    http_address = parse_address(http, "--http")
    config = ServiceConfig(
        listen=parse_address(listen, "--listen"),
        http=http_address,
        verdict_to=parse_address(verdict_to, "--verdict-to", to=True) if verdict_to else None,
        key=read_key(key_file),
        sample_rate=rate,
        stale_periods=stale_periods,
        adhesion_factor=adhesion_factor,
        http_ssl=_tls(tls_cert, tls_key),
    )
    tokens = _tokens(http_tokens, http_address)
    if publish_rate <= 0 or mqtt_buffer < 1:
        fail(f"--publish-rate {publish_rate} and --mqtt-buffer {mqtt_buffer} must be positive")
    sinks: list[VerdictSink] = []
    if opcua is not None or mqtt is not None:
        _make_data_dir(data_dir)
    if opcua is not None:
        sinks.append(
            _opcua(
                opcua,
                opcua_users,
                opcua_trust,
                opcua_cert,
                opcua_key,
                opcua_insecure,
                data_dir,
                publish_rate,
                crane,
                opcua_deadband,
            )
        )
    elif opcua_users or opcua_trust or opcua_insecure or opcua_cert or opcua_key:
        fail(
            "--opcua-users, --opcua-trust, --opcua-cert, --opcua-key and --opcua-insecure "
            "need --opcua"
        )
    if mqtt is not None:
        sinks.append(
            _sparkplug(
                mqtt,
                mqtt_credentials,
                mqtt_group,
                mqtt_node,
                mqtt_ca,
                mqtt_buffer,
                data_dir,
                publish_rate,
            )
        )
    elif mqtt_credentials or mqtt_node or mqtt_ca:
        fail("--mqtt-credentials, --mqtt-node and --mqtt-ca need --mqtt")
    if not (
        math.isfinite(rate) and rate > 0 and math.isfinite(stale_periods) and stale_periods > 0
    ):
        fail(f"--rate {rate} and --stale-periods {stale_periods} must be positive numbers")
    if workers < 0:
        fail(f"--workers {workers}: must be 0 (one per core) or more")
    if steering is not None and steering not in STEERING:
        fail(f"--steering {steering}: must be one of {', '.join(STEERING)}")
    n_workers = workers or default_workers()
    if n_workers > 1 and sinks:
        if workers:
            fail("--opcua and --mqtt run with --workers 1 only (for now)")
        n_workers = 1  # the publishers see every crane in one process
    if steering is not None and n_workers == 1:
        typer.echo(f"note: --steering {steering} has no effect with one worker", err=True)
    with user_errors():
        spec = load_crane(crane)
        if history is not None and not fusion:
            fail("--history is used with --fusion only")
        estimator = (
            load_fusion(model, spec, history) if fusion else load_estimator(model, spec, rate)
        )
        advisor = Advisor(spec) if advice else None
    try:
        store = StoreProcess(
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
        if n_workers > 1:
            build = functools.partial(_build_worker, model, crane, rate, fusion, history, advice)
            asyncio.run(
                _run_workers(
                    build,
                    n_workers,
                    estimator.version,
                    spec,
                    store,
                    config,
                    tokens,
                    steering or "kernel",
                )
            )
        else:
            asyncio.run(_run(estimator, spec, store, config, advisor, sinks, tokens))
    finally:
        store.close()


def _build_worker(
    model: str,
    crane: str | None,
    rate: float,
    fusion: bool,
    history: Path | None,
    advice: bool,
) -> tuple[Estimator | FusionBank, CraneSpec, Advisor | None]:
    """A worker's estimator, crane spec and advisor, made in the worker process (the parent
    made them once already, so the arguments are known to be good)."""
    spec = load_crane(crane)
    estimator = load_fusion(model, spec, history) if fusion else load_estimator(model, spec, rate)
    return estimator, spec, Advisor(spec) if advice else None


async def _run_workers(
    build,
    n_workers: int,
    version: int,
    crane: CraneSpec,
    store: StoreProcess,
    config: ServiceConfig,
    tokens: frozenset[bytes] | None,
    steering: str = "kernel",
) -> None:
    """``serve`` over ``n_workers`` worker processes (:mod:`cranesense.stream.workers`)."""
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    limits = crane.safety.model_dump()
    pool = WorkerPool(build, store, config, n_workers, version, limits, steering)
    if tokens is not None:
        from cranesense.interfaces.http_auth import protect

        pool.add_routes(lambda app: protect(app, tokens))
    pool.add_routes(lambda app: live.mount(app, pool.snapshot, store, refresh=pool.refresh))
    done = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, done.set)
    try:
        await pool.start()
    except RuntimeError as exc:
        await pool.stop()
        fail(str(exc))
    except OSError as exc:
        await pool.stop()
        fail(
            f"cannot listen on {config.listen[0]}:{config.listen[1]} or "
            f"{config.http[0] if config.http else ''}: {exc.strerror or exc}"
        )
    out = console()
    host, port = pool.listen_address
    scheme = "https" if config.http_ssl is not None else "http"
    web = (
        f", HTTP on {scheme}://{pool.http_address[0]}:{pool.http_address[1]}"
        if pool.http_address
        else ""
    )
    out.print(
        f"cranesense serve: UDP on {host}:{port}{web}, model version {version}, "
        f"{n_workers} workers ({pool.steering}); Ctrl-C stops",
        markup=False,
    )
    await done.wait()
    await pool.stop()
    out.print(
        f"stopped; {store.committed['samples']} samples and "
        f"{store.committed['verdicts']} verdicts stored in {store.path}",
        markup=False,
    )


def _tls(cert: Path | None, key: Path | None):
    """The HTTPS context of ``--tls-cert`` and ``--tls-key``, or None."""
    if cert is None and key is None:
        return None
    if cert is None or key is None:
        fail("--tls-cert and --tls-key go together")
    from cranesense.interfaces.http_auth import TokenError, tls_context

    try:
        return tls_context(cert, key)
    except TokenError as exc:
        fail(str(exc))


def _tokens(path: Path | None, http: tuple[str, int]) -> frozenset[bytes] | None:
    """``--http-tokens``; without them the API may only listen on loopback."""
    from cranesense.interfaces.http_auth import TokenError, load_tokens

    if path is None:
        host = http[0]
        if host != "localhost" and not ipaddress.ip_address(host).is_loopback:
            fail(
                f"--http {host}:{http[1]} is reachable from the network: give --http-tokens "
                "FILE (or listen on 127.0.0.1)"
            )
        return None
    try:
        return load_tokens(path)
    except TokenError as exc:
        fail(str(exc))


def _opcua(url, users, trust, cert, key, insecure, data_dir, rate, crane, deadband) -> VerdictSink:
    from cranesense.interfaces.opcua import CraneInfo, OpcUaConfig, OpcUaServer, parse_url
    from cranesense.interfaces.users import Users, UsersError

    try:
        parse_url(url)
    except ValueError as exc:
        fail(f"--opcua {exc}")
    if users is None:
        fail(
            "--opcua needs --opcua-users USERS (make one with 'cranesense users add NAME "
            "--file USERS')"
        )
    if trust is None or not trust.is_dir():
        fail(
            f"--opcua needs --opcua-trust DIR, a folder of trusted client certificates "
            f"({trust} is not a folder)"
            if trust
            else "--opcua needs --opcua-trust DIR, a "
            "folder of trusted client certificates (DER or PEM)"
        )
    if (cert is None) != (key is None):
        fail("--opcua-cert and --opcua-key go together")
    try:
        known = Users.load(users)
    except UsersError as exc:
        fail(f"--opcua-users {exc}")
    if not known.hashes:
        fail(f"--opcua-users {users}: no user in the file")
    if not (deadband >= 0.0 and math.isfinite(deadband)):
        fail(f"--opcua-deadband {deadband:g}: must be 0 or more newtons")
    with user_errors():
        info = CraneInfo.of(load_crane(crane))  # identification and rated speeds
    return OpcUaServer(
        OpcUaConfig(url, known, trust, data_dir / "pki", cert, key, insecure, rate, info, deadband)
    )


def _make_data_dir(data_dir: Path) -> None:
    """Make ``--data-dir`` now, so that a path that cannot be a folder is named at once."""
    try:
        data_dir.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        fail(f"--data-dir {data_dir}: exists and is not a folder")
    except OSError as exc:
        fail(f"--data-dir {data_dir}: {exc.strerror or exc}")


def _check_ca(ca: Path, tls: bool) -> None:
    """``--mqtt-ca`` must be PEM certificates that TLS can load, for an mqtts:// broker."""
    if not tls:
        fail(f"--mqtt-ca {ca}: only for an mqtts:// broker")
    try:
        ssl.create_default_context(cafile=str(ca))
    except ssl.SSLError:  # before OSError, its base
        fail(f"--mqtt-ca {ca}: no PEM CA certificate in the file")
    except OSError as exc:  # missing, a folder, not readable
        fail(f"--mqtt-ca {ca}: {exc.strerror or exc}")


def _sparkplug(url, credentials, group, node, ca, buffer, data_dir, rate) -> VerdictSink:
    from cranesense.interfaces.sparkplug import (
        SparkplugConfig,
        SparkplugNode,
        parse_url,
        read_credentials,
    )

    user = password = None
    if credentials is not None:
        try:
            user, password = read_credentials(credentials)
        except (OSError, ValueError, IndexError) as exc:
            fail(f"--mqtt-credentials {credentials}: {getattr(exc, 'strerror', None) or exc}")
    node = node or socket.gethostname()
    if ca is not None:
        try:
            tls = parse_url(url)[2]
        except ValueError as exc:
            fail(f"--mqtt {exc}")
        _check_ca(ca, tls)
    try:
        return SparkplugNode(
            SparkplugConfig(url, user, password, group, node, data_dir, ca, rate, buffer)
        )
    except ValueError as exc:
        fail(f"--mqtt {exc}" if "mqtt" in str(exc) else str(exc))


async def _run(
    estimator: Estimator | FusionBank,
    crane: CraneSpec,
    store: StoreProcess,
    config: ServiceConfig,
    advisor: Advisor | None,
    sinks: list[VerdictSink] = (),
    tokens: frozenset[bytes] | None = None,
) -> None:
    from cranesense.interfaces import PublisherError
    from cranesense.interfaces.process import PublisherProcess

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    service = CraneService(estimator, crane, store, config, advisor=advisor)
    if tokens is not None:
        from cranesense.interfaces.http_auth import protect

        service.add_routes(lambda app: protect(app, tokens))
    service.metrics.registry.register(StoreCollector(store))
    service.add_routes(lambda app: live.mount(app, service.snapshot, store))
    # each publisher in a process of its own: its Python work must not hold our GIL
    sinks = [PublisherProcess(sink) for sink in sinks]
    for sink in sinks:
        service.add_sink(sink)
    if sinks:
        from cranesense.interfaces import collector

        service.metrics.registry.register(collector(sinks))
    try:
        await service.start()
    except PublisherError as exc:
        fail(str(exc))  # a publisher process already started sees us gone and ends
    except OSError as exc:
        fail(
            f"cannot listen on {config.listen[0]}:{config.listen[1]} or "
            f"{config.http[0] if config.http else ''}: {exc.strerror or exc}"
        )
    out = console()
    host, port = service.listen_address
    scheme = "https" if config.http_ssl is not None else "http"
    web = (
        f", HTTP on {scheme}://{service.http_address[0]}:{service.http_address[1]}"
        if (service.http_address)
        else ""
    )
    for sink in sinks:
        url = getattr(sink, "url", None)
        if url:
            web += f", OPC UA on {url}"
        elif hasattr(sink, "topic"):
            web += f", Sparkplug B to {sink.config.url} as {sink.topic('NBIRTH')}"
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
