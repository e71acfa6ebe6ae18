"""The package as a user installs it: sdist and wheel built by `python -m build`, the wheel
installed into a fresh virtual environment outside the source tree, the MuJoCo car run from
there (issue 15: a non-editable install used to lack the model and sim/figures)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
VERSION = PYPROJECT["project"]["version"]
# What a wheel must carry beyond the modules: the car, the built-in scenarios, the licence,
# the typing marker.
BUILTIN_FILES = tuple(f"scenarios/{p.name}" for p in sorted((REPO / "scenarios").glob("*.toml")))
DATA = ("sim/models/jetracer.xml", "sim/robots/diffdrive/diffdrive.xml", "ilc/py.typed",
        "sim/py.typed", "scenarios/py.typed", *BUILTIN_FILES)  # fmt: skip


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    """sdist and wheel built from the source tree, as `python -m build` does (isolated
    build environment with the build-system requirements of pyproject.toml). Built from a
    copy without the editable install's *.egg-info: setuptools takes that folder's
    SOURCES.txt as the file list, so a stale one would carry files (the built-in scenarios,
    the car) into the wheel that pyproject.toml's package data does not name."""
    out = tmp_path_factory.mktemp("dist")
    src = tmp_path_factory.mktemp("src") / "jetracer-ilc"
    junk = (".git", ".venv", "*.egg-info", "build", "dist", "runs", "__pycache__", ".*_cache")
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(*junk, ".hypothesis", "*.rrd"))
    proc = subprocess.run(
        [sys.executable, "-m", "build", "--outdir", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    # setuptools' deprecation of the table form of `license` (no build from 2027 on).
    assert "License classifiers are deprecated" not in proc.stdout + proc.stderr
    assert "project.license` as a TOML table is deprecated" not in proc.stdout + proc.stderr
    return out


@pytest.mark.slow
def test_wheel_and_sdist_carry_model_license_and_typing(dist):
    (whl,) = dist.glob("*.whl")
    (sdist,) = dist.glob("*.tar.gz")
    names = set(zipfile.ZipFile(whl).namelist())
    for name in DATA:
        assert name in names, name
    assert f"jetracer_ilc-{VERSION}.dist-info/licenses/LICENSE" in names
    # Every subpackage, not only the three top levels the old package list named.
    assert "sim/figures/__init__.py" in names
    meta = zipfile.ZipFile(whl).read(f"jetracer_ilc-{VERSION}.dist-info/METADATA").decode()
    assert "License-Expression: MIT" in meta.splitlines()
    members = {m.split("/", 1)[1] for m in tarfile.open(sdist).getnames() if "/" in m}
    assert {"LICENSE", *DATA} <= members


@pytest.mark.slow
def test_wheel_runs_the_mujoco_car_outside_the_source_tree(dist, tmp_path):
    """A fresh venv holding only the wheel; the third-party dependencies come from the test
    environment's site-packages through a .pth line (nothing downloaded). A .pth line adds
    a folder without running the .pth files inside it, so the test environment's editable
    install of this project stays invisible: the checks below prove it."""
    (whl,) = dist.glob("*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    Path(site, "test_env_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
         "--no-index", str(whl)],
        check=True,
        timeout=300,
    )  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    work = tmp_path / "work"
    work.mkdir()

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(args, cwd=work, env=env, capture_output=True, text=True, timeout=600)

    where = run(
        str(py),
        "-c",
        "import sim, scenarios; from sim.robots.jetracer.plant import DEFAULT_MODEL_PATH as m; "
        "print(sim.__file__); print(scenarios.__file__); print(m)",
    )
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(site), line  # the wheel's copy, not the source tree
    assert Path(where.stdout.split()[2]).is_file()
    # The built-ins are read from the wheel's scenarios/*.toml: the same names, and one made
    # from a base (ellipse_payload: base = "ellipse_robot") resolves as from the source tree.
    from sim.scenario import config

    builtins = run(
        str(py),
        "-c",
        "import json; from sim.scenario import config, scenario_files as f; "
        "print(f.builtin_dir()); "
        "print(json.dumps([config.BUILTINS, config.load('ellipse_payload').to_dict()]))",
    )
    assert builtins.returncode == 0, builtins.stderr
    folder, listed = builtins.stdout.splitlines()
    assert Path(folder).is_relative_to(site), folder
    names, payload = json.loads(listed)
    assert tuple(names) == config.BUILTINS and len(names) == len(BUILTIN_FILES) > 0
    assert payload == json.loads(json.dumps(config.load("ellipse_payload").to_dict()))

    cli = str(venv / "bin" / "jetracer-ilc")
    version = run(cli, "--version")
    assert version.returncode == 0 and version.stdout.strip() == f"jetracer-ilc {VERSION}"
    # Two trials of the README's main job (the MuJoCo car) with its figures: the model and
    # sim.figures must come from the wheel.
    proc = run(cli, "run", "ellipse_robot", "--trials", "2", "--no-recording", "--out", "run")
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["plant"] == "mujoco" and len(summary["trials"]) == 2
    assert summary["versions"]["jetracer-ilc"] == VERSION
    assert any((work / "run" / "figures").glob("*.png"))
    assert sorted(p.name for p in work.iterdir()) == ["run"]  # nothing written beside it
