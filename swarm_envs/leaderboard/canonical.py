"""Canonical JSON: the identity hashes of configs and suites, and strict JSON for records.

``canonical`` turns configuration objects into plain JSON data deterministically (so
that a hash does not depend on dict order, numpy types or the process), ``digest`` hashes
that, and ``json_safe`` makes an episode's results strict JSON (non-finite floats become
``null``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def canonical(obj: Any) -> Any:
    """``obj`` as plain JSON data, deterministically (dataclasses as dicts, arrays and
    tuples as lists, numpy scalars as Python scalars, non-finite floats as their repr)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, np.ndarray):
        return canonical(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    return obj


def digest(obj: Any, length: int = 12) -> str:
    """The first ``length`` hex digits of the SHA-256 of ``obj``'s canonical JSON."""
    text = json.dumps(canonical(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def json_safe(value: Any) -> Any:
    """Non-finite floats become None (strict JSON); numpy scalars Python scalars."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
