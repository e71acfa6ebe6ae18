"""`jetracer-ilc robustness` (issue 24 item 4): a run's learned schedule played open loop on
cars drawn from a spread. What is checked against an independent source:

- the nominal car is the run's own car: its error is what `replay` of the same exported
  schedule gives on the run's scenario (a separate command and code path), to the bit;
- each drawn car is that car: a car's row equals `replay` with the car's keys set;
- physics: a steering trim b adds v tan(b) / L to the yaw rate of an open-loop schedule
  (eq. 24 with delta + b), so the heading error and with it the path error grow with |b|
  on either side of b = 0;
- the table's median / 90th percentile / worst are numpy's percentiles of cars.csv, its
  rank correlations scipy's Spearman;
- the same seed gives the same table on one local worker and on a Dask cluster of two.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import run_cli

from sim.sweeps.robustness import _pearson, _ranks, draw_cars, parse_spread

TRIM = "plant.car.steering_trim"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    # ellipse_robot, 3 trials: a learned (not yet converged) schedule; 28 s of MuJoCo per car
    out = tmp_path_factory.mktemp("rob") / "run"
    r = run_cli(
        "run", "ellipse_robot", "--trials", "3", "--out", str(out), "--no-recording",
        "--no-figures",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out


def _cars(folder):
    with (folder / "cars.csv").open() as fh:
        return list(csv.DictReader(fh))


def _robustness(run_dir, out, *args):
    r = run_cli("robustness", str(run_dir), "--out", str(out), "--quiet", *args)
    assert r.returncode == 0, r.stderr
    return json.loads((out / "summary.json").read_text())


def _replayed(tmp_path, run_dir, schedule, name, *sets):
    out = tmp_path / name
    r = run_cli(
        "replay", str(schedule), "--scenario", str(run_dir / "scenario.toml"), "--out", str(out),
        "--no-recording", "--no-figures", "--set", "measurement.enabled=false", *sets,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads((out / "summary.json").read_text())["trials"][-1]["rms_position_error"]


def test_nominal_and_drawn_cars_are_what_replay_gives(tmp_path, run_dir):
    out = tmp_path / "trim"
    summary = _robustness(run_dir, out, "--cars", "6", "--spread", f"{TRIM}=-0.04:0.04")
    st = summary["stats"]
    schedule = out / "schedule.csv"
    assert st["nominal"] == _replayed(tmp_path, run_dir, schedule, "nominal")
    rows = _cars(out)
    car = rows[0]
    assert float(car["rms_position_error_m"]) == _replayed(
        tmp_path, run_dir, schedule, "car1", "--set", f"{TRIM}={car[TRIM]}"
    )
    # The trim's effect (module docstring): error grows with |b| on each side of 0.
    b = np.array([float(r[TRIM]) for r in rows])
    e = np.array([float(r["rms_position_error_m"]) for r in rows])
    for side in (b > 0, b < 0):
        order = np.argsort(np.abs(b[side]))
        assert np.all(np.diff(e[side][order]) > 0), (b[side][order], e[side][order])
    assert np.all(e > st["nominal"])
    # the table is the cars' distribution
    assert st["median"] == pytest.approx(np.percentile(e, 50), rel=1e-15)
    assert st["p90"] == pytest.approx(np.percentile(e, 90), rel=1e-15)
    assert st["worst"] == e.max() and st["held"] == int(np.sum(e <= 0.03))
    # the rank correlations are scipy's Spearman (an independent implementation)
    from scipy.stats import spearmanr

    key = summary["by_key"][0]
    assert key["spearman"] == pytest.approx(spearmanr(b, e).statistic, abs=1e-12)
    assert key["spearman_off_centre"] == pytest.approx(spearmanr(np.abs(b), e).statistic, abs=1e-12)
    assert (out / "figures" / "robustness.png").stat().st_size > 10_000
    assert "| nominal car | median |" in (out / "report.md").read_text()


def test_same_table_on_one_local_worker_and_a_dask_cluster_of_two(tmp_path, run_dir):
    pytest.importorskip("distributed")
    args = ("--cars", "3", "--seed", "7")  # the default envelope, five keys
    _robustness(run_dir, tmp_path / "local", *args, "--workers", "1")
    _robustness(run_dir, tmp_path / "dask", *args, "--scheduler", "local:2")
    local, dask = _cars(tmp_path / "local"), _cars(tmp_path / "dask")
    assert local == dask
    assert len(local) == 3 and len(local[0]) == 1 + 5 + 3  # car, 5 keys, 2 errors, failed


def test_draws_are_seeded_uniform_and_in_range():
    spreads = [parse_spread("plant.friction=0.5:1.0"), parse_spread(f"{TRIM}=0.01")]
    a, b = draw_cars(spreads, 1000, 3), draw_cars(spreads, 1000, 3)
    assert np.array_equal(a, b) and not np.array_equal(a, draw_cars(spreads, 1000, 4))
    assert a[:, 0].min() >= 0.5 and a[:, 0].max() < 1.0 and np.all(a[:, 1] == 0.01)
    # uniform on [0.5, 1): mean 0.75, sd 0.5 / sqrt(12) / sqrt(1000) = 4.6e-3; 4 sd
    assert abs(a[:, 0].mean() - 0.75) < 4 * 0.5 / math.sqrt(12 * 1000)


def test_rank_correlation_by_hand():
    # ties take their mean rank: [3, 1, 2, 2] -> [4, 1, 2.5, 2.5]
    assert _ranks(np.array([3.0, 1.0, 2.0, 2.0])).tolist() == [4.0, 1.0, 2.5, 2.5]
    assert _ranks(np.array([math.inf, 0.1, 0.2])).tolist() == [3.0, 1.0, 2.0]
    # Spearman of a monotone pair is 1, of x and x^2 on a symmetric grid 0 (the tied
    # pairs -a, a share a rank, so the ranks are even in x)
    x = np.arange(-5.0, 6.0)
    assert _pearson(_ranks(x), _ranks(x**3)) == pytest.approx(1.0, abs=1e-15)
    assert _pearson(_ranks(x), _ranks(x**2)) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("--spread", "plant.car.steering_trim"), "give KEY=LO:HI"),
        (("--spread", "plant.car.steering_trim=0.1:0.0"), "LO 0.1 is above HI 0"),
        (("--spread", "plant.car.trim=0:0.1"), "unknown key"),
        (("--spread", "plant.car.steering_trim=0:0.5"), "plant.car.steering_trim"),
        (("--cars", "0"), "--cars must lie in"),
        (("--within", "-1"), "--within must be"),
    ],
)
def test_bad_arguments_one_line_nothing_written(tmp_path, run_dir, args, says):
    out = tmp_path / "out"
    r = run_cli("robustness", str(run_dir), "--out", str(out), *args)
    assert r.returncode == 2, r.stderr
    assert says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.tmp-*"))


def test_kinematic_run_and_missing_run_refused(tmp_path):
    r = run_cli("robustness", str(tmp_path / "nosuch"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    run = tmp_path / "kin"
    k = run_cli("run", "ellipse", "--trials", "1", "--out", str(run), "--no-recording",
                "--no-figures")  # fmt: skip
    assert k.returncode == 0, k.stderr
    r = run_cli("robustness", str(run), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "the cars are MuJoCo cars" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
