"""Print the README's result tables from real runs (deterministic; a few minutes).

    python bench/paper_tables.py kinematic   # issue 3: per reference, kinematic plant
    python bench/paper_tables.py mujoco      # issue 4/6: ellipse & U-shape on MuJoCo
    python bench/paper_tables.py laws        # issue 8: the laws side by side

Each row is one `jetracer-ilc run` (designed 4-sector gains unless stated), written to a
temporary run directory and read back with sim.compare.row.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from sim import config
from sim.compare import markdown_table, row
from sim.runner import execute, prepare


def run(name: str, label: str, overrides: dict, out: Path) -> dict:
    prep = prepare(config.load(name, overrides))
    t0 = time.perf_counter()
    run_dir = out / str(len(list(out.iterdir())))
    execute(prep, run_dir, recording=False, figures=False)
    r = row(run_dir, label)
    r["wall"] = time.perf_counter() - t0
    return r


KINEMATIC = [
    ("ellipse", "ellipse (T = 2 pi, RK45)", {}),
    ("lissajous", "lissajous (T = 2 pi, unicycle, RK45)", {}),
    ("u_shape", "u_shape (T = 20 s, RK45)", {"ilc.trials": 50}),
    ("ellipse_slow", "ellipse_slow (T = 28 s, RK45)", {"ilc.trials": 50}),
    ("ellipse", "ellipse, paper gains (RK45)", {"ilc.gains": "paper"}),
    ("ellipse", "ellipse, fixed step 20 ms", {"plant.integrator": "fixed"}),
]
MUJOCO = [
    (name, f"{name} {plant} {gains}", {"plant.kind": plant, "ilc.gains": gains, **extra})
    for name, extra in (("ellipse_slow", {}), ("ellipse", {}), ("u_shape", {}))
    for plant in ("kinematic", "mujoco")
    for gains in ("designed", "paper")
]
LAW_SETTINGS = {
    "dlrp (designed gains)": {"ilc.law": "dlrp"},
    "dlrp (paper gains)": {"ilc.law": "dlrp", "ilc.gains": "paper"},
    "pd": {"ilc.law": "pd"},
    "noilc": {"ilc.law": "noilc"},
    "noilc + limits (QP)": {"ilc.law": "noilc", "ilc.options": {"limits": True}},
    "feedback (pure pursuit)": {"ilc.law": "feedback"},
}
LAWS = [
    (name, f"{name} {plant} {law}", {"plant.kind": plant, **over})
    for name in ("ellipse_slow", "u_shape")
    for plant in ("kinematic", "mujoco")
    for law, over in LAW_SETTINGS.items()
]


def main(which: str) -> None:
    cases = {"kinematic": KINEMATIC, "mujoco": MUJOCO, "laws": LAWS}[which]
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for name, label, over in cases:
            if which != "kinematic" and over.get("plant.kind") == "kinematic":
                over = {**over, "plant.integrator": "fixed", "plant.limits": True}
            rows.append(run(name, label, over, Path(tmp)))
            print(f"done {label}: {rows[-1]['wall']:.1f} s", file=sys.stderr)
    print(markdown_table(rows))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "kinematic")
