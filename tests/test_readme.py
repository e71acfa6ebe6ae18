"""The README documents what the code has: every scenario key, every built-in, the two
commands (issue 3 item 6: "Document every key in the README with its unit and default")."""

from pathlib import Path

from sim import config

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


def test_the_two_commands():
    assert "jetracer-ilc run ellipse_robot" in README
    assert 'pip install -c constraints.txt -e ".[test]" && .venv/bin/python -m pytest' in README
