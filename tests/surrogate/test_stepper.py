"""Streaming: the ONNX step, the numpy reference step and the full-sequence network agree."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cranesense.surrogate import Stepper
from cranesense.surrogate.network import StepNet
from tests.surrogate.conftest import random_inputs
from tests.tolerances import assert_float32_close


def _stream(stepper, x):
    """Feed ``x (n_cranes, steps, k)`` step by step -> ``(n_cranes, steps, 6)``."""
    return np.stack([stepper.update(x[:, t]) for t in range(x.shape[1])], axis=1)


def test_onnx_reference_and_sequence_agree(tiny_model):
    x = random_inputs(tiny_model, 3, 60, seed=2)
    full = np.stack(tiny_model.predict(list(x)))
    onnx_y = _stream(Stepper(tiny_model, n_cranes=3), x)
    ref_y = _stream(Stepper(tiny_model, n_cranes=3, backend="numpy"), x)
    scale = tiny_model.output_scaler_.scale_  # compare in the network's units
    assert np.max(np.abs((onnx_y - ref_y) * scale)) < 1e-5
    assert np.max(np.abs((onnx_y - full) * scale)) < 1e-5
    # and the outputs move: agreement is not between constants
    assert np.ptp(full[..., 0]) * scale[0] > 1e-3


def test_step_module_matches_torch_recurrent_layers(tiny_model):
    net = tiny_model.net_
    step = StepNet(net)
    x = torch.rand(2, 15, net.arch.n_inputs)
    full, _ = net(x)
    h1 = c1 = torch.zeros(2, net.arch.lstm_size)
    h2 = torch.zeros(2, net.arch.gru_size)
    ys = []
    with torch.no_grad():
        for t in range(15):
            y, h1, c1, h2 = step(x[:, t], h1, c1, h2)
            ys.append(y)
    torch.testing.assert_close(torch.stack(ys, dim=1), full.detach(), atol=1e-6, rtol=1e-5)


def test_each_crane_keeps_its_own_state(tiny_model):
    x = random_inputs(tiny_model, 2, 20, seed=5)
    both = _stream(Stepper(tiny_model, n_cranes=2), x)
    alone = _stream(Stepper(tiny_model, n_cranes=1), x[1:])
    # a row of a batch of two need not round as the same row alone (float32 kernels)
    assert_float32_close(both[1], alone[0])
    assert not np.allclose(both[0], both[1])


def test_reset_one_crane_and_read_only_properties(tiny_model):
    st = Stepper(tiny_model, n_cranes=2, backend="numpy")
    x = random_inputs(tiny_model, 2, 5, seed=1)
    first = st.update(x[:, 0])
    for t in range(1, 5):
        st.update(x[:, t])
    assert st.n_steps == 5
    st.reset(0)
    h1, _, _ = st.state
    assert np.all(h1[0] == 0) and np.any(h1[1] != 0)
    again = st.update(x[:, 0])
    assert_float32_close(again[0], first[0])
    assert st.features == tiny_model.features_ and st.outputs == tiny_model.outputs_
    with pytest.raises(AttributeError):
        st.n_cranes = 3  # type: ignore[misc]


def test_single_crane_takes_a_flat_vector(tiny_model):
    st = Stepper(tiny_model)
    y = st.update(random_inputs(tiny_model, 1, 1)[0, 0])
    assert y.shape == (6,)


def test_bad_inputs_are_refused_and_leave_the_state(tiny_model):
    st = Stepper(tiny_model, n_cranes=2)
    x = random_inputs(tiny_model, 2, 2)
    st.update(x[:, 0])
    before = st.state
    with pytest.raises(ValueError, match=r"expected input shape \(2, 12\)"):
        st.update(x[0, 0])
    bad = x[:, 1].copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite input in wind_speed"):
        st.update(bad)
    assert all(np.array_equal(a, b) for a, b in zip(before, st.state, strict=True))
    with pytest.raises(ValueError, match="unknown backend"):
        Stepper(tiny_model, backend="tensorrt")
