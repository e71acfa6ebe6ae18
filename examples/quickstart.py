"""Quickstart of the Python API (docs/python_api.md): the paper's ellipse run twice, the
second time with one key changed, each written to a run directory and read back.

    python examples/quickstart.py [OUT_DIR]      (default: runs/quickstart)
"""

from __future__ import annotations

import sys
from pathlib import Path

from sim.api import load_scenario, read_run, run


def main(out: Path) -> None:
    for label, overrides in (
        ("paper", {}),  # the paper's law (Sec. 5.1)
        ("half_gain", {"ilc.options.gain_scale": 0.5}),  # K2 -> 0.5 K2
    ):
        scenario = load_scenario("ellipse", {"ilc.trials": 5, **overrides})
        data = read_run(run(scenario, out / label, recording=False, figures=False, force=True))
        errors = " ".join(f"{e:.4f}" for e in data.rms_position_error)
        print(f"{label}: {data.status}; rms_position_error per trial [m]: {errors}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("runs") / "quickstart")
