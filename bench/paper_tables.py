"""Print the README's result tables from real runs (deterministic; a few minutes).

    python bench/paper_tables.py kinematic   # issue 3: per reference, kinematic plant
    python bench/paper_tables.py mujoco      # issue 4/6: ellipse & U-shape on MuJoCo
    python bench/paper_tables.py laws        # issue 8: the laws side by side
    python bench/paper_tables.py slip        # issue 6: slip and mismatch, in loop and replayed

Each row is one `jetracer-ilc run` (designed 4-sector gains unless stated), written to a
temporary run directory and read back with sim.run.compare.row.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from sim.run.compare import floor, load_summary, markdown_table, row
from sim.run.runner import execute, prepare
from sim.scenario import config


def run(name: str, label: str, overrides: dict, out: Path) -> dict:
    prep = prepare(config.load(name, overrides))
    t0 = time.perf_counter()
    run_dir = out / str(len(list(out.iterdir())))
    execute(prep, run_dir, recording=False, figures=False)
    r = row(run_dir, label)
    r["wall"] = time.perf_counter() - t0
    r["dir"] = run_dir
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
ROBOT_OPTIONS = {"learning.start_window": 0.5, "learning.phase_lead": 0.06}
LAW_SETTINGS = {
    "dlrp (designed gains)": {"ilc.law": "dlrp"},
    "dlrp (paper gains)": {"ilc.law": "dlrp", "ilc.gains": "paper"},
    "dlrp (paper gains + robot options)": {
        "ilc.law": "dlrp",
        "ilc.gains": "paper",
        **ROBOT_OPTIONS,
    },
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


# What slip and mismatch do (issue 6): the paper's law and the ellipse_robot options, each
# path at robot speed and faster, dry and with a wet patch where the path turns hardest,
# in the loop and replayed (protocol "both").
WET = {
    # the ellipse's far tip (t = T/2) and the U-shape's bend (x ~ 2 m, y ~ 1 m)
    "ellipse": {"x_min": -2.4, "x_max": -1.3, "y_min": -1.4, "y_max": -0.3, "friction": 0.1},
    "u_shape": {"x_min": 1.4, "x_max": 2.6, "y_min": 0.4, "y_max": 1.6, "friction": 0.1},
}
SLIP = [
    (
        kind,
        f"{kind} T={T:g} s {surface} {law}",
        {
            "reference.kind": kind,
            "reference.duration": T,
            "plant.kind": "mujoco",
            "protocol.kind": "both",
            "ilc.gains": "paper",
            "allow_infeasible": True,
            **({"plant.patches": [WET[kind]]} if surface == "wet" else {}),
            **(ROBOT_OPTIONS if law == "robot options" else {}),
        },
    )
    for kind, speeds in (("ellipse", (28.0, 12.0, 6.283185307179586)), ("u_shape", (20.0, 10.0)))
    for T in speeds
    for surface in ("dry", "wet")
    for law in ("paper law", "robot options")
]


def slip_table(rows: list[dict], summaries: list[dict]) -> str:
    """In-loop and replayed error floors beside the slip figures of the in-loop run."""
    head = (
        "| run | in loop: best (trial) | in loop: floor | replayed: floor | kinematic "
        "learner: floor | sideslip excess peak (deg) | slip angle RMS (deg) | kinematic "
        "residual RMS | lateral acc. peak (m/s^2) | saturated |"
    )
    out = [head, "|" + "---|" * 10]
    for r, s in zip(rows, summaries, strict=True):
        pos = r["rms_position_error"]
        best = min(pos)
        rep = [t["rms_position_error"] for t in s["replay"]["trials"]]
        lrn = [t["learning_rms_position_error"] for t in s["replay"]["trials"]]
        last = s["trials"][-1]
        out.append(
            f"| {r['run']} | {best:.3g} ({pos.index(best) + 1}) | {floor(pos):.3g} | "
            f"{floor(rep):.3g} | {floor(lrn):.3g} | "
            f"{math.degrees(last.get('sideslip_excess_peak', math.nan)):.1f} | "
            f"{math.degrees(last.get('slip_angle_rms', math.nan)):.2f} | "
            f"{last.get('kinematic_residual_rms', math.nan):.3f} | "
            f"{last.get('lateral_accel_peak', math.nan):.2f} | "
            f"{last.get('saturated_fraction', math.nan):.2f} |"
        )
    return "\n".join(out)


def main(which: str) -> None:
    if which == "slip":
        with tempfile.TemporaryDirectory() as tmp:
            rows, summaries = [], []
            for name, label, over in SLIP:
                rows.append(
                    run("ellipse" if name == "ellipse" else "u_shape", label, over, Path(tmp))
                )
                summaries.append(load_summary(rows[-1]["dir"]))
                print(f"done {label}: {rows[-1]['wall']:.1f} s", file=sys.stderr)
        print(slip_table(rows, summaries))
        return
    cases = {"kinematic": KINEMATIC, "mujoco": MUJOCO, "laws": LAWS}[which]
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for name, label, over in cases:
            if which != "kinematic" and over.get("plant.kind") == "kinematic":
                # the kinematic model as the robot runs: 60 ms hold, the car's limits
                over = {
                    **over,
                    "plant.integrator": "fixed",
                    "plant.limits": True,
                    "plant.control_period": 0.06,
                }
            rows.append(run(name, label, over, Path(tmp)))
            print(f"done {label}: {rows[-1]['wall']:.1f} s", file=sys.stderr)
    print(markdown_table(rows))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "kinematic")
