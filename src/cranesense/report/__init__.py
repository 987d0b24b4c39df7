"""Figures of a run, after Wang et al. (2025), Figures 8-12."""

from cranesense.report.figures import PANEL_WHEELS, run_figure, save_run_figure

__all__ = ["PANEL_WHEELS", "run_figure", "save_run_figure"]
