"""Run files: named float64 columns plus string metadata in one Parquet file.

Generic on purpose: this package knows nothing about cranes; what the columns and the
metadata mean is decided by the caller (see :mod:`cranesense.cli.runfile`).
"""

from cranesense.store.runs import FORMAT_KEY, FORMAT_VERSION, RunFileError, read_run, write_run

__all__ = ["FORMAT_KEY", "FORMAT_VERSION", "RunFileError", "read_run", "write_run"]
