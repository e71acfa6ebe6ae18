"""Start-up time of the command line (issue 14) against the interpreter's own.

Each command is a fresh process, as a user types it: `jetracer-ilc --help`, `--version`,
`run --keys`, a bad argument (`run ellipse --trials x`, exit 2), against
`python -c pass` of the same interpreter; all interleaved, repeated, medians printed with
the ratio to `python -c pass`. Target: every command under 0.3 s.

Run: python bench/bench_cli.py [--reps 15]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path


def command() -> list[str]:
    """The installed `jetracer-ilc` script next to this interpreter, else `-m scenarios`."""
    script = Path(sys.executable).with_name("jetracer-ilc")
    if script.is_file():
        return [str(script)]
    found = shutil.which("jetracer-ilc")
    return [found] if found else [sys.executable, "-m", "scenarios"]


CASES = {
    "python -c pass": None,
    "--help": ["--help"],
    "--version": ["--version"],
    "run --keys": ["run", "--keys"],
    "run ellipse --trials x (exit 2)": ["run", "ellipse", "--trials", "x"],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=15)
    args = ap.parse_args()
    cli = command()
    times: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(args.reps):
        for name, argv in CASES.items():
            cmd = [sys.executable, "-c", "pass"] if argv is None else [*cli, *argv]
            t0 = time.perf_counter()
            subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times[name].append(time.perf_counter() - t0)
    base = statistics.median(times["python -c pass"])
    print(f"{' '.join(cli)}; medians over {args.reps} interleaved runs")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"  {name:34s} {1e3 * med:7.1f} ms  ({med / base:4.1f} x python -c pass)")


if __name__ == "__main__":
    main()
