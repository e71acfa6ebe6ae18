"""Built-in scenarios as files and `base` (issue 11 item 4): each built-in is one TOML file of
scenarios/, a scenario file may start from a base, merged the way a sweep's [set] changes its
base (sim/scenario/scenario_files.py, docs/scenarios.md)."""

import json
import re
import tomllib
from pathlib import Path

import pytest

from ilc.errors import JetracerError
from scenarios.cmd_run import _description
from sim.scenario import config, scenario_files

ROOT = Path(__file__).resolve().parent.parent
# The tables the built-ins had when they were a dict in sim/scenario/config.py (before this change).
BEFORE = json.loads((ROOT / "tests" / "data" / "builtin_tables_481257e.json").read_text())
# Issue 6's disturbances: each is ellipse_robot with one change.
DISTURBANCES = ("ellipse_fast", "ellipse_wet", "ellipse_wet_moving", "ellipse_friction_random",
                "ellipse_camera", "ellipse_payload")  # fmt: skip
PATCH = {"x_min": 0.0, "x_max": 1.0, "y_min": 0.0, "y_max": 1.0, "friction": 0.2}


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_every_builtin_is_the_table_it_was():
    # Each old built-in's file, with its base merged in, gives the old table exactly: compared
    # as JSON text, so an int written where a float was (1 for 1.0) fails too. The resolved
    # scenario then follows (parse is a function of the table): checked as well.
    # (A built-in added since has no old table; one removed fails here on purpose.)
    assert set(BEFORE["tables"]) <= set(config.BUILTINS)
    for name, old in BEFORE["tables"].items():
        s = config.load(name)
        assert json.dumps(s.user, sort_keys=True) == json.dumps(old, sort_keys=True), name
        again = config.parse(old, f"built-in scenario '{name}'")
        assert again.to_dict() == s.to_dict(), name


def test_builtin_names_come_from_the_folder_sorted():
    stems = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    assert config.BUILTINS == scenario_files.builtin_names() == tuple(stems)
    assert stems, "no scenarios/*.toml"
    # `jetracer-ilc run --help` and the unknown-name error list them in that order.
    assert ", ".join(stems) in _description()
    with pytest.raises(JetracerError, match=", ".join(stems)):
        config.load("ellipse_wte")


def test_base_merges_tables_key_by_key_like_a_sweeps_set(tmp_path):
    # [plant] friction joins ellipse_robot's plant.kind; the expected scenario is the base
    # with the same keys given as --set overrides (the route a sweep's [set] takes).
    f = _write(
        tmp_path / "a.toml",
        'base = "ellipse_robot"\n[plant]\nfriction = 0.5\n[ilc]\ntrials = 3\n',
    )
    s = config.load(str(f))
    assert s.plant.kind == "mujoco" and s.plant.friction == 0.5 and s.ilc.law == "dlrp"
    assert s.name == "ellipse_robot"  # not set here: the base's name, like any other key
    want = config.load("ellipse_robot", {"plant.friction": 0.5, "ilc.trials": 3})
    assert s.to_dict() == want.to_dict()
    assert "base" not in s.user and s.source == f"{f} on base ellipse_robot"


def test_base_arrays_of_tables_and_lists_are_replaced_whole(tmp_path):
    # ellipse_wet_moving has two patches; one [[plant.patches]] here replaces both (a sweep's
    # "plant.patches" = [...] does the same), and a list replaces a list.
    patch = "".join(f"{k} = {v}\n" for k, v in PATCH.items())
    f = _write(
        tmp_path / "one_patch.toml",
        f'base = "ellipse_wet_moving"\nname = "one"\n[[plant.patches]]\n{patch}',
    )
    s = config.load(str(f))
    assert len(s.plant.patches) == 1 and s.plant.patches[0].friction == 0.2
    want = config.load("ellipse_wet_moving", {"plant.patches": [PATCH], "name": "one"})
    assert s.to_dict() == want.to_dict()
    text = 'base = "ellipse_friction_random"\n[plant]\nfriction_random = [0.5, 0.6]\n'
    g = _write(tmp_path / "mu.toml", text)
    assert config.load(str(g)).plant.friction_random == (0.5, 0.6)


def test_base_chain_nearest_file_wins_and_paths_are_relative_to_each_file(tmp_path, monkeypatch):
    # top.toml -> lib/mid.toml -> ellipse_fast -> ellipse_robot. mid sets a waypoint path
    # relative to lib/; loaded from another working folder, it still finds lib/path.csv.
    _write(tmp_path / "lib" / "path.csv", "x,y\n0,0\n1,0\n1,1\n0,1\n")
    _write(
        tmp_path / "lib" / "mid.toml",
        'base = "ellipse_fast"\nname = "mid"\n[reference]\nkind = "waypoints"\n'
        'file = "path.csv"\nduration = 20.0\n[ilc]\ntrials = 4\n',
    )
    top = _write(tmp_path / "top.toml", 'base = "lib/mid.toml"\nname = "top"\n[ilc]\ntrials = 2\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    s = config.load(str(top))
    assert s.name == "top" and s.ilc.trials == 2  # top over mid
    assert s.reference.kind == "waypoints" and s.reference.duration == 20.0  # mid over fast
    assert s.reference.file == str((tmp_path / "lib" / "path.csv").resolve())
    assert s.plant.kind == "mujoco" and s.ilc.law == "dlrp"  # from ellipse_robot
    lib = (tmp_path / "lib" / "mid.toml").resolve()
    assert s.source == f"{top} on base {lib} on base ellipse_fast on base ellipse_robot"


@pytest.mark.parametrize(
    "files, match",
    [
        ({"a.toml": 'base = "a.toml"'}, r"a.toml: base cycle .*a.toml -> .*a.toml; a scenario"),
        (
            {"a.toml": 'base = "sub/b.toml"', "sub/b.toml": 'base = "../a.toml"'},
            r"a.toml: base cycle .*a.toml -> .*sub/b.toml -> .*a.toml;",
        ),
        (
            {"a.toml": 'base = "ellipse_wte"'},
            r"base 'ellipse_wte' is neither a built-in scenario \(ellipse, ellipse_camera, .*"
            r"u_shape\) nor a file \(looked for .*ellipse_wte\)",
        ),
        ({"a.toml": "base = 3"}, "base must be a built-in scenario name .* got 3"),
        ({"a.toml": 'base = "b.toml"', "b.toml": "base = ["}, "b.toml is not valid TOML"),
        ({"a.toml": 'base = "ellipse"\n[plant]\nfrction = 1.0'}, "unknown key 'plant.frction'"),
    ],
)
def test_bad_base_is_one_line_naming_the_problem(tmp_path, files, match):
    for rel, text in files.items():
        _write(tmp_path / rel, text + "\n")
    with pytest.raises(JetracerError, match=match) as err:
        config.load(str(tmp_path / "a.toml"))
    assert "\n" not in str(err.value)


def test_cli_refuses_a_base_cycle_in_one_line_writing_nothing(tmp_path, cli):
    f = _write(tmp_path / "loop.toml", 'base = "loop.toml"\n')
    out = tmp_path / "run"
    proc = cli("run", str(f), "--out", str(out))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"jetracer-ilc: error: {f}: base cycle {f} -> {f.resolve()}; "
        "a scenario cannot be its own base"
    ]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["loop.toml"]


def test_written_scenario_toml_runs_again_to_the_same_scenario(tmp_path):
    # A run directory's scenario.toml holds the merged table without `base`, so it stands on
    # its own: loaded again (from another folder), it resolves to the same scenario.
    f = _write(tmp_path / "src" / "a.toml", 'base = "ellipse_wet"\n[ilc]\ntrials = 2\n')
    for source in (*config.BUILTINS, str(f)):
        s = config.load(source, {"seed": 7})
        text = config.scenario_file(s)
        assert "base" not in tomllib.loads(text), source
        copy = _write(tmp_path / "run" / f"{s.name}.toml", text)
        assert config.load(str(copy)).to_dict() == s.to_dict(), source


def test_builtin_files_say_what_they_are_and_derived_ones_name_their_base():
    for name in config.BUILTINS:
        text = (ROOT / "scenarios" / f"{name}.toml").read_text()
        assert re.match(rf"# {name}\b", text), name  # the comment: what it is and why
        raw = tomllib.loads(text)
        assert raw["name"] == name, name
        if name in DISTURBANCES:
            assert raw["base"] == "ellipse_robot", name
            assert "plant" not in raw or "kind" not in raw["plant"], name


def test_a_sweep_over_a_file_with_a_base(tmp_path):
    # sweep base -> scenario file -> built-in: the sweep's runs are the file's merged table
    # with the [set] and axis keys on top, as `jetracer-ilc run FILE --set ...` gives them.
    from sim.sweeps.sweep import load_sweep, plan

    _write(tmp_path / "scen" / "fixed.toml", 'base = "ellipse"\n[plant]\nintegrator = "fixed"\n')
    sweep = _write(
        tmp_path / "s.toml",
        'name = "s"\nbase = "scen/fixed.toml"\n[set]\n"ilc.trials" = 2\n'
        '[grid]\n"plant.friction" = [0.5, 0.7]\n',
    )
    runs = plan(load_sweep(sweep))
    for run, mu in zip(runs, (0.5, 0.7), strict=True):
        want = config.load(
            str(tmp_path / "scen" / "fixed.toml"), {"ilc.trials": 2, "plant.friction": mu}
        )
        assert run.scenario.to_dict() == want.to_dict()
        assert run.scenario.plant.integrator == "fixed" and run.scenario.name == "ellipse"
