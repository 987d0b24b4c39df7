"""Small, short designs: a dataset of a dozen 2 s runs sampled at 10 Hz."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cranesense.doe.designs import Design, make_design
from cranesense.doe.runner import RunOptions
from cranesense.spec import CraneSpec

SHORT = RunOptions(duration=2.0, output_rate=10.0)


@pytest.fixture(scope="session")
def small_design(crane: CraneSpec) -> Design:
    return make_design("lhs", crane, runs=12, seed=7)


def dataset_files(folder: Path) -> dict[str, bytes]:
    """Every file of a dataset folder, the manifest without its time and executor."""
    files = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            files[str(path.relative_to(folder))] = path.read_bytes()
    manifest = json.loads(files.pop("manifest.json"))
    manifest.pop("created")
    manifest.pop("generation")
    files["manifest.json"] = json.dumps(manifest, sort_keys=True).encode()
    return files
