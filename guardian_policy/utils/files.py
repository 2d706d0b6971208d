"""Reading the package's own files (JSON records, hashes) with errors that name the file.

A damaged file must fail with its path in the message, not with a bare parser error that
leaves the user guessing which of a run folder's files broke.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes, read in ``chunk``-byte blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def read_json(path: str | Path, *, kind: type | None = dict) -> Any:
    """The JSON value in ``path``.

    Args:
        path: the file.
        kind: the type the top-level value must have (None: any).

    Raises:
        FileNotFoundError: no such file (naming it).
        ValueError: not UTF-8 JSON, or not a ``kind`` (naming the file, the parser's line
            and column, or the type found).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist or is not a file.")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as err:
        raise ValueError(f"{path} must be UTF-8 JSON. Got undecodable bytes at offset {err.start}.") from err
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} must be valid JSON. Got {err.msg} at line {err.lineno}, "
                         f"column {err.colno}.") from err
    if kind is not None and not isinstance(data, kind):
        raise ValueError(f"{path} must hold a JSON {_json_name(kind)}. Got a {_json_name(type(data))}.")
    return data


def read_json_lines(path: str | Path) -> list[dict[str, Any]]:
    """The JSON objects of a ``.jsonl`` file, one per non-blank line.

    Raises:
        ValueError: a line that is not a JSON object, naming the file and the line number.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist or is not a file.")
    out = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            value = json.loads(line)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} line {n} must be valid JSON. Got {err.msg} at column {err.colno}.") from err
        if not isinstance(value, dict):
            raise ValueError(f"{path} line {n} must be a JSON object. Got a {_json_name(type(value))}.")
        out.append(value)
    return out


def _json_name(kind: type) -> str:
    return {dict: "object", list: "array", str: "string", int: "number", float: "number",
            bool: "boolean", type(None): "null"}.get(kind, kind.__name__)


def fsync_path(path: str | Path) -> None:
    """Flush a file or a folder (its entries: a rename into it) to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a synced temporary file and ``os.replace``, then sync
    the folder, so that a kill or a power cut leaves either the old file or the new one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_path(path.parent)
    return path


def write_json(path: str | Path, obj: Any, *, default: Any = None) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically (:func:`atomic_write_text`);
    ``default`` as :func:`json.dumps` takes it, for values JSON has no form for."""
    return atomic_write_text(path, json.dumps(obj, indent=2, default=default) + "\n")
