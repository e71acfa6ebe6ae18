"""The README documents what the code has: every scenario key, every built-in, the two
commands (issue 3 item 6: "Document every key in the README with its unit and default")."""

import re
import subprocess
import sys
import tomllib
from pathlib import Path

from sim.scenario import config

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
SCENARIOS_DOC = (ROOT / "docs" / "scenarios.md").read_text()


def test_every_scenario_key_is_in_the_scenarios_doc():
    # The table is `jetracer-ilc run --keys`; a key added without regenerating it fails here.
    assert config.key_table_markdown() in SCENARIOS_DOC


def test_every_builtin_scenario_is_named_and_is_a_file_in_scenarios():
    # Where a reader looks (issue 11 item 4): scenarios/<name>.toml, named in the README and
    # in docs/scenarios.md; no launcher script beside it (`jetracer-ilc run NAME` runs it).
    assert config.BUILTINS, "no scenarios/*.toml"
    for name in config.BUILTINS:
        assert f"`{name}`" in README, name
        assert f"`{name}`" in SCENARIOS_DOC, name
        assert (ROOT / "scenarios" / f"{name}.toml").is_file(), name
        assert not (ROOT / "scenarios" / f"{name}.py").exists(), name


def _two_commands_block() -> str:
    section = README.split("## Two commands", 1)[1]
    return section.split("```sh", 1)[1].split("```", 1)[0]


def test_the_two_commands(tmp_path):
    # What the README's two commands say they do, against what they do.
    block = _two_commands_block()
    lines = [ln for ln in block.splitlines() if ln and not ln.startswith("#")]
    assert lines == [
        "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/jetracer-ilc run "
        "ellipse_robot",
        "python3 -m venv .venv && .venv/bin/pip install -c constraints.txt -e "
        '".[test]" && .venv/bin/python -m pytest',
    ]
    # command 2: the constraints file and the "test" extra exist, the extra brings pytest;
    # command 1: the console script
    assert (ROOT / "constraints.txt").is_file()
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert any(d.startswith("pytest") for d in meta["optional-dependencies"]["test"])
    assert meta["scripts"]["jetracer-ilc"] == "scenarios.cli:main"
    # "the main job: the paper's ellipse at robot speed on the MuJoCo JetRacer, 50 ILC trials"
    main_job = config.load("ellipse_robot")
    assert re.search(r"on the MuJoCo JetRacer,\s+#?\s*50 ILC trials", block)
    assert main_job.plant.kind == "mujoco" and main_job.ilc.trials == 50
    # "writes runs/ellipse_robot-mujoco/ {recording.rrd, summary.json, trials.npz,
    # scenario.toml, figures/}": command 1 as written, one trial (--trials 1), in a scratch
    # folder; the folder it writes holds exactly those entries.
    listed = re.search(r"writes (runs/\S+/)\s*#?\s*\{([^}]*)\}", block)
    assert listed, block
    names = sorted(n.strip() for n in listed.group(2).split(","))
    r = subprocess.run(
        [sys.executable, "-m", "scenarios", "run", "ellipse_robot", "--trials", "1", "--quiet"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    out = tmp_path / listed.group(1)
    assert sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir()) == names
    assert [p.name for p in tmp_path.iterdir()] == ["runs"]  # nothing written beside it
