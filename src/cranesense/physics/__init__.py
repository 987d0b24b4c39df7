"""Reduced-order crane physics: wind, swing, trolley on its rails, integrators.

The compiled kernels are cached on disk. numba checks only each function's own file, so the
cache lives in a folder named after a digest of every source file here: editing any of them
starts a fresh cache instead of reusing kernels that inlined old code.
"""

import hashlib
import os
from pathlib import Path

import numba


def _cache_dir() -> str:
    sources = sorted(Path(__file__).parent.glob("*.py"))
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()[:16]
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "cranesense", "numba"
    )
    return os.path.join(base, digest)


numba.config.CACHE_DIR = _cache_dir()
