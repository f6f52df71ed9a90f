"""Atomic result writing: nothing half-written is ever left behind.

Every writer renders into a temporary file in the destination folder and then
``os.replace``s it, which is atomic on POSIX.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np


class OutputError(ValueError):
    """An output folder or file that cannot be written."""


def prepare_output_dir(path: str | Path) -> Path:
    """Create ``path`` if needed and check that it is writable."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out: {str(out)!r} is a file, not a folder (allowed: a folder, new or existing)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"--out: cannot create folder {str(out)!r}: {err.strerror}") from None
    if not out.is_dir() or not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(f"--out: folder {str(out)!r} is not writable")
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def ordinary_mode(path: str | Path) -> None:
    """Give a temporary file (mkstemp makes 0600) the mode of an ordinary file under the umask,
    before it is renamed into place as a result."""
    os.chmod(path, 0o666 & ~_umask())


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        ordinary_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode())


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray) or hasattr(obj, "__array__") and not isinstance(obj, (str, bytes)):
        arr = np.asarray(obj)
        return _jsonable(arr.tolist()) if arr.ndim else _jsonable(arr.item())
    if isinstance(obj, (np.floating, float)):
        val = float(obj)
        return val if math.isfinite(val) else None  # JSON has no NaN; None says "not available"
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def to_json(obj, indent: int | None = 2) -> str:
    return json.dumps(_jsonable(obj), indent=indent, allow_nan=False)


def write_json_atomic(path: str | Path, obj) -> Path:
    return write_text_atomic(path, to_json(obj) + "\n")


def write_csv_atomic(path: str | Path, header: Sequence[str], rows: Iterable[Sequence]) -> Path:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row])
    return write_text_atomic(path, buf.getvalue())


def save_figure_atomic(fig, path: str | Path, dpi: int = 150) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", dpi=dpi, bbox_inches="tight")
    return write_bytes_atomic(path, buf.getvalue())
