"""Where a scenario's table comes from: the built-in scenarios and a scenario file's `base`.

The built-ins are the TOML files of the `scenarios` folder (scenarios/ellipse_robot.toml,
...), one scenario each, named by the file's stem. They ship in the wheel as package data of
`scenarios` (pyproject.toml) and are found through importlib.resources, like the car's
model: a checkout reads the source tree's files, an install the wheel's. Reading them runs
no code of scenarios/ (its `__init__` is a docstring); sim/ still imports nothing from it.

Any scenario file, built-in or not, may start from another one:

    base = "ellipse_robot"            # a built-in name, or a path relative to this file
    [plant]
    friction = 0.5

The base's table (its own `base` resolved first, so chains work) is merged with the file's
the way a sweep's `[set]` changes its base (sim/sweeps/sweep.py: dotted keys set leaf by leaf):
tables are merged key by key at any depth; every other value -- a number, a string, a list,
an array of tables such as `[[plant.patches]]` -- replaces the base's value whole. `name` is
a key like any other: a file that does not set it keeps its base's. A path a base sets
(reference.file, plant.model) stays relative to the base's own folder. A cycle, a base that
is neither a built-in nor a file, or a base that is not a string is refused in one line.
The merged table is what `sim.scenario.config.parse` validates and what a run directory's
scenario.toml writes (without `base`, so the copy stands on its own).
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any

from ilc.errors import JetracerError

PACKAGE = "scenarios"  # the package whose *.toml files are the built-ins


def builtin_dir() -> Path:
    """The folder holding the built-in scenario files (the installed or checked-out
    scenarios/)."""
    return Path(str(resources.files(PACKAGE)))


def builtin_names() -> tuple[str, ...]:
    """The built-in scenarios' names: the stems of scenarios/*.toml, sorted (a stable order
    for help texts and error messages)."""
    return tuple(sorted(p.stem for p in builtin_dir().glob("*.toml")))


def read(source: str, path_keys: Iterable[tuple[str, str]]) -> tuple[dict[str, Any], str, str]:
    """(table, origin, base_dir) of a built-in name or a scenario file's path, its `base`
    chain merged in. `origin` names the source for messages ("built-in scenario 'x'", or the
    path; "... on base y" when it has one); `base_dir` is the folder relative paths of the
    table and of later overrides are taken from: the file's folder, or the current one for a
    built-in (whose own paths, if any, are made absolute here). `path_keys` are the
    (section, key) pairs holding file paths."""
    keys = tuple(path_keys)
    names = builtin_names()
    if source in names:
        path = builtin_dir() / f"{source}.toml"
        table, chain = _chain(path, source, names, keys, ())
        _absolute_paths(table, path.parent, keys)  # not relative to the user's folder
        origin, base_dir = f"built-in scenario '{source}'", "."
    else:
        path = Path(source)
        if path.suffix != ".toml" and not path.exists():
            listed = ", ".join(names) or f"none found in {builtin_dir()}: a broken install"
            raise JetracerError(
                f"'{source}' is neither a built-in scenario ({listed}) nor a .toml file"
            )
        if not path.is_file():
            raise JetracerError(f"scenario file {source} not found")
        table, chain = _chain(path, source, names, keys, ())
        origin, base_dir = str(path), str(path.resolve().parent)
    if len(chain) > 1:
        origin += "".join(f" on base {label}" for label in chain[1:])
    return table, origin, base_dir


def _chain(
    path: Path,
    label: str,
    names: tuple[str, ...],
    keys: tuple[tuple[str, str], ...],
    seen: tuple[tuple[Path, str], ...],
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """(merged table, labels from this file down to its last base) of the file at `path`;
    `seen` holds the files above it in the chain (path, label), to refuse a cycle."""
    here = path.resolve()
    for i, (p, _) in enumerate(seen):
        if p == here:
            loop = " -> ".join([lab for _, lab in seen[i:]] + [label])
            raise JetracerError(
                f"{seen[0][1]}: base cycle {loop}; a scenario cannot be its own base"
            )
    table = _read_toml(path, label)
    if "base" not in table:
        return table, (label,)
    base = table.pop("base")
    if not isinstance(base, str) or not base:
        raise JetracerError(
            f"{label}: base must be a built-in scenario name ({', '.join(names)}) or the "
            f"path of a .toml file, got {base!r}"
        )
    if base in names:
        base_path, base_label = builtin_dir() / f"{base}.toml", base
    else:
        base_path = Path(base)
        if not base_path.is_absolute():
            base_path = path.parent / base_path
        if not base_path.is_file():
            raise JetracerError(
                f"{label}: base '{base}' is neither a built-in scenario ({', '.join(names)}) "
                f"nor a file (looked for {base_path.resolve()})"
            )
        base_label = str(base_path.resolve())
    under, chain = _chain(base_path, base_label, names, keys, (*seen, (here, label)))
    _absolute_paths(under, base_path.parent, keys)
    return merged(under, table), (label, *chain)


def _read_toml(path: Path, label: str) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise JetracerError(f"{label} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise JetracerError(f"{label} is not a UTF-8 text file") from None
    except OSError as exc:
        raise JetracerError(f"{label} cannot be read: {exc.strerror}") from None


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`base` with `over` merged in: tables key by key (nested tables too), any other value
    (lists and arrays of tables included) replaced whole; neither argument is changed."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _absolute_paths(table: dict[str, Any], folder: Path, keys: tuple[tuple[str, str], ...]):
    """Make the relative paths the table sets absolute, taken from `folder` (in place)."""
    for section, key in keys:
        sub = table.get(section)
        if isinstance(sub, dict) and isinstance(sub.get(key), str):
            p = Path(sub[key])
            if not p.is_absolute():
                sub[key] = str((folder / p).resolve())
