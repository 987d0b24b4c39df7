"""ONNX export of the step model: ``(x, h1, c1, h2) -> (y, h1, c1, h2)``, batch dimension free.

Inputs and outputs are in the network's scaled units; :class:`~cranesense.surrogate.Stepper`
does the feature encoding and the min-max scaling around it.
"""

from __future__ import annotations

import io
import warnings

import torch

from cranesense.surrogate.network import StepNet, SurrogateNet

INPUT_NAMES = ("x", "h1", "c1", "h2")
OUTPUT_NAMES = ("y", "h1_out", "c1_out", "h2_out")
OPSET = 17


def export_onnx(net: SurrogateNet) -> bytes:
    """The step model of ``net`` as a serialized ONNX model."""
    step = StepNet(net).eval()
    a = net.arch
    args = (
        torch.zeros(1, a.n_inputs),
        torch.zeros(1, a.lstm_size),
        torch.zeros(1, a.lstm_size),
        torch.zeros(1, a.gru_size),
    )
    buf = io.BytesIO()
    with warnings.catch_warnings():
        # the TorchScript exporter is deprecated but needs no onnxscript; the graph is tiny
        warnings.simplefilter("ignore")
        torch.onnx.export(
            step,
            args,
            buf,
            dynamo=False,
            input_names=list(INPUT_NAMES),
            output_names=list(OUTPUT_NAMES),
            dynamic_axes={n: {0: "batch"} for n in (*INPUT_NAMES, *OUTPUT_NAMES)},
            opset_version=OPSET,
        )
    return buf.getvalue()
