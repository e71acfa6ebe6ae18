"""Designs cached by content: a design is a pure function of its inputs, solved once.

`design(...)` takes the arguments of ilc.design.design_gains, hashes them with everything
else the result depends on (the source of ilc/, the versions of Python, numpy, scipy,
cvxpy, clarabel, scs, the machine type) and keeps the Design in one JSON file per key in
the user cache folder:

    $JETRACER_ILC_CACHE_DIR, else platformdirs.user_cache_dir("jetracer-ilc")/designs

Every run of a sweep reads the same folder (local pool and Dask workers on one machine, or
any worker that sees the same folder), and a per-key file lock makes a design that several
workers ask for at once be solved by the first and read by the others. A hit imports
neither cvxpy nor Clarabel: the entry is plain JSON decoded into ilc's dataclasses (only
those, by name). An unreadable, corrupt or foreign entry (another key, another format) is
ignored with one line on stderr and solved again. The folder is held under MAX_BYTES
(JETRACER_ILC_CACHE_MAX_MB overrides it): the least recently used entries go first.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:  # the design stack loads only when a design is solved or decoded
    from collections.abc import Sequence

    from ilc.design import Design
    from ilc.objective import DesignObjective, LagRange

#: environment variable naming the cache folder (the tests point it at a temporary one).
ENV_DIR = "JETRACER_ILC_CACHE_DIR"
#: environment variable overriding the size cap, MB.
ENV_MAX_MB = "JETRACER_ILC_CACHE_MAX_MB"
#: the size cap of the folder's entries, bytes (an ellipse_robot design is ~0.1 MB).
MAX_BYTES = 64 * 1024 * 1024
#: the entry format; an entry of another format is foreign.
FORMAT = 1
#: packages whose versions can change a design.
PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "scs")
#: modules whose dataclasses an entry may hold.
_MODULES = ("ilc.design", "ilc.lmi", "ilc.certificate", "ilc.objective", "ilc.sectors")


def cache_dir() -> Path:
    """The folder of the design cache (not created)."""
    env = os.environ.get(ENV_DIR)
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("jetracer-ilc")) / "designs"


def max_bytes() -> int:
    """The size cap, bytes."""
    env = os.environ.get(ENV_MAX_MB)
    if env:
        try:
            return max(int(float(env) * 1024 * 1024), 0)
        except ValueError:
            pass
    return MAX_BYTES


@functools.cache
def _environment() -> dict[str, str]:
    """What a design depends on besides its arguments, read once per process: the source
    of every ilc module (any change of the theory is another key), package versions."""
    import ilc

    src = hashlib.sha256()
    for path in sorted(Path(ilc.__file__).parent.glob("*.py")):
        src.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    out = {
        "ilc_source": src.hexdigest(),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    for pkg in PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def design_inputs(
    n_sectors: int,
    vertices_per_sector: int | None = None,
    vertex_angles: Sequence[float] | None = None,
    lemma: int = 2,
    solver: str | None = None,
    *,
    certify: bool = True,
    objective: DesignObjective | None = None,
    lag: LagRange | None = None,
) -> dict[str, Any]:
    """Everything the design depends on, as JSON (floats by repr: exact)."""
    return {
        "n_sectors": n_sectors,
        "vertices_per_sector": vertices_per_sector,
        "vertex_angles": None if vertex_angles is None else [float(a) for a in vertex_angles],
        "lemma": lemma,
        "solver": None if solver is None else str(solver).upper(),
        "certify": bool(certify),
        "objective": None if objective is None else dataclasses.asdict(objective),
        "lag": None if lag is None else dataclasses.asdict(lag),
        "environment": _environment(),
    }


def design_key(inputs: dict[str, Any]) -> str:
    """The content hash of a design's inputs (sha256, hex)."""
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


# -- the entry: ilc's dataclasses as JSON ---------------------------------------------------


def encode(obj: Any) -> Any:
    """A Design (or any of its parts) as JSON-ready data; exact for floats."""
    import numpy as np

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        fields = {f.name: encode(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        return {"__dc__": f"{cls.__module__}.{cls.__qualname__}", "f": fields}
    if isinstance(obj, np.ndarray):
        flat = obj.ravel().tolist()
        if np.iscomplexobj(obj):
            flat = [[z.real, z.imag] for z in flat]
        return {"__nd__": obj.dtype.str, "shape": list(obj.shape), "data": flat}
    if isinstance(obj, tuple):
        return {"__t__": [encode(v) for v in obj]}
    if isinstance(obj, list):
        return [encode(v) for v in obj]
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise TypeError("only dicts with str keys are cached")
        return {"__d__": {k: encode(v) for k, v in obj.items()}}
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj)
    if isinstance(obj, complex | np.complexfloating):
        return {"__c__": [float(obj.real), float(obj.imag)]}
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"cannot cache a {type(obj).__name__}")


class ForeignEntry(ValueError):
    """An entry this version cannot read (another format, an unknown class)."""


@functools.cache
def _classes() -> dict[str, type]:
    import importlib

    out = {}
    for name in _MODULES:
        mod = importlib.import_module(name)
        for value in vars(mod).values():
            if isinstance(value, type) and dataclasses.is_dataclass(value):
                if value.__module__ == name:
                    out[f"{name}.{value.__qualname__}"] = value
    return out


def decode(data: Any) -> Any:
    """The inverse of encode; ForeignEntry for anything encode does not write."""
    import numpy as np

    if isinstance(data, list):
        return [decode(v) for v in data]
    if not isinstance(data, dict):
        if data is None or isinstance(data, bool | int | float | str):
            return data
        raise ForeignEntry(f"unexpected {type(data).__name__}")
    if "__dc__" in data:
        cls = _classes().get(data["__dc__"])
        if cls is None:
            raise ForeignEntry(f"unknown class {data['__dc__']!r}")
        return cls(**{k: decode(v) for k, v in data["f"].items()})
    if "__nd__" in data:
        dtype = np.dtype(data["__nd__"])
        flat = data["data"]
        if dtype.kind == "c":
            flat = [complex(re, im) for re, im in flat]
        return np.array(flat, dtype=dtype).reshape(data["shape"])
    if "__t__" in data:
        return tuple(decode(v) for v in data["__t__"])
    if "__d__" in data:
        return {k: decode(v) for k, v in data["__d__"].items()}
    if "__c__" in data:
        return complex(*data["__c__"])
    raise ForeignEntry("unexpected object")


# -- the folder ------------------------------------------------------------------------------


def _warn(stream: TextIO, path: Path, why: str) -> None:
    stream.write(f"design cache: ignoring {path} ({why}); solving the design again\n")


def _read(path: Path, key: str, stream: TextIO) -> Design | None:
    """The Design of an entry; None (with one line on stream) when it cannot be used."""
    try:
        raw = path.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        _warn(stream, path, f"unreadable: {exc.strerror or exc}")
        return None
    try:
        entry = json.loads(raw)
        if not isinstance(entry, dict) or entry.get("format") != FORMAT:
            raise ForeignEntry(f"not a format-{FORMAT} design entry")
        if entry.get("key") != key:
            raise ForeignEntry("its key is not its file name")
        from ilc.design import Design

        design = decode(entry["design"])
        if not isinstance(design, Design):
            raise ForeignEntry("it holds no Design")
        return design
    except ForeignEntry as exc:
        _warn(stream, path, f"foreign: {exc}")
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        _warn(stream, path, f"corrupt: {type(exc).__name__}")
    return None


def _write(folder: Path, path: Path, key: str, inputs: dict, design: Design) -> None:
    """Write the entry atomically, then hold the folder under the size cap."""
    text = json.dumps({"format": FORMAT, "key": key, "inputs": inputs, "design": encode(design)})
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    prune(folder, keep=path)


def prune(folder: Path, keep: Path | None = None, limit: int | None = None) -> list[Path]:
    """Remove the least recently used entries until the folder's entries fit the cap
    (`keep`, the entry just written, stays); returns the removed paths."""
    limit = max_bytes() if limit is None else limit
    entries = []
    for p in folder.glob("*.json"):
        try:
            st = p.stat()
        except FileNotFoundError:
            continue
        entries.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    removed = []
    for _, size, p in sorted(entries):
        if total <= limit:
            break
        if keep is not None and p == keep:
            continue
        try:
            p.unlink()
            p.with_suffix(".lock").unlink(missing_ok=True)
        except FileNotFoundError:
            pass
        total -= size
        removed.append(p)
    return removed


class _Lock:
    """An exclusive lock on one key (fcntl.flock; a no-op where there is none): concurrent
    runs that need the same design wait for the first to solve it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd: int | None = None

    def __enter__(self) -> _Lock:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not on Linux/macOS
            return self
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor releases the lock


@dataclasses.dataclass(frozen=True)
class Outcome:
    """How a design was obtained: 'cached' (read from the cache), 'solved' (solved and
    stored) or 'uncached' (solved, the cache off or not writable); seconds it took."""

    status: str
    seconds: float
    path: Path | None = None

    @property
    def cached(self) -> bool:
        return self.status == "cached"

    def line(self) -> str:
        """One line for the user, e.g. 'design: cached (0.01 s) <path>'."""
        if self.cached:
            return f"design: cached ({self.seconds:.2f} s, {self.path})"
        if self.status == "solved":
            return f"design: solved in {self.seconds:.2f} s, cached for later runs ({self.path})"
        return f"design: solved in {self.seconds:.2f} s (not cached)"


def design(
    n_sectors: int,
    vertices_per_sector: int | None = None,
    vertex_angles: Sequence[float] | None = None,
    lemma: int = 2,
    solver: str | None = None,
    *,
    certify: bool = True,
    objective: DesignObjective | None = None,
    lag: LagRange | None = None,
    use_cache: bool = True,
    stream: TextIO | None = None,
) -> tuple[Design, Outcome]:
    """ilc.design.design_gains through the cache: (the Design, how it was obtained).
    use_cache False: solved, nothing read or written. User errors of the design
    (JetracerError) are raised as design_gains raises them, and nothing is stored."""
    stream = sys.stderr if stream is None else stream
    args = dict(
        n_sectors=n_sectors,
        vertices_per_sector=vertices_per_sector,
        vertex_angles=None if vertex_angles is None else list(vertex_angles),
        lemma=lemma,
        solver=solver,
        certify=certify,
        objective=objective,
        lag=lag,
    )
    t0 = time.perf_counter()
    if not use_cache:
        return _solve(args), Outcome("uncached", time.perf_counter() - t0)
    inputs = design_inputs(**args)
    key = design_key(inputs)
    folder = cache_dir()
    path = folder / f"{key}.json"
    found = _read(path, key, stream)
    if found is not None:
        _touch(path)
        return found, Outcome("cached", time.perf_counter() - t0, path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        lock = _Lock(folder / f"{key}.lock")
        lock.__enter__()
    except OSError as exc:
        why = exc.strerror or exc
        stream.write(f"design cache: {folder} is not writable ({why}); not cached\n")
        return _solve(args), Outcome("uncached", time.perf_counter() - t0)
    try:
        found = _read(path, key, io.StringIO())  # another process solved it meanwhile
        if found is not None:
            _touch(path)
            return found, Outcome("cached", time.perf_counter() - t0, path)
        result = _solve(args)
        try:
            _write(folder, path, key, inputs, result)
        except (OSError, TypeError) as exc:
            stream.write(f"design cache: could not store the design ({exc}); not cached\n")
            return result, Outcome("uncached", time.perf_counter() - t0)
        return result, Outcome("solved", time.perf_counter() - t0, path)
    finally:
        lock.__exit__()


def _solve(args: dict[str, Any]) -> Design:
    from ilc.design import design_gains

    return design_gains(**args)


def _touch(path: Path) -> None:
    """Mark an entry as recently used (the size cap removes the oldest first)."""
    try:
        os.utime(path)
    except OSError:
        pass
