"""Atomic file writes: every artifact and checkpoint is written to ``path.tmp`` and renamed, so an
interrupted run never leaves a half-written file behind."""
from __future__ import annotations

import json
import os
from typing import Any


def atomic_write_bytes(path: str, data: bytes) -> str:
    """Write ``data`` to ``path`` atomically (tmp file + rename); creates the folder."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
    return path


def atomic_write_text(path: str, text: str) -> str:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_json(record: Any, path: str) -> str:
    """Atomic JSON write, indented."""
    return atomic_write_text(path, json.dumps(record, indent=2))
