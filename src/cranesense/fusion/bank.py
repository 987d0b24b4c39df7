"""Data-model fusion for many cranes at once: the service's fusing estimator.

Each crane has its own :class:`~cranesense.fusion.loop.Fusion` (filters, physics correction,
verification, drift detection, its own retraining and model swaps), but the surrogate steps are
batched: every crane's :meth:`~cranesense.fusion.loop.Fusion.prepare` gives its inputs, the
cranes that run the same model share one ONNX Runtime call, and
:meth:`~cranesense.fusion.loop.Fusion.complete` finishes each. A crane whose model was retrained
joins that model's batch. SI units.

Moves: the loop restarts its filters and the surrogate's state at the start of a move (the crane
at rest). A stream that carries the PLC's ``move_number`` channel marks each start; without it
a crane's stream is one move from its first sample (or since it was last stale).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cranesense.fusion.estimator import OUTPUTS
from cranesense.fusion.loop import Estimate, Event, Fusion, FusionConfig
from cranesense.fusion.plant import Sample
from cranesense.fusion.surrogate_estimator import SurrogateEstimator
from cranesense.spec import CraneSpec
from cranesense.surrogate import SurrogateRegressor

MOVE_CHANNEL = "move_number"
"""The PLC's move counter: it changes when a drive starts from standstill."""


@dataclass(frozen=True)
class Fused:
    """One crane's fused step, as the service judges it.

    Attributes
    ----------
    outputs
        The six outputs in :data:`~cranesense.fusion.estimator.OUTPUTS` order: fused wheel
        loads [N], lateral offset and lift [m].
    estimate
        The loop's full answer (surrogate and physics parts, window error, flags).
    events
        What the loop did in this step (drift, retraining, swap), oldest first.
    model_version
        The crane's model version (1: the one it started with, +1 per accepted swap).
    drift_detected, retraining
        The loop's state after this step.
    """

    outputs: np.ndarray
    estimate: Estimate
    events: tuple[Event, ...]
    model_version: int
    drift_detected: bool
    retraining: bool


class FusionBank:
    """The :class:`~cranesense.fusion.Estimator` shape with data-model fusion per crane.

    Parameters
    ----------
    model
        The fitted surrogate every crane starts with.
    crane
        The crane spec the model knows.
    config
        The loops' tuning (:class:`~cranesense.fusion.loop.FusionConfig`).
    history
        Per-run ``(inputs, outputs)`` of the historical training set, for retraining.
    """

    def __init__(
        self,
        model: SurrogateRegressor,
        crane: CraneSpec,
        config: FusionConfig | None = None,
        history: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
    ) -> None:
        self.model = model
        self.crane = crane
        self.config = config
        self.history = history
        self._base = SurrogateEstimator(model)
        self._steppers: dict[int, tuple[SurrogateRegressor, SurrogateEstimator]] = {
            id(model): (model, self._base)
        }
        self._loops: dict[int, Fusion] = {}
        self._moves: dict[int, float] = {}
        self._seen: dict[int, int] = {}
        self._where: dict[int, int] = {}

    # -- the Estimator shape --------------------------------------------------------------
    @property
    def features(self) -> tuple[str, ...]:
        return self._base.features

    @property
    def outputs(self) -> tuple[str, ...]:
        return OUTPUTS

    @property
    def sample_rate(self) -> float:
        return self._base.sample_rate

    @property
    def version(self) -> int:
        """The starting model's number (a crane's swaps count in its own ``model_version``)."""
        return self._base.version

    @property
    def cranes(self) -> Mapping[int, Fusion]:
        """Each crane's loop (read-only view)."""
        return dict(self._loops)

    def forget(self, key: int) -> None:
        """A crane went stale: its next sample starts a new move."""
        self._moves.pop(key, None)
        self._seen[key] = 0

    def close(self) -> None:
        """Stop every crane's background retraining."""
        for loop in self._loops.values():
            loop.close()

    # -- fusion ---------------------------------------------------------------------------
    def _loop(self, key: int) -> Fusion:
        loop = self._loops.get(key)
        if loop is None:
            loop = self._loops[key] = Fusion(self.model, self.crane, self.config, self.history)
            self._seen[key] = 0
        return loop

    def _stepper(self, model: SurrogateRegressor) -> SurrogateEstimator:
        entry = self._steppers.get(id(model))
        if entry is None or entry[0] is not model:
            entry = self._steppers[id(model)] = (model, SurrogateEstimator(model))
        return entry[1]

    def fuse(self, keys: Sequence[int], samples: Sequence[Sample]) -> list[Fused]:
        """One model step for the cranes ``keys``.

        ``samples[i]`` holds crane ``keys[i]``'s readings since its previous step (SI, the
        ``move_number`` channel among them if the stream has it), the step's sensor time and
        the hoisted mass the crane reports; its ``new_move`` is or-ed with what the move
        counter says.
        """
        prepared: list[tuple[int, Fusion, int, np.ndarray | None, bool]] = []
        for key, given in zip(keys, samples, strict=True):
            loop = self._loop(key)
            move = given.readings.get(MOVE_CHANNEL, ())
            new_move = given.new_move or self._seen[key] == 0
            if move:
                number = float(move[-1])
                new_move = new_move or number != self._moves.get(key)
                self._moves[key] = number
            sample = Sample(
                given.time,
                {c: v for c, v in given.readings.items() if c != MOVE_CHANNEL},
                given.payload_mass,
                new_move,
            )
            n_events = len(loop.events)
            x, restart = loop.prepare(sample)
            self._seen[key] += 1
            prepared.append((key, loop, n_events, x, restart))
        groups: dict[int, list[int]] = {}
        for i, (key, loop, _, x, restart) in enumerate(prepared):
            stepper = self._stepper(loop.model)
            old = self._where.get(key)
            if old is not None and old != id(loop.model) and old in self._steppers:
                self._steppers[old][1].forget(key)
            self._where[key] = id(loop.model)
            if restart:
                stepper.forget(key)
            if x is not None:
                groups.setdefault(id(loop.model), []).append(i)
        y: dict[int, np.ndarray] = {}
        for mid, rows in groups.items():
            stepper = self._steppers[mid][1]
            out = stepper.step(
                [prepared[i][0] for i in rows], np.array([prepared[i][3] for i in rows])
            )
            cols = [stepper.outputs.index(name) for name in OUTPUTS]
            for i, row in zip(rows, out[:, cols], strict=True):
                y[i] = row
        self._drop_unused()
        result = []
        for i, (_, loop, n_events, _, _) in enumerate(prepared):
            est = loop.complete(y.get(i))
            outputs = np.array(
                [*est.wheel_loads, est.lateral_offset, est.vertical_lift], dtype=float
            )
            result.append(
                Fused(
                    outputs,
                    est,
                    tuple(loop.events[n_events:]),
                    est.model_version,
                    loop.drift_detected,
                    loop.retraining,
                )
            )
        return result

    def _drop_unused(self) -> None:
        used = set(self._where.values()) | {id(self.model)}
        for mid in [m for m in self._steppers if m not in used]:
            del self._steppers[mid]
