"""Parameter fields written once: default, unit, meaning and range on the field itself.

Every runtime parameter dataclass of the project (the learning options here, the plant,
vehicle, tyre, payload and camera parameters of sim/robots/params.py, the law options of
ilc/laws.py) declares its fields with `param`; those dataclasses ARE the sections of a
scenario file (sim/scenario/config.py reads the types, defaults and `doc` of these fields, and the
key table `jetracer-ilc run --keys` is generated from them). `check_ranges` applies the
declared ranges in `__post_init__`, so a value is checked in one place whichever way the
object is made (a scenario file, the Python API, a test).

A field may also carry a `Bound`: the physical range a scenario may ask for (wide; it exists
so that a typo of a few orders of magnitude is an error, not hours of computing or an
overflow in the middle of a run). The scenario reader applies it (`check_bound`) to every
value a scenario file or `--set` gives; docs/reliability.md lists them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ilc.errors import JetracerError


@dataclass(frozen=True)
class Bound:
    """lo <= value <= hi (the field's unit) for a value a scenario gives, and why that range.
    `says`: the rule in words where [lo, hi] alone would misstate it ("must be 2 or 3" for
    an integer choice, "must be shorter than the trial" where hi is the longest trial)."""

    lo: float
    hi: float
    why: str
    says: str = ""


#: s, the longest trial a scenario may ask for (reference.duration and reference.run_up each)
LONGEST_TRIAL = 3600.0
#: a time that the trial's own length bounds (a latency, a phase lead): refused beyond the
#: longest trial here, and against the trial's length where the scenario is resolved
SHORTER_THAN_TRIAL = Bound(
    -math.inf,  # the lower side is each such field's own range (ge=0 or gt=0)
    LONGEST_TRIAL,
    f"s: checked against the trial's length; no trial is longer than {LONGEST_TRIAL:g} s",
    says="must be shorter than the trial",
)


def param(
    default: Any,
    unit: str,
    doc: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    choices: tuple[str, ...] | None = None,
    bound: Bound | None = None,
    internal: bool = False,
) -> Any:
    """A dataclass field with its unit ("" for none), meaning (with its source) and range:
    gt / ge / lt bounds for numbers (None values are not checked), choices for strings,
    `bound` the physical range a scenario may ask for (each entry of a list is checked).
    `internal`: not a scenario key (a setting of the Python API only)."""
    meta = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "lt": lt, "choices": choices}
    if bound is not None:
        meta["bound"] = bound
    if internal:
        meta["internal"] = True
    if isinstance(default, list | dict):
        raise TypeError("mutable default")  # a bug in a declaration
    return field(default=default, metadata=meta)


def check_ranges(obj: Any, section: str) -> None:
    """Raise JetracerError "<section>.<key> must be ..." for the first field of `obj` outside
    its declared range (finite numbers only; None is 'not given' and passes)."""
    for f in dataclasses.fields(obj):
        meta = f.metadata
        if "unit" not in meta:
            continue
        value = getattr(obj, f.name)
        if value is None:
            continue
        where = f"{section}.{f.name}"
        choices = meta.get("choices")
        if choices is not None:
            if value not in choices:
                raise JetracerError(
                    f"{where} {value!r} is unknown; use one of {', '.join(choices)}"
                )
            continue
        bounds = [(meta.get(k), k) for k in ("gt", "ge", "lt")]
        if all(b is None for b, _ in bounds):
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise JetracerError(f"{where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise JetracerError(f"{where} must be a finite number, got {value!r}")
        gt, ge, lt = (b for b, _ in bounds)
        if gt is not None and not value > gt:
            raise JetracerError(f"{where} must be > {gt:g}, got {value}")
        if ge is not None and not value >= ge:
            raise JetracerError(f"{where} must be >= {ge:g}, got {value}")
        if lt is not None and not value < lt:
            lo = f"[{ge:g}, " if ge is not None else (f"({gt:g}, " if gt is not None else None)
            if lo is not None:
                raise JetracerError(f"{where} must lie in {lo}{lt:g}), got {value}")
            raise JetracerError(f"{where} must be < {lt:g}, got {value}")


def bound_of(cls: type, name: str) -> Bound | None:
    """The Bound declared on field `name` of dataclass `cls` (None if it has none)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return f.metadata.get("bound")


def check_bound(where: str, value: Any, bound: Bound | None) -> None:
    """Refuse a number (or each number of a list, or of a list of lists: a matrix) outside
    `bound`: "<where> must lie in [lo, hi] (why), got v" (where[i] / where[i][j] for an
    entry)."""
    if bound is None or value is None or isinstance(value, bool):
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            check_bound(f"{where}[{i}]", v, bound)
        return
    if not isinstance(value, int | float):
        return
    if not bound.lo <= value <= bound.hi:
        rule = bound.says or f"must lie in [{bound.lo:g}, {bound.hi:g}]"
        raise JetracerError(f"{where} {rule} ({bound.why}), got {value!r}")
