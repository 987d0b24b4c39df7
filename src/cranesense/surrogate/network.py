"""The paper's network (Table 4): inputs -> LSTM -> Dropout -> GRU -> linear head.

:class:`SurrogateNet` runs whole sequences (training, evaluation); :class:`StepNet` advances one
time step with the state passed in and out, written as plain matrix products so that it exports
to ONNX as a small graph and :func:`numpy_step` can mirror it exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

State = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""``(h_lstm, c_lstm, h_gru)``, each ``(1, batch, hidden)``."""


@dataclass(frozen=True)
class Architecture:
    """Layer sizes of the network."""

    n_inputs: int
    n_outputs: int
    lstm_size: int
    gru_size: int
    dropout: float


PRESETS: dict[str, dict[str, float]] = {
    "paper": {"lstm_size": 500, "gru_size": 250, "dropout": 0.5},
    # small enough to train in a few minutes on two cores; lighter dropout for so few units
    "fast": {"lstm_size": 64, "gru_size": 32, "dropout": 0.1},
}


class SurrogateNet(nn.Module):
    """LSTM(``lstm_size``) -> Dropout(``dropout``) -> GRU(``gru_size``) -> Linear(``n_outputs``)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.arch = arch
        self.lstm = nn.LSTM(arch.n_inputs, arch.lstm_size, batch_first=True)
        self.dropout = nn.Dropout(arch.dropout)
        self.gru = nn.GRU(arch.lstm_size, arch.gru_size, batch_first=True)
        self.head = nn.Linear(arch.gru_size, arch.n_outputs)

    def forward(self, x: torch.Tensor, state: State | None = None) -> tuple[torch.Tensor, State]:
        """``x (batch, time, n_inputs)`` -> ``(y (batch, time, n_outputs), state)``."""
        lstm_state = None if state is None else (state[0], state[1])
        gru_state = None if state is None else state[2]
        h, (h1, c1) = self.lstm(x, lstm_state)
        g, h2 = self.gru(self.dropout(h), gru_state)
        return self.head(g), (h1, c1, h2)

    @torch.no_grad()
    def sample(self, x: torch.Tensor, n_samples: int) -> torch.Tensor:
        """Monte-Carlo dropout: ``(n_samples, batch, time, n_outputs)`` with dropout active.

        The LSTM comes before the dropout, so it runs once and only the GRU is repeated.
        """
        h, _ = self.lstm(x)
        b = x.shape[0]
        rep = h.repeat(n_samples, 1, 1)
        rep = nn.functional.dropout(rep, self.arch.dropout, training=True)
        g, _ = self.gru(rep)
        return self.head(g).reshape(n_samples, b, x.shape[1], -1)


class StepNet(nn.Module):
    """One time step of a :class:`SurrogateNet` (inference: no dropout), state in, state out."""

    def __init__(self, net: SurrogateNet) -> None:
        super().__init__()
        p = {k: v.detach().clone() for k, v in net.state_dict().items()}
        self.w_ih1 = nn.Parameter(p["lstm.weight_ih_l0"].T.contiguous())
        self.w_hh1 = nn.Parameter(p["lstm.weight_hh_l0"].T.contiguous())
        self.b1 = nn.Parameter(p["lstm.bias_ih_l0"] + p["lstm.bias_hh_l0"])
        self.w_ih2 = nn.Parameter(p["gru.weight_ih_l0"].T.contiguous())
        self.w_hh2 = nn.Parameter(p["gru.weight_hh_l0"].T.contiguous())
        self.b_ih2 = nn.Parameter(p["gru.bias_ih_l0"].clone())
        self.b_hh2 = nn.Parameter(p["gru.bias_hh_l0"].clone())
        self.w_out = nn.Parameter(p["head.weight"].T.contiguous())
        self.b_out = nn.Parameter(p["head.bias"].clone())

    def forward(
        self, x: torch.Tensor, h1: torch.Tensor, c1: torch.Tensor, h2: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``x (batch, n_inputs)``, states ``(batch, hidden)`` -> ``y, h1, c1, h2``."""
        gates = x @ self.w_ih1 + h1 @ self.w_hh1 + self.b1
        i, f, g, o = gates.chunk(4, dim=1)
        c1 = torch.sigmoid(f) * c1 + torch.sigmoid(i) * torch.tanh(g)
        h1 = torch.sigmoid(o) * torch.tanh(c1)
        gi = h1 @ self.w_ih2 + self.b_ih2
        gh = h2 @ self.w_hh2 + self.b_hh2
        ir, iz, in_ = gi.chunk(3, dim=1)
        hr, hz, hn = gh.chunk(3, dim=1)
        r = torch.sigmoid(ir + hr)
        z = torch.sigmoid(iz + hz)
        n = torch.tanh(in_ + r * hn)
        h2 = (1.0 - z) * n + z * h2
        return h2 @ self.w_out + self.b_out, h1, c1, h2


def step_weights(net: SurrogateNet) -> dict[str, np.ndarray]:
    """The step model's matrices as float32 numpy arrays (see :func:`numpy_step`)."""
    step = StepNet(net)
    return {k: v.detach().numpy().astype(np.float32) for k, v in step.named_parameters()}


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # no overflow for large |x|


def numpy_step(
    w: dict[str, np.ndarray], x: np.ndarray, h1: np.ndarray, c1: np.ndarray, h2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reference step in numpy: the same arithmetic as :class:`StepNet`."""
    gates = x @ w["w_ih1"] + h1 @ w["w_hh1"] + w["b1"]
    i, f, g, o = np.split(gates, 4, axis=1)
    c1 = _sigmoid(f) * c1 + _sigmoid(i) * np.tanh(g)
    h1 = _sigmoid(o) * np.tanh(c1)
    gi = h1 @ w["w_ih2"] + w["b_ih2"]
    gh = h2 @ w["w_hh2"] + w["b_hh2"]
    ir, iz, in_ = np.split(gi, 3, axis=1)
    hr, hz, hn = np.split(gh, 3, axis=1)
    r = _sigmoid(ir + hr)
    z = _sigmoid(iz + hz)
    n = np.tanh(in_ + r * hn)
    h2 = (1.0 - z) * n + z * h2
    return h2 @ w["w_out"] + w["b_out"], h1, c1, h2
