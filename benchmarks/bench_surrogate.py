"""Streaming speed of the surrogate: ONNX Runtime against torch eager, at batch 1 and 100.

Prints per-step latency (p50, p99, max) of one crane, in a tight loop and paced at 100 Hz, and
the throughput in crane-steps per second at ``--batch`` cranes, for the ONNX Runtime step model
(the default :class:`~cranesense.surrogate.Stepper`), the numpy reference step, and torch eager
(``nn.LSTM``/``nn.GRU`` fed one step at a time, and ``LSTMCell``/``GRUCell``), all on one thread.
Latencies of the steppers include the feature encoding and scaling around the network.

Run: ``python benchmarks/bench_surrogate.py [--model MODEL_DIR] [--batch 100] [--paced 5]``;
without ``--model``, a paper-size network (LSTM 500, GRU 250, table1 features) with random
weights is timed (speed does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import onnxruntime as ort
import torch

from common import cpu_name
from cranesense.surrogate import Stepper, SurrogateRegressor, load_model
from cranesense.surrogate.features import OUTPUTS, encoded_names, resolve_features
from cranesense.surrogate.network import Architecture, SurrogateNet
from cranesense.surrogate.scaler import MinMaxScaler


def random_model(preset_sizes: tuple[int, int] = (500, 250)) -> SurrogateRegressor:
    """A 'fitted' model with random weights and unit scalers (timing only)."""
    feats = resolve_features("table1")
    model = SurrogateRegressor(preset="paper")
    model.features_, model.inputs_, model.outputs_ = feats, encoded_names(feats), OUTPUTS
    model.arch_ = Architecture(len(model.inputs_), len(OUTPUTS), *preset_sizes, 0.5)
    torch.manual_seed(0)
    model.net_ = SurrogateNet(model.arch_).eval()
    model.input_scaler_ = MinMaxScaler().fit(np.stack([np.zeros(13), np.ones(13)]))
    model.output_scaler_ = MinMaxScaler().fit(np.stack([np.zeros(6), np.ones(6)]))
    model.sample_rate_ = 100.0
    return model


def stats_ms(samples_ns: list[int]) -> dict[str, float]:
    a = np.asarray(samples_ns) / 1e6
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }


def tight(step, x_of, n: int, warm: int = 50) -> dict[str, float]:
    for i in range(warm):
        step(x_of(i))
    out = []
    for i in range(n):
        x = x_of(i)
        t0 = time.perf_counter_ns()
        step(x)
        out.append(time.perf_counter_ns() - t0)
    return stats_ms(out)


def paced(step, x_of, seconds: float, rate: float = 100.0) -> dict[str, float]:
    """One step per 1/rate s, sleeping in between, as a live 100 Hz loop does."""
    period = 1.0 / rate
    n = int(seconds * rate)
    out = []
    nxt = time.perf_counter() + period
    for i in range(n):
        x = x_of(i)
        t0 = time.perf_counter_ns()
        step(x)
        out.append(time.perf_counter_ns() - t0)
        delay = nxt - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        nxt += period
    return stats_ms(out)


def throughput(step, x, batch: int, seconds: float = 2.0) -> float:
    for _ in range(5):
        step(x)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step(x)
        n += 1
    return n * batch / (time.perf_counter() - t0)


class EagerLayers:
    """Torch eager: ``nn.LSTM``/``nn.GRU`` called with a one-step sequence and the state."""

    def __init__(self, net: SurrogateNet, batch: int) -> None:
        self.net = net
        a = net.arch
        self.state = (
            torch.zeros(1, batch, a.lstm_size),
            torch.zeros(1, batch, a.lstm_size),
            torch.zeros(1, batch, a.gru_size),
        )

    @torch.inference_mode()
    def __call__(self, x: np.ndarray) -> np.ndarray:
        y, self.state = self.net(torch.from_numpy(x)[:, None, :], self.state)
        return y[:, 0].numpy()


class EagerCells:
    """Torch eager: ``LSTMCell``/``GRUCell`` with the network's weights."""

    def __init__(self, net: SurrogateNet, batch: int) -> None:
        a = net.arch
        sd = net.state_dict()
        self.lstm = torch.nn.LSTMCell(a.n_inputs, a.lstm_size)
        self.gru = torch.nn.GRUCell(a.lstm_size, a.gru_size)
        for cell, pre in ((self.lstm, "lstm"), (self.gru, "gru")):
            for k in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                getattr(cell, k).data.copy_(sd[f"{pre}.{k}_l0"])
        self.head = net.head
        self.h1 = torch.zeros(batch, a.lstm_size)
        self.c1 = torch.zeros(batch, a.lstm_size)
        self.h2 = torch.zeros(batch, a.gru_size)

    @torch.inference_mode()
    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.h1, self.c1 = self.lstm(torch.from_numpy(x), (self.h1, self.c1))
        self.h2 = self.gru(self.h1, self.h2)
        return self.head(self.h2).numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="a trained model folder (default: random paper-size)")
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--steps", type=int, default=3000, help="timed steps at batch 1")
    ap.add_argument("--paced", type=float, default=5.0, help="seconds of the paced 100 Hz loop")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    torch.set_num_threads(1)
    model = load_model(args.model) if args.model else random_model()
    a = model.arch_
    rng = np.random.default_rng(0)
    k = len(model.features_)
    lo, hi = model.input_scaler_.data_min_[:k], model.input_scaler_.data_max_[:k]
    pool1 = lo + (hi - lo) * rng.random((512, 1, k))
    pool_b = lo + (hi - lo) * rng.random((8, args.batch, k))
    scaled1 = rng.random((512, 1, a.n_inputs)).astype(np.float32)
    scaled_b = rng.random((args.batch, a.n_inputs)).astype(np.float32)

    rows: dict[str, dict[str, float]] = {}

    def bench(name: str, make_step, inputs1, inputs_b) -> None:
        step1 = make_step(1)
        r = {
            f"tight_{key}": v
            for key, v in tight(step1, lambda i: inputs1[i % 512], args.steps).items()
        }
        if args.paced > 0:
            step1 = make_step(1)
            r |= {
                f"paced_{key}": v
                for key, v in paced(step1, lambda i: inputs1[i % 512], args.paced).items()
            }
        r["batch_steps_per_s"] = throughput(make_step(args.batch), inputs_b, args.batch)
        rows[name] = r

    bench("onnxruntime Stepper (1 thread)", lambda b: Stepper(model, b).update, pool1, pool_b[0])
    bench(
        "numpy reference Stepper",
        lambda b: Stepper(model, b, backend="numpy").update,
        pool1,
        pool_b[0],
    )
    bench(
        "torch eager nn.LSTM/nn.GRU, 1 step",
        lambda b: EagerLayers(model.net_, b),
        scaled1,
        scaled_b,
    )
    bench("torch eager LSTMCell/GRUCell", lambda b: EagerCells(model.net_, b), scaled1, scaled_b)

    info = {
        "model": args.model or "random weights",
        "sizes": f"LSTM {a.lstm_size}, GRU {a.gru_size}, {a.n_inputs} inputs",
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "onnxruntime": ort.__version__,
        "batch": args.batch,
        "results": rows,
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return
    print(
        f"surrogate step, {info['sizes']} ({info['model']}); {info['cpu']}, {info['cores']} cores"
    )
    print(f"torch {torch.__version__}, onnxruntime {ort.__version__}; one thread everywhere")
    cols = ("p50", "p99", "max", "paced p50", "p99", "max", f"batch {args.batch} steps/s")
    widths = (7, 7, 7, 9, 7, 7, 18)
    head = f"{'backend':38s} " + " ".join(f"{c:>{w}s}" for c, w in zip(cols, widths, strict=True))
    print(head)
    print("-" * len(head))
    keys = ("tight_p50_ms", "tight_p99_ms", "tight_max_ms", "paced_p50_ms", "paced_p99_ms")
    for name, r in rows.items():
        cells = [f"{r.get(key, float('nan')):{w}.3f}" for key, w in zip(keys, widths, strict=False)]
        cells.append(f"{r.get('paced_max_ms', float('nan')):7.3f}")
        cells.append(f"{r['batch_steps_per_s']:18,.0f}")
        print(f"{name:38s} " + " ".join(cells))
    print("latencies in ms per step at batch 1 (tight loop, then paced at 100 Hz)")


if __name__ == "__main__":
    main()
