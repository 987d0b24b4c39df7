"""Writing and reading run files (Parquet via pyarrow).

A run file holds one float64 column per channel, in the order given, and string metadata in
the Parquet schema metadata. A marker key, :data:`FORMAT_KEY`, tells a run file from any
other Parquet file; :func:`read_run` hands back the metadata without it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

FORMAT_KEY = "cranesense.run_format"
"""Schema-metadata key that marks a run file; its value is :data:`FORMAT_VERSION`."""
FORMAT_VERSION = "1"


class RunFileError(ValueError):
    """A run file that is missing, unreadable or not a cranesense run; one-line message."""


def write_run(
    path: str | os.PathLike[str],
    channels: Mapping[str, np.ndarray],
    metadata: Mapping[str, str],
) -> Path:
    """Write a run file atomically.

    Parameters
    ----------
    path : path-like
        Target file; its folder must exist. An existing file is replaced.
    channels : Mapping[str, np.ndarray]
        Column name -> 1-D array, all of one length; stored as float64 in this order.
    metadata : Mapping[str, str]
        String key -> string value, stored in the schema metadata.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    ValueError
        On no channels, a non-1-D or non-numeric channel, unequal lengths, non-string
        metadata or the reserved key :data:`FORMAT_KEY`.
    RunFileError
        When the file cannot be written (missing folder, no permission, ...).

    Notes
    -----
    The table goes to a temporary file in the target's folder, is flushed to disk and then
    moved over the target with :func:`os.replace`, so a crash leaves either the old file or
    the new one, never half a file.
    """
    target = Path(path)
    table = _table(channels, metadata)
    folder = target.parent
    if not folder.is_dir():
        raise RunFileError(f"{target}: cannot write, folder {str(folder)!r} does not exist")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise RunFileError(f"{target}: cannot write: {exc.strerror or exc}") from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            # mkstemp makes the file private (0600): give it the old file's mode or rw-r--r--
            os.fchmod(fh.fileno(), target.stat().st_mode & 0o777 if target.exists() else 0o644)
            pq.write_table(table, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        raise RunFileError(f"{target}: cannot write: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return target


def read_run(path: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a run file written by :func:`write_run`.

    Parameters
    ----------
    path : path-like
        The run file.

    Returns
    -------
    channels : dict[str, np.ndarray]
        Column name -> float64 array, in file order.
    metadata : dict[str, str]
        The metadata as written (without :data:`FORMAT_KEY`).

    Raises
    ------
    RunFileError
        If the file is missing, not Parquet, not a run file or of an unknown format version.
    """
    source = Path(path)
    if not source.exists():
        raise RunFileError(f"{source}: no such file")
    if source.is_dir():
        raise RunFileError(f"{source}: is a directory, not a run file")
    try:
        table = pq.read_table(source)
    except (pa.ArrowException, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunFileError(f"{source}: not a readable Parquet run file ({first})") from None
    raw = table.schema.metadata or {}
    metadata = {k.decode("utf-8", "replace"): v.decode("utf-8", "replace") for k, v in raw.items()}
    version = metadata.pop(FORMAT_KEY, None)
    if version is None:
        raise RunFileError(f"{source}: not a cranesense run file (no {FORMAT_KEY!r} marker)")
    if version != FORMAT_VERSION:
        raise RunFileError(
            f"{source}: run format {version!r} is not supported (expected {FORMAT_VERSION!r})"
        )
    for key in [k for k in metadata if k.startswith("ARROW:")]:
        del metadata[key]
    channels: dict[str, np.ndarray] = {}
    for field, column in zip(table.schema, table.columns, strict=True):
        if field.type != pa.float64():
            raise RunFileError(
                f"{source}: column {field.name!r} is {field.type}, a run file holds float64"
            )
        channels[field.name] = column.to_numpy().astype(np.float64, copy=False)
    return channels, metadata


def _table(channels: Mapping[str, np.ndarray], metadata: Mapping[str, str]) -> pa.Table:
    if not channels:
        raise ValueError("a run needs at least one channel")
    arrays, length = [], None
    for name, values in channels.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"channel names must be non-empty strings, got {name!r}")
        try:
            arr = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"channel {name!r} is not numeric: {exc}") from None
        if arr.ndim != 1:
            raise ValueError(f"channel {name!r} must be 1-D, got shape {arr.shape}")
        if length is None:
            length = arr.shape[0]
        elif arr.shape[0] != length:
            raise ValueError(
                f"channel {name!r} has {arr.shape[0]} samples, the first one has {length}"
            )
        arrays.append(pa.array(arr, type=pa.float64()))
    meta: dict[bytes, bytes] = {}
    for key, value in metadata.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(f"metadata must map str to str, got {key!r}: {type(value).__name__}")
        if key == FORMAT_KEY or key.startswith("ARROW:"):
            raise ValueError(f"metadata key {key!r} is reserved")
        meta[key.encode()] = value.encode()
    meta[FORMAT_KEY.encode()] = FORMAT_VERSION.encode()
    schema = pa.schema([pa.field(n, pa.float64()) for n in channels], metadata=meta)
    return pa.Table.from_arrays(arrays, schema=schema)
