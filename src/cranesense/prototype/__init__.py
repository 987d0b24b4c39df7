"""The high-fidelity digital prototype on MuJoCo (DESIGN.md section 5).

A multibody model generated from the crane spec (:mod:`~cranesense.prototype.mjcf`), calibrated
to the spec's wheel and flange stiffness (:mod:`~cranesense.prototype.model`), driven by the same
scenario inputs and gusts as the reduced-order model and producing its channels
(:mod:`~cranesense.prototype.simulation`), so that either can feed the design of experiments and
each checks the other (:mod:`~cranesense.prototype.crosscheck`, ``docs/validation.md``). On a
crane with a portal the gantry is the portal (:mod:`~cranesense.prototype.portal`).
"""

from cranesense.prototype.liftoff import lifted, liftoff_times
from cranesense.prototype.mjcf import generate_mjcf
from cranesense.prototype.model import PrototypeModel
from cranesense.prototype.options import PrototypeOptions
from cranesense.prototype.simulation import run_models, simulate, simulate_batch

__all__ = [
    "PrototypeModel",
    "PrototypeOptions",
    "generate_mjcf",
    "lifted",
    "liftoff_times",
    "run_models",
    "simulate",
    "simulate_batch",
]
