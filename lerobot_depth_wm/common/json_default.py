"""`json.dumps(..., default=json_default)`: numpy scalars and arrays, and paths, as plain JSON values."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")
