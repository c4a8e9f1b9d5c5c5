"""JSON output shared by every command: numpy arrays and scalars written as plain JSON, each
file written aside and renamed into place (:func:`vs_mujoco.outputs.atomic.atomic_file`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vs_mujoco.outputs.atomic import write_text

__all__ = ["json_default", "write_json"]


def json_default(o: object) -> object:
    """``json.dumps`` hook: arrays to lists, numpy scalars to Python numbers."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: Path, obj: object) -> None:
    """Write ``obj`` as indented JSON (numpy values allowed) with a final newline, atomically:
    the file is complete or not there (or still the previous one).

    Raises:
        StorageError: the disk is full or failing.
    """
    write_text(Path(path), json.dumps(obj, indent=2, default=json_default) + "\n")
