"""The command line answers help, version, --keys and bad arguments without loading the
numerical stack (issue 14): what it imports is checked here, how long it takes is measured
in bench/bench_cli.py."""

import json
import subprocess
import sys

import pytest

PROBE = """
import json, sys
from scenarios.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
heavy = ("numpy", "scipy", "cvxpy", "mujoco", "rerun", "matplotlib", "sim.run.runner")
sys.stderr.write("\\nLOADED " + json.dumps([m for m in heavy if m in sys.modules]) + "\\n")
sys.exit(code)
"""


def loaded(*args: str) -> tuple[int, list[str]]:
    r = subprocess.run(
        [sys.executable, "-c", PROBE, *args], capture_output=True, text=True, timeout=120
    )
    line = [x for x in r.stderr.splitlines() if x.startswith("LOADED ")][-1]
    return r.returncode, json.loads(line.removeprefix("LOADED "))


@pytest.mark.parametrize(
    "args",
    [
        ("--help",),
        ("--version",),
        ("design", "--help"),
        ("sweep", "--help"),
        ("run", "ellipse", "--trials", "x"),  # argparse rejects it: exit 2
        ("nosuch",),
    ],
)
def test_help_version_and_bad_arguments_load_nothing_numerical(args):
    code, mods = loaded(*args)
    assert code in (0, 2)
    assert mods == [], mods


def test_keys_and_a_bad_scenario_need_the_schema_but_no_solver_or_plant():
    # --keys and run --help (which names the built-ins) read the scenario schema
    # (sim.scenario.config, which needs numpy through its bounds); a scenario rejected by its
    # schema fails before the run machinery is imported.
    for args in (
        ("run", "--help"),
        ("run", "--keys"),
        ("run", "nosuch-scenario"),
        ("run", "ellipse", "--set", "ilc.trials=0"),
    ):
        code, mods = loaded(*args)
        assert code in (0, 2), args
        assert not {"scipy", "cvxpy", "mujoco", "rerun", "matplotlib", "sim.run.runner"} & set(
            mods
        ), (
            args,
            mods,
        )
