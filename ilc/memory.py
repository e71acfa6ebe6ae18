"""What a learning law remembers between trials, as plain named arrays.

A law's memory (`LearningLaw.memory()`) is a flat mapping of dotted names to numpy arrays
(`Memory`), so it can be written to an .npz file, hashed, and given back to a freshly built
law (`LearningLaw.restore`) that then continues as the original would. Dataclasses (a lag
model, options) are stored field by field (`pack`) and rebuilt on the restoring law's own
instance (`unpack_onto`): a dataclass that gains a field still round-trips (a memory
written before the field existed leaves it at the instance's value).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ilc.errors import JetracerError

Memory = dict[str, np.ndarray]


def pack(prefix: str, value: Any) -> Memory:
    """`value` as named arrays under `prefix`: a dataclass field by field (recursively), an
    array, a number, a string or a sequence of numbers as one array; None as nothing."""
    if value is None:
        return {}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: Memory = {}
        for f in dataclasses.fields(value):
            if f.init and not f.name.startswith("_"):
                out.update(pack(f"{prefix}.{f.name}", getattr(value, f.name)))
        return out
    arr = np.asarray(value)
    if arr.dtype == object:
        raise TypeError(f"memory {prefix}: cannot store a {type(value).__name__}")
    return {prefix: arr.copy()}


def _like(template: Any, arr: np.ndarray, name: str) -> Any:
    """The stored array as the type of the template value it replaces."""
    if isinstance(template, bool):
        return bool(arr)
    if isinstance(template, int):
        return int(arr)
    if isinstance(template, float):
        return float(arr)
    if isinstance(template, str):
        return str(arr)
    if isinstance(template, tuple):
        return tuple(arr.tolist())
    if template is None or isinstance(template, np.ndarray):
        return np.array(arr)
    raise TypeError(f"memory {name}: cannot restore a {type(template).__name__}")


def unpack_onto(template: Any, memory: Mapping[str, np.ndarray], prefix: str) -> Any:
    """The dataclass instance `template` with every field stored under `prefix` replaced
    by its stored value (nested dataclasses likewise); fields not stored keep theirs."""
    changes = {}
    for f in dataclasses.fields(template):
        if not f.init or f.name.startswith("_"):
            continue
        name, current = f"{prefix}.{f.name}", getattr(template, f.name)
        if dataclasses.is_dataclass(current):
            changes[f.name] = unpack_onto(current, memory, name)
        elif name in memory:
            changes[f.name] = _like(current, memory[name], name)
    return dataclasses.replace(template, **changes)


def unpack(memory: Mapping[str, np.ndarray], prefix: str) -> Memory:
    """The entries under `prefix` (names without it)."""
    head = prefix + "."
    return {k[len(head) :]: v for k, v in memory.items() if k.startswith(head)}


def digest(memory: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over every entry's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(memory):
        a = np.ascontiguousarray(memory[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def refuse_foreign(law_name: str, memory: Mapping[str, np.ndarray], own: tuple[str, ...]) -> None:
    """A memory with entries the law does not keep is another law's: JetracerError."""
    bad = sorted(k for k in memory if not any(k == o or k.startswith(o + ".") for o in own))
    if bad:
        raise JetracerError(
            f"the saved state holds {bad[0]!r}, which law '{law_name}' does not keep; it was "
            "written for another law"
        )
