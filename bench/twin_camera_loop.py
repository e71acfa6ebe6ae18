"""The twin protocol through the lab camera, by the CLI as a user runs it (issue 24: "twin
plus two file-loop turns: below 1 cm"; docs/robot_loop.md "A twin of your car").

The robot is a stand-in: the MuJoCo car with a 0.02 rad steering trim, motor_kv -13 % and
chassis +35 % (issue 24's car), whose every trial is logged by `replay --log` through the
camera of [measurement] keys: 2 mm / 0.01 rad of noise per frame, 5 % of the frames lost,
theta wrapped, each log its own noise draw (`--set seed=N`). `learn` is told the same
camera. The steps, each printed before it runs:

  1. learn ellipse_robot's first schedule s1, play it on the robot (log1), learn s2 from it
     and play it (log2, the held-out log);
  2. fit-car log1 (held out: log2) -> mycar.toml;
  3. run ellipse_robot on the twin (50 trials) and export its last trial -> s_twin.csv;
  4. play s_twin on the robot (loop1), learn f2 (--law), play f2 (loop2), learn f3, play f3.

Prints the true RMS position error (cm) of each played schedule of step 4 (the replay's
summary.json, rms_position_error_true). With --exact the file-loop turns' logs are the
exact pose instead (the camera stays on steps 1-2), the reference the turns are held to.

--floor N: the camera noise's share of each turn. The turns of the exact-log chain are
learned again from N camera logs of the same played trial (seeds 1000 + 10 k + turn; the
state the exact chain had before the turn), each schedule played; printed per turn: the
exact log's error, the camera logs' errors (mean, min, max) and the RMS over time of the
true path's distance from the exact log's path (the error the noise alone adds in one
update; the law is linear in the log, so it adds to the noise-free error, not in
quadrature with it: the two are correlated only by chance).
No timing. Everything is written in a temporary folder (or --keep DIR).

    python bench/twin_camera_loop.py --law dlrp [--seed 100] [--exact] [--floor 5]
    python bench/twin_camera_loop.py --law noilc_box
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

#: issue 24's stand-in car (tests/test_fit_car.py TRUTH)
CAR = ["plant.car.steering_trim=0.02", "plant.car.motor_kv=0.00261", "plant.car.chassis_mass=1.35"]
#: the lab camera (tests/test_fit_car.py CAMERA): 2 mm / 0.01 rad, 5 % of the frames lost
CAMERA = [
    "measurement.enabled=true",
    "measurement.noise_xy=0.002",
    "measurement.noise_theta=0.01",
    "measurement.drop_rate=0.05",
]


def sets(keys: list[str]) -> list[str]:
    return [a for k in keys for a in ("--set", k)]


def cli(d: Path, *args: str) -> str:
    cmd = [sys.executable, "-m", "scenarios", *args]
    print("$ jetracer-ilc " + " ".join(args), flush=True)
    out = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"failed ({out.returncode}): {out.stderr.strip()}")
    return out.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="dlrp", help="the file loop's law (learn --set ilc.law)")
    ap.add_argument("--seed", type=int, default=100, help="turns' noise draws N..N+2")
    ap.add_argument("--exact", action="store_true", help="the turns' logs exact (no camera)")
    ap.add_argument("--floor", type=int, default=0, help="N camera logs per turn (see above)")
    ap.add_argument("--keep", type=Path, help="work in this folder instead of a temporary one")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = args.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        learner = sets(CAMERA)
        q = ["--no-recording", "--no-figures", "--force"]

        def replay(sched: str, log: str, seed: int, camera: bool = True) -> float:
            keys = sets(CAR + (CAMERA if camera else []) + [f"seed={seed}"])
            run = f"r-{Path(sched).stem}"
            cli(d, "replay", sched, *keys, "--log", log, "--out", run, *q)
            m = json.loads((d / run / "summary.json").read_text())["trials"][-1]
            return m.get("rms_position_error_true", m["rms_position_error"])

        # 1. two logged trials of the robot: learn's first schedule and the one learned from it
        cli(d, "learn", "ellipse_robot", *learner, "--out", "s1.csv", "--state", "robot.npz")
        replay("s1.csv", "log1.csv", 1)
        cli(d, "learn", "ellipse_robot", *learner, "--trial", "log1.csv", "--schedule", "s1.csv",
            "--out", "s2.csv", "--state", "robot.npz")  # fmt: skip
        replay("s2.csv", "log2.csv", 2)
        # 2. the twin
        fit = cli(d, "fit-car", "log1.csv", "--schedule", "s1.csv", "--holdout", "log2.csv",
                  "--holdout-schedule", "s2.csv", "--out", "mycar.toml", "--force")  # fmt: skip
        print("".join(f"    {ln}\n" for ln in fit.splitlines() if "held-out" in ln), end="")
        # 3. learn offline on the twin, export its schedule
        cli(d, "run", "ellipse_robot", "--set", 'plant.car="mycar.toml"', "--out", "twin",
            "--no-recording", "--no-figures", "--force")  # fmt: skip
        cli(d, "export", "twin", "--out", "s_twin.csv")
        # 4. play it on the robot, then two file-loop turns
        cam = not args.exact
        law = sets([f"ilc.law={args.law}"])
        e0 = replay("s_twin.csv", "loop1.csv", args.seed, cam)
        cli(d, "learn", "ellipse_robot", *learner, *law, "--trial", "loop1.csv", "--schedule",
            "s_twin.csv", "--out", "f2.csv", "--state", "loop.npz")  # fmt: skip
        e1 = replay("f2.csv", "loop2.csv", args.seed + 1, cam)
        cli(d, "learn", "ellipse_robot", *learner, *law, "--trial", "loop2.csv", "--schedule",
            "f2.csv", "--out", "f3.csv", "--state", "loop.npz")  # fmt: skip
        e2 = replay("f3.csv", "loop3.csv", args.seed + 2, cam)
        if args.floor:
            floor(d, args, learner, law, replay, e0)
        how = "exact logs" if args.exact else f"camera logs, seeds {args.seed}-{args.seed + 2}"
        print(f"law {args.law}, {how}; true RMS position error on the stand-in car:")
        cm = [f"{100 * e:.2f} cm" for e in (e0, e1, e2)]
        print(f"  twin's schedule {cm[0]}, turn 1 {cm[1]}, turn 2 {cm[2]}")


def true_path(run: Path):
    """The stand-in car's true (x, y) along the replayed trial (S, 2)."""
    from sim.api import read_run

    data = read_run(run)
    pose = data.extras["true_pose"][-1] if "true_pose" in data.extras else data.state[-1]
    return pose[:, :2]


def floor(d: Path, args, learner, law, replay, e0: float) -> None:
    """The camera noise's share of turns 1 and 2 (see the module's doc)."""
    import numpy as np

    played, state, prev = "s_twin.csv", None, e0
    for turn in (1, 2):
        nxt = f"x{turn + 1}.csv"
        replay(played, f"xl{turn}.csv", 0, camera=False)  # the exact log of the played trial
        base = ["--schedule", played, "--out", nxt, "--state", f"xs{turn}.npz"]
        if state:
            shutil.copy(d / state, d / f"xs{turn}.npz")
        cli(d, "learn", "ellipse_robot", *learner, *law, "--trial", f"xl{turn}.csv", *base)
        e_exact = replay(nxt, f"xp{turn}.csv", 0, camera=False)
        ref = true_path(d / f"r-x{turn + 1}")
        errs, dist = [], []
        for k in range(args.floor):
            seed = 1000 + 10 * k + turn
            replay(played, f"cl{turn}-{k}.csv", seed)  # the same trial through the camera
            out, st = f"c{turn + 1}-{k}.csv", f"cs{turn}-{k}.npz"
            if state:
                shutil.copy(d / state, d / st)
            cli(d, "learn", "ellipse_robot", *learner, *law, "--trial", f"cl{turn}-{k}.csv",
                "--schedule", played, "--out", out, "--state", st)  # fmt: skip
            errs.append(replay(out, f"cp{turn}-{k}.csv", seed + 5, camera=False))
            gap = true_path(d / f"r-c{turn + 1}-{k}") - ref
            dist.append(float(np.sqrt((gap**2).sum(axis=1).mean())))
        e = 100 * np.array(errs)
        print(
            f"floor, turn {turn} (from {played}, {100 * prev:.2f} cm): "
            f"exact log {100 * e_exact:.2f} cm; {args.floor} camera logs {e.mean():.2f} cm "
            f"(min {e.min():.2f}, max {e.max():.2f}); the noise's path {100 * np.mean(dist):.2f} "
            f"cm RMS (min {100 * min(dist):.2f}, max {100 * max(dist):.2f})",
            flush=True,
        )
        played, state, prev = nxt, f"xs{turn}.npz", e_exact


if __name__ == "__main__":
    main()
