"""Data-model fusion: estimators that turn measured channels into the safety outputs."""

from cranesense.fusion.estimator import OUTPUTS, Estimator, NominalLoads

__all__ = ["OUTPUTS", "Estimator", "NominalLoads"]
