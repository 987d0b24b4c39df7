"""The live page's plotting library: shipped with its licence, written into the page, packaged."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from cranesense.web import live

ROOT = Path(__file__).resolve().parents[2]


def test_page_carries_uplot_and_fetches_nothing():
    page = live.page().decode()
    assert "<!-- uPlot:" not in page  # both marks replaced
    assert "/*! https://github.com/leeoniya/uPlot (v1.6.32) */" in page
    assert ".u-legend" in page
    # no script or style from anywhere else
    assert "<script src" not in page and "<link" not in page and "https://cdn" not in page


def test_uplot_files_ship_as_package_data_with_their_licence():
    static = resources.files("cranesense.web.static") / "uplot"
    names = {p.name for p in static.iterdir()}
    assert {"uPlot.iife.min.js", "uPlot.min.css", "LICENSE", "README.md"} <= names
    assert "MIT License" in (static / "LICENSE").read_text()
    assert "1.6.32" in (static / "README.md").read_text()
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "web/static/uplot/*" in data["package-data"]["cranesense"]
