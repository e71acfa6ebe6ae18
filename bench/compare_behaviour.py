"""Behaviour fingerprint of a set of scenarios: run them, keep trials.npz and summary.json,
compare two such sets bit for bit.

A refactor that must not change results is checked by capturing the set before it and
comparing after it:

    .venv/bin/python bench/compare_behaviour.py capture /tmp/11/before
    ... refactor ...
    .venv/bin/python bench/compare_behaviour.py capture /tmp/11/after
    .venv/bin/python bench/compare_behaviour.py compare /tmp/11/before /tmp/11/after

(`--ignore config --ignore run_id` when the refactor renamed a scenario key on purpose: the
echo of the scenario and its hash then differ while every array and metric must not.)

Each case runs through the command line (`jetracer-ilc run`, in process) with
`--no-recording --no-figures`, so it goes through the same scenario parsing, build and run
directory as a user's run. Compared: every array of trials.npz (exact equality, NaN equal
to NaN, same dtype and shape) and summary.json except what a rerun changes by itself
(wall times, package versions). `--only NAME` runs a subset (the test uses cheap cases).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# (case name, scenario, --set overrides). Few trials each: the point is every route through
# build and the trial loop, not convergence.
CASES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("ellipse_rk45", "ellipse", ("ilc.trials=3",)),
    (
        "ellipse_fixed_limits",
        "ellipse",
        ("ilc.trials=3", "plant.integrator=fixed", "plant.limits=true", "allow_infeasible=true"),
    ),
    ("ellipse_paper_n1", "ellipse", ("ilc.trials=2", "ilc.gains=paper", "ilc.sectors=1")),
    ("ellipse_lemma3_ref", "ellipse", ("ilc.trials=2", "ilc.lemma=3", "ilc.schedule_on=reference")),
    (
        "ellipse_options",
        "ellipse",
        (
            "ilc.trials=3",
            "plant.integrator=fixed",
            "learning.q_filter_cutoff_hz=5.0",
            "learning.gain_scale=0.8",
            "learning.forgetting=0.05",
            "learning.phase_lead=0.04",
            "learning.project_inputs=true",
            "learning.start_window=0.5",
        ),
    ),
    ("lissajous", "lissajous", ("ilc.trials=2",)),
    ("u_shape", "u_shape", ("ilc.trials=2", "plant.control_period=0.05")),
    ("law_p", "ellipse", ("ilc.trials=3", "ilc.law=p", "plant.integrator=fixed")),
    (
        "law_pd_opts",
        "ellipse",
        (
            "ilc.trials=3",
            "ilc.law=pd",
            "plant.integrator=fixed",
            "ilc.options.lead=2",
            "ilc.options.frame=world",
        ),
    ),
    (
        "law_noilc",
        "ellipse",
        ("ilc.trials=2", "ilc.law=noilc", "plant.integrator=fixed", "plant.control_period=0.05"),
    ),
    ("law_feedback", "ellipse", ("ilc.trials=2", "ilc.law=feedback", "plant.integrator=fixed")),
    (
        "kin_camera",
        "ellipse",
        (
            "ilc.trials=2",
            "plant.integrator=fixed",
            "measurement.enabled=true",
            "measurement.noise_xy=0.002",
            "measurement.latency=0.04",
        ),
    ),
    ("mj_robot", "ellipse_robot", ("ilc.trials=2",)),
    # the car's default law (noilc_box) in the loop; 3 trials: trial 3 learns from a boxed step
    ("mj_default", "ellipse", ("ilc.trials=3", "plant.kind=mujoco")),
    ("mj_wet_moving", "ellipse_wet_moving", ("ilc.trials=2",)),
    ("mj_friction_random", "ellipse_friction_random", ("ilc.trials=2",)),
    ("mj_camera", "ellipse_camera", ("ilc.trials=2", "reference.duration=12.0")),
    ("mj_payload_dugoff", "ellipse_payload", ("ilc.trials=2", "reference.duration=12.0")),
    ("mj_replay", "ellipse_fast", ("ilc.trials=2", "protocol.kind=replay")),
    ("mj_both", "ellipse_fast", ("ilc.trials=2", "protocol.kind=both")),
    # the default law on the car in the loop (noilc_box, lags identified from trial 1)
    ("mj_noilc_box", "ellipse", ("ilc.trials=3", "plant.kind=mujoco", "reference.duration=12.0")),
    (
        "mj_noilc_box_opts",
        "ellipse",
        (
            "ilc.trials=2",
            "plant.kind=mujoco",
            "reference.duration=12.0",
            "ilc.model=bicycle",
            "ilc.options.q_theta=0.05",
            "ilc.options.launch_accel=3.0",
        ),
    ),
    ("mj_rolling", "ellipse_robot", ("ilc.trials=2", "plant.start=rolling")),
    ("mj_run_up", "ellipse_robot", ("ilc.trials=2", "reference.run_up=1.0")),
    (
        "noilc_lag",
        "ellipse",
        (
            "ilc.trials=2",
            "ilc.law=noilc",
            "ilc.model=lag",
            "plant.integrator=fixed",
            "ilc.options.tau_v=0.1",
        ),
    ),
)

# Keys of summary.json that a rerun of the same scenario changes by itself.
VOLATILE = ("wall_time", "versions")


def capture(out: Path, only: list[str] | None = None) -> list[str]:
    """Run the cases into out/<case>/ (trials.npz, summary.json); returns the case names."""
    from scenarios.cli import main

    names = []
    for name, scenario, sets in CASES:
        if only and name not in only:
            continue
        argv = ["run", scenario, "--no-recording", "--no-figures", "--quiet"]
        for s in sets:
            argv += ["--set", s]
        argv += ["--out", str(out / name)]
        rc = main(argv)
        if rc != 0:
            raise SystemExit(f"case {name} exited {rc}")
        names.append(name)
    return names


def _strip(obj, ignore: tuple[str, ...] = ()):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE + ignore}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _diff_json(a, b, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'after' if k not in a else 'before'}")
            else:
                _diff_json(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff_json(x, y, f"{where}[{i}]", out)
    elif a != b or type(a) is not type(b):
        out.append(f"{where}: {a!r} != {b!r}")


def compare_case(before: Path, after: Path, ignore: tuple[str, ...] = ()) -> list[str]:
    """Differences between two run directories of one case (empty: bit-identical);
    `ignore`: top-level summary keys left out (e.g. config and run_id when a refactor
    renamed a scenario key on purpose, which changes the scenario's echo and its hash)."""
    problems: list[str] = []
    for npz in sorted(
        {p.name for p in before.glob("*.npz")} | {p.name for p in after.glob("*.npz")}
    ):
        if not (before / npz).exists() or not (after / npz).exists():
            problems.append(f"{npz}: missing on one side")
            continue
        with np.load(before / npz) as a, np.load(after / npz) as b:
            if set(a.files) != set(b.files):
                problems.append(f"{npz}: arrays {sorted(a.files)} != {sorted(b.files)}")
            for key in sorted(set(a.files) & set(b.files)):
                x, y = a[key], b[key]
                if x.dtype != y.dtype or x.shape != y.shape:
                    problems.append(f"{npz}[{key}]: {x.dtype}{x.shape} != {y.dtype}{y.shape}")
                elif not np.array_equal(x, y, equal_nan=True):
                    d = np.nanmax(np.abs(x.astype(float) - y.astype(float)))
                    problems.append(f"{npz}[{key}]: differs, max |diff| {d:.3g}")
    sa = _strip(json.loads((before / "summary.json").read_text()), ignore)
    sb = _strip(json.loads((after / "summary.json").read_text()), ignore)
    _diff_json(sa, sb, "summary", problems)
    return problems


def compare(
    before: Path, after: Path, only: list[str] | None = None, ignore: tuple[str, ...] = ()
) -> dict[str, list[str]]:
    """{case: differences} over the cases found in `before` (and `only`, if given)."""
    result = {}
    for name, _, _ in CASES:
        if only and name not in only:
            continue
        if not (before / name).is_dir():
            continue
        if not (after / name).is_dir():
            result[name] = ["missing after"]
            continue
        result[name] = compare_case(before / name, after / name, ignore)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("out", type=Path)
    c.add_argument("--only", action="append")
    d = sub.add_parser("compare")
    d.add_argument("before", type=Path)
    d.add_argument("after", type=Path)
    d.add_argument("--only", action="append")
    d.add_argument(
        "--ignore",
        action="append",
        default=[],
        help="top-level summary key to leave out (repeat), e.g. config, run_id",
    )
    args = ap.parse_args(argv)
    if args.cmd == "capture":
        names = capture(args.out, args.only)
        print(f"captured {len(names)} cases into {args.out}")
        return 0
    result = compare(args.before, args.after, args.only, tuple(args.ignore))
    if args.ignore:
        print(f"left out of the summaries: {', '.join(args.ignore)}")
    bad = 0
    for name, problems in result.items():
        print(f"{name}: {'identical' if not problems else 'DIFFERS'}")
        for p in problems[:20]:
            print(f"    {p}")
        bad += bool(problems)
    print(f"{len(result) - bad} of {len(result)} cases bit-identical")
    return 1 if bad or not result else 0


if __name__ == "__main__":
    sys.exit(main())
