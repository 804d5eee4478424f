"""Atomic file writes and output-folder checks (frame folders: optigeo.frames)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from optigeo.atomic import atomic_write_bytes  # noqa: F401  (re-exported for experiments)


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create `path` (and parents) if needed and check it can be written.

    Raises:
        PermissionError / NotADirectoryError naming the path.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"output path {str(path)!r} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PermissionError(f"cannot create output directory {str(path)!r}: {exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise PermissionError(f"output directory {str(path)!r} is not writable")
    return path


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())
