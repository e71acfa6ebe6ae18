"""The bounds a user is promised, read from the user's reference (docs/reliability.md,
"## Bounds"), not from the code's own `sim.scenario.config.bounds_table()`: the fuzz and property
tests draw inside them and judge a scenario the reader accepted against them.

`DOC_BOUNDS` maps a key pattern (fnmatch, dotted as in `--set`; list entries under
`plant.patches[]`) to a `DocBound`. `check(scenario_dict)` asserts every documented value of
an accepted scenario lies inside; `flatten` gives the dotted view of a scenario."""

from __future__ import annotations

import fnmatch
import math
import re
from dataclasses import dataclass
from pathlib import Path

DOC = Path(__file__).resolve().parent.parent / "docs" / "reliability.md"


@dataclass(frozen=True)
class DocBound:
    """lo/hi (None: not a number in the doc), open ends, allowed values (`2 or 3`),
    `every` (the bound holds for every entry of a list) and `below_duration` (< the trial's
    duration, run-up included)."""

    lo: float | int | None = None
    hi: float | int | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[float, ...] | None = None
    every: bool = False
    below_duration: bool = False

    def holds(self, x: float) -> bool:
        if self.choices is not None:
            return x in self.choices
        if self.lo is not None and (x < self.lo or (self.lo_open and x == self.lo)):
            return False
        return not (self.hi is not None and (x > self.hi or (self.hi_open and x == self.hi)))


_NUM = r"-?[0-9][0-9.e+\-]*(?:\s*\^\s*[0-9]+(?:\s*-\s*[0-9]+)?)?"
_INTERVAL = re.compile(rf"([\[(])\s*({_NUM})[^,\])]*,\s*({_NUM}|Nyquist)[^\])]*([\])])")


def _number(text: str) -> float | int:
    """'0.001', '1e6' -> float; '2^63 - 1', '10' -> int (exact)."""
    text = text.replace(" ", "")
    m = re.fullmatch(r"(-?[0-9]+)\^([0-9]+)(?:-([0-9]+))?", text)
    if m:
        return int(m.group(1)) ** int(m.group(2)) - int(m.group(3) or 0)
    return int(text) if re.fullmatch(r"-?[0-9]+", text) else float(text)


def _keys(cell: str) -> list[str]:
    """The keys of a table row's first cell; `gamma_d` after `ilc.options.gamma_p` is
    `ilc.options.gamma_d`."""
    out, prefix = [], ""
    for name in re.findall(r"`([^`]+)`", cell):
        if " " in name:  # `export --period`: a command's option, not a scenario key
            continue
        if "." in name:
            prefix = name.rsplit(".", 1)[0] + "."
            out.append(name)
        else:
            out.append(prefix + name)
    if "every mu" in cell:  # "`plant.friction` and every mu"
        out += ["plant.friction_per_trial", "plant.friction_random", "plant.patches[].friction"]
    if cell.endswith("` stiffness"):  # "`tyre.*` stiffness": the stiffness keys only
        out = [k + "stiffness*" for k in out]
    return out


def _parse(text: str) -> dict[str, DocBound]:
    section = text.split("## Bounds", 1)[1].split("\n## ", 1)[0]
    out: dict[str, DocBound] = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 2 or not cells[0].startswith("`"):
            continue
        keys, cell = _keys(cells[0]), cells[1]
        every = "every entry" in cell
        if re.fullmatch(r"(\d+) or (\d+)", cell):
            choices = tuple(float(x) for x in cell.split(" or "))
            out.update({k: DocBound(choices=choices) for k in keys})
            continue
        if cell.startswith("<") and "duration" in cell:
            m = re.search(r"<= ([0-9.e+]+)", cell)
            hi = float(m.group(1)) if m else None
            out.update({k: DocBound(hi=hi, below_duration=True) for k in keys})
            continue
        bounds = []
        for m in _INTERVAL.finditer(cell):
            hi = None if m.group(3) == "Nyquist" else _number(m.group(3))
            bounds.append(
                DocBound(
                    lo=_number(m.group(2)),
                    hi=hi,
                    lo_open=m.group(1) == "(",
                    hi_open=m.group(4) == ")",
                    every=every,
                )
            )
        if not bounds:  # "see sim.scenario.config.bounds_table()": no number in the doc
            continue
        if len(bounds) == len(keys):  # one interval per key, in order
            out.update(dict(zip(keys, bounds, strict=True)))
        else:
            out.update({k: bounds[0] for k in keys})
    return out


DOC_BOUNDS: dict[str, DocBound] = _parse(DOC.read_text(encoding="utf-8"))


def bound(key: str) -> DocBound:
    """The documented bound of `key` (JetracerError-free lookup; KeyError if undocumented)."""
    for pattern, b in DOC_BOUNDS.items():
        if fnmatch.fnmatchcase(key, pattern):
            return b
    raise KeyError(key)


def flatten(d: dict, prefix: str = "") -> dict[str, object]:
    """{'ilc': {'options': {'gain_scale': 1}}} -> {'ilc.options.gain_scale': 1}; list of
    tables -> 'plant.patches[].friction' holding the list of every table's value."""
    out: dict[str, object] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                for kk, vv in flatten(x).items():
                    out.setdefault(f"{key}[].{kk}", []).append(vv)
        else:
            out[key] = v
    return out


def _numbers(v: object) -> list[float | int] | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, int | float):
        return [v]  # an int stays exact (a seed near 2^63 is not a float)
    if isinstance(v, list | tuple):
        flat = []
        for x in v:
            sub = _numbers(x)
            if sub is None:
                return None
            flat += sub
        return flat
    return None


#: "letters, digits and `. _ + = , @ -`, not starting with `.`, at most 100 characters"
#: (docs/reliability.md, the contract); letters and digits as Python's str.isalnum sees them.
def name_ok(name: object) -> bool:
    """Whether a run name is one the contract allows."""
    return (
        isinstance(name, str)
        and 0 < len(name) <= 100
        and not name.startswith(".")
        and all(c.isalnum() or c in "._+=,@-" for c in name)
    )


def check(d: dict) -> int:
    """Assert every documented numeric value of the scenario dict `d` (Scenario.to_dict())
    lies inside its documented bound, and its name is a name; returns how many values were
    checked."""
    assert name_ok(d["name"]), d["name"]
    flat = flatten(d)
    duration = float(flat["reference.duration"]) + float(flat.get("reference.run_up") or 0.0)
    period = float(flat["plant.control_period"])
    n = 0
    for key, value in flat.items():
        nums = _numbers(value)
        if not nums:
            continue
        try:
            b = bound(key)
        except KeyError:
            continue
        for x in nums:
            assert math.isfinite(x) and b.holds(x), (key, value, b)
            if b.below_duration:
                assert x < duration, (key, value, duration)
            if key == "ilc.options.q_filter_cutoff_hz":  # [0.001 Hz, Nyquist)
                assert x < 0.5 / period, (key, value, period)
            if key == "ilc.options.lead":  # samples, "fewer than the trial's"
                assert x < math.floor(duration / period) + 1, (key, value)
            if key == "ilc.options.delay_v":  # "before the trial's last sample"
                assert x < duration, (key, value)
            n += 1
    return n
