"""Bad input under attack (issue 16): names that would be paths, extreme finite values,
resources beyond their cap and keys a plant would ignore are refused before anything is
allocated or written, with one line naming the rule; the contract of the README's
reliability section (docs/reliability.md)."""

import dataclasses
import math
import re

import pytest

from ilc.errors import JetracerError
from sim.scenario import config
from sim.sweeps.sweep import parse_sweep

# (override, words the one-line message must hold)
REFUSED = [
    ({"name": "../../escape"}, "name '../../escape' must not start with '.'"),
    ({"name": "runs/../x"}, "holds '/'"),
    ({"name": "/etc/x"}, "holds '/'"),
    ({"name": ".."}, "must not start with '.'"),
    ({"name": "a\x00b"}, "holds '\\x00'"),
    ({"name": "two\nlines"}, "holds '\\n'"),
    ({"name": "x" * 300}, "300 characters long; at most 100"),
    ({"name": ""}, "non-empty"),
    ({"learning.q_filter_order": 500}, "ilc.options.q_filter_order must lie in [1, 10]"),
    ({"learning.q_filter_cutoff_hz": 1e-300}, "ilc.options.q_filter_cutoff_hz must lie in"),
    ({"learning.phase_lead": 1e308}, "ilc.options.phase_lead must be shorter than the trial"),
    ({"learning.gain_scale": 1e308}, "ilc.options.gain_scale must lie in"),
    (
        {"measurement.enabled": True, "plant.integrator": "fixed", "measurement.latency": 1e308},
        "measurement.latency must be shorter than the trial",
    ),
    (
        {"measurement.enabled": True, "plant.integrator": "fixed", "measurement.latency": 1000.0},
        "measurement.latency must be shorter than the trial (6.283 s)",
    ),
    ({"payload.offset_x": 1e308}, "payload.offset_x must lie in [-1, 1]"),
    ({"reference.duration": 1e308}, "reference.duration must lie in"),
    ({"reference.duration": 1e12}, "reference.duration must lie in"),
    ({"plant.control_period": 1e-9}, "plant.control_period must lie in [0.0001, 1]"),
    ({"seed": -1}, "seed must lie in [0, "),
    ({"ilc.trials": 1_000_000_000_000}, "ilc.trials must lie in [1, 10000]"),
    ({"ilc.sectors": 1_000_000}, "ilc.sectors must lie in [1, 360]"),
    ({"reference.duration": 3600.0, "plant.control_period": 1e-3}, "samples; at most 1000000"),
    ({"ilc.trials": 10_000, "plant.control_period": 0.001}, "exceeds the 2000000 samples"),
    ({"plant.friction_per_trial": [0.5, 0.4]}, "plant.friction_per_trial applies to the mujoco"),
    ({"plant.friction_random": [0.3, 1.0]}, "plant.friction_random applies to the mujoco"),
    ({"plant.model": "no.xml"}, "plant.model applies to the mujoco or diffdrive plants"),
    (
        {"plant.patches": [{"x_min": 0, "x_max": 1, "y_min": 0, "y_max": 1, "friction": 0.1}]},
        "plant.patches apply to the mujoco plant",
    ),
]


@pytest.mark.parametrize(("override", "words"), REFUSED, ids=[str(i) for i in range(len(REFUSED))])
def test_refused_with_one_line_naming_the_rule(override, words):
    with pytest.raises(JetracerError) as err:
        config.load("ellipse", override)
    assert words in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "override",
    [
        {"plant.control_period": 0.1},  # valid with the camera off (was refused)
        {"name": "ellipse_robot-v2.1+fast=12,x@y"},
        {"seed": 0},
        {"learning.q_filter_order": 10, "learning.q_filter_cutoff_hz": 1e-3},
        {"payload.offset_x": 1.0},
    ],
)
def test_accepted_at_the_bound(override):
    config.load("ellipse", override)


def _beyond(bound, integer: bool):
    """A value outside `bound`: ten times past its top, or a tenth of its bottom when the
    top is open."""
    if math.isinf(bound.hi):
        return bound.lo / 10
    bad = bound.hi * 10 + 1
    return int(bad) if integer else float(bad)


@pytest.mark.parametrize("key", sorted(config.bounds_table()))
def test_every_declared_bound_is_applied(key):
    # Each bound is declared once, on its field (ilc.fields.param); the scenario reader must
    # apply every one of them, whichever section, law or list holds the key.
    bound = config.bounds_table()[key]
    section, _, name = key.rpartition(".")
    override = {}
    if section == "ilc.options":  # the first law whose options have the key
        law, cls = next((n, c) for n, c in config.LAW_OPTIONS.items() if name in _names(c))
        override["ilc.law"] = law
    else:
        cls = {
            "": config.Scenario,
            "plant.patches[]": config.FrictionPatch,
            "plant.car": config.CarParams,
        }.get(section) or config.SECTIONS[section]
        if section == "plant.car":
            override["plant.kind"] = "mujoco"
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    bad = _beyond(bound, "int" in str(f.type))
    value = bad
    if "tuple" in str(f.type) or "Matrix" in str(f.type):
        # the default's shape with its first entry out of bounds ([bad] when it has none)
        default = f.default if isinstance(f.default, tuple) else (0.0,)
        if isinstance(default[0], tuple):
            value = [[bad, *default[0][1:]], *map(list, default[1:])]
        else:
            value = [bad, *default[1:]]
    where = key
    if section == "plant.patches[]":
        patch = {"x_min": 0.0, "x_max": 1.0, "y_min": 0.0, "y_max": 1.0, "friction": 0.5}
        override = {"plant.kind": "mujoco", "plant.patches": [{**patch, name: value}]}
        where = f"plant.patches[0].{name}"
    else:
        override[key] = value
    # a list's entry is named with its index: key[0], a matrix's key[0][0]
    rule = bound.says or "must lie in"
    with pytest.raises(JetracerError, match=re.escape(where) + r"(\[0\])* " + re.escape(rule)):
        config.load("ellipse", override)


def _names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def test_mujoco_keys_still_accepted_on_mujoco():
    s = config.load("ellipse_friction_random", {"ilc.trials": 2})
    assert s.plant.friction_random == (0.3, 1.0)


@pytest.mark.parametrize(
    ("raw", "words"),
    [
        ({"name": "..", "base": "ellipse"}, "sweep name '..' must not start with '.'"),
        ({"name": "a/b", "base": "ellipse"}, "holds '/'"),
        ({"base": "ellipse", "repeats": 1_000_000_000}, "repeats asks for 1000000000 runs"),
        (
            {
                "base": "ellipse",
                "grid": {
                    "plant.friction": [0.1 + i / 1000 for i in range(1000)],
                    "ilc.trials": list(range(1, 1001)),
                },
            },
            "the sweep asks for 1000000 runs; at most 10000",
        ),
        (
            {
                "base": "ellipse",
                "random": {"f": {"key": "plant.friction", "dist": "uniform", "low": 0.1,
                                 "high": 1.0, "count": 10**9, "seed": 0}},
            },
            "random.f.count asks for 1000000000 runs",
        ),
    ],
)  # fmt: skip
def test_sweep_size_and_name_refused_before_planning(raw, words):
    with pytest.raises(JetracerError) as err:
        parse_sweep(raw, "s.toml", ".")
    assert words in str(err.value) and "\n" not in str(err.value)


# -- the CLI on bad files and arguments: one line, exit 2, nothing written ----------------

from scenarios import cli  # noqa: E402


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A small finished kinematic run (fixed step, 0.05 s) and a diverged one."""
    base = tmp_path_factory.mktemp("runs")
    common = ["--quiet", "--no-figures", "--no-recording", "--set", "plant.integrator='fixed'"]
    common += ["--set", "plant.control_period=0.05"]
    assert cli.main(["run", "ellipse", "--trials", "3", "--out", str(base / "ok"), *common]) == 0
    # gain scale 100: the input grows ~100x per trial, far beyond the car's limits
    diverged = ["--set", "learning.gain_scale=100", "--out", str(base / "div")]
    assert cli.main(["run", "ellipse", "--trials", "6", *common, *diverged]) == 0
    return base


def _damaged(base, name: str, summary: bytes | None = None, trials: bytes | None = None):
    import shutil

    d = base / name
    shutil.copytree(base / "ok", d, dirs_exist_ok=True)
    if summary is not None:
        (d / "summary.json").write_bytes(summary)
    if trials is not None:
        (d / "trials.npz").write_bytes(trials)
    return d


def _fails_in_one_line(capsys, argv, words) -> None:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("jetracer-ilc: error: "), err
    assert words in err, err


@pytest.mark.parametrize(
    ("summary", "trials", "words"),
    [
        (b"", None, "is not valid JSON"),
        (b'{"status": "finished"', None, "is not valid JSON"),
        (b"\xff\xfe{}", None, "is not a UTF-8 text file"),
        (b"[1, 2]", None, "not a JSON object"),
        (b'{"status": "converged", "plant": "x"}', None, "no dict 'config'"),
        (None, b"", "is damaged or not a trials file"),
        (None, b"PK\x03\x04 truncated", "is damaged or not a trials file"),
    ],
)
def test_compare_and_export_refuse_damaged_run_files(finished_run, capsys, summary, trials, words):
    d = _damaged(finished_run, f"bad{abs(hash((summary, trials)))}", summary, trials)
    before = sorted(p.name for p in d.iterdir())
    if trials is None:
        _fails_in_one_line(capsys, ["compare", str(d)], words)
    _fails_in_one_line(capsys, ["export", str(d)], words)
    assert sorted(p.name for p in d.iterdir()) == before  # no schedule.csv


def test_export_gate_refuses_a_diverged_trial(finished_run, capsys):
    div = finished_run / "div"
    _fails_in_one_line(capsys, ["export", str(div)], "not exported, unsafe for the car: ")
    assert not (div / "schedule.csv").exists()
    # --allow-unsafe writes it, saying why in the first line
    assert cli.main(["export", str(div), "--allow-unsafe"]) == 0
    first = (div / "schedule.csv").read_text().splitlines()[0]
    assert first.startswith("# UNSAFE (--allow-unsafe): ") and "vehicle.speed_max" in first
    # a finished trial within the limits is written as before (the paper's ellipse on the
    # unicycle needs at most 16.7 deg of steering, NOTES fact 5)
    assert cli.main(["export", str(finished_run / "ok")]) == 0
    assert (finished_run / "ok" / "schedule.csv").read_text().startswith("t,v,delta,")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--period", "inf"], "--period must lie in [0.0001, 1]"),
        (["--period", "nan"], "--period must lie in"),
        (["--period", "0"], "--period must lie in"),
        (["--out", "{tmp}"], "is a directory"),
        (["--out", "{tmp}/missing/s.csv"], "does not exist"),
    ],
)
def test_export_arguments(finished_run, capsys, tmp_path, argv, words):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    _fails_in_one_line(capsys, ["export", str(finished_run / "ok"), *argv], words)


def test_cli_arguments_checked_before_any_work(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    _fails_in_one_line(
        capsys, ["run", "ellipse", "--connect", "not a url"], "is not a rerun viewer URL"
    )
    _fails_in_one_line(
        capsys, ["validate-model", "--out", str(tmp_path / "file")], "is not a directory"
    )
    _fails_in_one_line(
        capsys, ["compare", str(tmp_path), "--out", str(tmp_path / "file")], "not a directory"
    )
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "ellipse"\n[set]\n"ilc.trials" = 1\n')
    _fails_in_one_line(
        capsys,
        ["sweep", str(sweep), "--scheduler", "foo", "--out", str(tmp_path / "sw")],
        "is not a Dask scheduler",
    )
    assert not (tmp_path / "sw").exists()


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"x,y\n0,0\n1,nan\n2,1\n3,0\n", "must hold finite numbers"),
        (b"x,y\n0,0\n1,inf\n2,1\n3,0\n", "must hold finite numbers"),
        (b"x,y\n0,0\n1,1e300\n2,1\n3,0\n", "at most 10000"),
        (b"\xff\xfe0,0\n1,1\n", "is not a UTF-8 text file"),
    ],
)
def test_waypoint_files(tmp_path, content, words):
    path = tmp_path / "w.csv"
    path.write_bytes(content)
    over = {"reference.kind": "waypoints", "reference.file": str(path), "reference.duration": 9.0}
    with pytest.raises(JetracerError, match=words.replace("(", r"\(")):
        config.load("ellipse", over)


def test_a_diverged_run_finishes_with_its_summary(finished_run):
    from sim.run.rundir import load_summary

    s = load_summary(finished_run / "div")
    assert s["status"] == "diverged" and len(s["trials"]) == 6
