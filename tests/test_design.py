"""Per-sector design (ilc.design) against the paper's Sec. 4 gains, the JSON shape, and the
`design` CLI subcommand (scenarios.cmd_design)."""

import argparse
import json
import subprocess
import sys

import numpy as np
import pytest

from ilc import paper
from ilc.design import design_gains
from ilc.errors import JetracerError
from ilc.update import GainSchedule
from scenarios import cli, cmd_design

# Symmetry makes the paper's zero entries exact zeros of the analytic centre; numerically
# the face is exact to rounding, so "zero" means below 1e-6 of the largest gain entry.
ZERO = 1e-6


def _snap(K: np.ndarray) -> np.ndarray:
    return np.where(np.abs(K) < ZERO * np.abs(K).max(), 0.0, K)


@pytest.mark.parametrize("lemma", [2, 3])
def test_single_polytope_is_mostly_zero_filled(lemma):
    # Paper Sec. 4, one polytope over {pi/4, 3pi/4, 5pi/4, 7pi/4}:
    # K1 = [[0,0,0],[0,0,-0.0817]], K2 = [[0,0,0],[0,0,0.4525]]. Same zero pattern and
    # signs (docs/theory.md §6), not the same digits.
    d = design_gains(1, 4, lemma=lemma)
    (s,) = d.sectors
    np.testing.assert_allclose(s.vertices, np.pi / 4 * np.array([1, 3, 5, 7]), atol=1e-12)
    for K, ref in ((s.K1, paper.K1_SINGLE), (s.K2, paper.K2_SINGLE)):
        assert np.abs(K).max() == pytest.approx(abs(K[1, 2]))  # the theta entry dominates
        assert np.abs(K[:, :2]).max() < ZERO * abs(K[1, 2])  # position columns negligible
        assert np.array_equal(np.sign(_snap(K)), np.sign(ref))
    assert not s.strictly_feasible and s.margin == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("lemma", [2, 3])
def test_quadrant_controllers_have_paper_zero_pattern_and_signs(lemma):
    # Paper Sec. 4 quadrant gains (docs/theory.md §6): first rows follow (sign cos,
    # sign sin) of the quadrant, K1 negative (damping), K2 positive; the theta column only
    # in the omega row. ilc.paper.paper_quadrant_gains extends quadrants 1-2 to all four.
    d = design_gains(4, lemma=lemma)
    P1, P2 = paper.paper_quadrant_gains()
    for s in d.sectors:
        assert np.array_equal(np.sign(_snap(s.K1)), np.sign(P1[s.index])), s.index
        assert np.array_equal(np.sign(_snap(s.K2)), np.sign(P2[s.index])), s.index
        # the quadrant centre lies on a diagonal: |K[0,0]| = |K[0,1]| (paper: 0.0809/0.0809,
        # 0.2133/0.2132); mirror symmetry of the problem, so to 1e-6 relative
        for K in (s.K1, s.K2):
            assert abs(K[0, 0]) == pytest.approx(abs(K[0, 1]), rel=1e-6)
        assert not s.strictly_feasible
    # the four designs are rotations of one another: K_q = K_0 R(q pi/2)' (rotational
    # symmetry of the plant, B(th + phi) = R(phi) B(th)); to solver-independent rounding
    for s in d.sectors:
        phi = s.index * np.pi / 2
        R = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
        np.testing.assert_allclose(s.K1, d.sectors[0].K1 @ R.T, atol=1e-6)
        np.testing.assert_allclose(s.K2, d.sectors[0].K2 @ R.T, atol=1e-6)


def test_two_vertices_per_sector_cannot_learn_position():
    # Facial reduction: two distinct vertices in one sector make both heading normals
    # unlearnable, so the common gains have zero position columns (ilc.lmi docstring).
    d = design_gains(4, 2)
    for s in d.sectors:
        for K in (s.K1, s.K2):
            assert np.abs(K[:, :2]).max() < ZERO * np.abs(K).max()
        assert s.lmi.removed_dims == (5, 5)


def test_to_dict_shape_and_certificate_values():
    d = design_gains(4)
    out = json.loads(json.dumps(d.to_dict()))
    assert set(out) == {"lemma", "solver", "sectors"}
    assert out["lemma"] == 2 and out["solver"] == "CLARABEL"
    assert [s["index"] for s in out["sectors"]] == [0, 1, 2, 3]
    s0 = out["sectors"][0]
    required = {
        "index",
        "lo",
        "hi",
        "vertices",
        "K1",
        "K2",
        "margin",
        "strictly_feasible",
        "certificate",
    }
    assert set(s0) == required  # exactly the shape of issue 2
    assert s0["lo"] == 0.0 and s0["hi"] == pytest.approx(np.pi / 2, abs=1e-6)
    assert s0["vertices"] == [pytest.approx(np.pi / 4, abs=1e-6)]
    assert np.shape(s0["K1"]) == (2, 3) and np.shape(s0["K2"]) == (2, 3)
    # docs/theory.md §5 items 1-3 for every sector: margin 0, rank condition fails, rho 1, G(0) = I
    assert s0["margin"] == 0.0 and s0["strictly_feasible"] is False
    c = s0["certificate"]
    assert c["rank_condition"] is False and c["rho_learning"] == 1.0 and c["max_rho_G"] == 1.0
    assert "NOT certified" in c["explanation"]


def test_schedule_and_determinism():
    a, b = design_gains(4), design_gains(4)
    assert a.to_dict() == b.to_dict()
    sch = a.schedule
    assert isinstance(sch, GainSchedule) and sch.K1.shape == (4, 2, 3)
    np.testing.assert_array_equal(sch.K2[2], a.sectors[2].K2)


def test_explicit_vertex_angles():
    # Two sectors [0, pi), [pi, 2 pi), one vertex each at the angle given. The plant's
    # rotational symmetry B(th + phi) = R(phi) B(th) (test above) fixes each sector's gains
    # by hand from the quadrant-1 design at pi/4: K(th) = K(pi/4) R(th - pi/4)'; to the
    # same 1e-6 (measured 4e-8). And one vertex learns dead-beat on its input directions:
    # K2 B(th) = I with B(th) = [[cos th, 0], [sin th, 0], [0, 1]] (eq. 23), i.e. K2 is the
    # pseudo-inverse of B(th), to 1e-6 (measured 2e-9). A wrong vertex angle fails both.
    d = design_gains(2, vertex_angles=[0.5, 4.0])
    assert [s.vertices for s in d.sectors] == [(0.5,), (4.0,)]
    assert [(s.lo, s.hi) for s in d.sectors] == [(0.0, np.pi), (np.pi, 2 * np.pi)]
    ref = design_gains(4).sectors[0]
    for s in d.sectors:
        th = s.vertices[0]
        phi = th - np.pi / 4
        R = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
        np.testing.assert_allclose(s.K1, ref.K1 @ R.T, atol=1e-6)
        np.testing.assert_allclose(s.K2, ref.K2 @ R.T, atol=1e-6)
        B = np.array([[np.cos(th), 0.0], [np.sin(th), 0.0], [0.0, 1.0]])
        np.testing.assert_allclose(s.K2 @ B, np.eye(2), atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_sectors": 0}, "sectors must lie in"),
        ({"n_sectors": 2, "vertices_per_sector": 0}, "vertices_per_sector"),
        ({"n_sectors": 4, "vertex_angles": [0.1, 0.2]}, "has no vertex angle"),
        ({"n_sectors": 1, "vertex_angles": [7.0]}, "outside"),
        ({"n_sectors": 1, "lemma": 4}, "lemma must be 2 or 3"),
        ({"n_sectors": 1, "solver": "NOPE"}, "not installed"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(JetracerError, match=match):
        design_gains(**kwargs)


# -- CLI ---------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = cli._Parser(prog="jetracer-ilc")
    cmd_design.register(p.add_subparsers(dest="command", required=True, parser_class=cli._Parser))
    return p


def test_cli_table_and_json(capsys):
    args = _parser().parse_args(["design", "--sectors", "4"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "sector 3" in out and "K1 = [" in out and "NOT certified" in out
    args = _parser().parse_args(
        ["design", "--sectors", "1", "--vertices-per-sector", "4", "--json"]
    )
    assert args.func(args) == 0
    obj = json.loads(capsys.readouterr().out)  # exactly one JSON object
    assert obj["lemma"] == 2 and len(obj["sectors"]) == 1


@pytest.mark.parametrize(
    "argv",
    [
        ["--sectors", "0"],
        ["--sectors", "two"],
        ["--sectors", "2", "--vertices-per-sector", "0"],
        ["--sectors", "4", "--vertex-angles", "0.1,0.2"],
        ["--sectors", "1", "--vertex-angles", "6.5"],
        ["--sectors", "1", "--vertex-angles", "0.1,x"],
        ["--sectors", "1", "--lemma", "4"],
    ],
)
def test_cli_bad_arguments_raise_project_error(argv):
    args = _parser().parse_args(["design", *argv])
    with pytest.raises(JetracerError):
        args.func(args)


@pytest.mark.parametrize(
    "argv",
    [
        ["--sectors", "0"],
        ["--sectors", "1", "--vertices-per-sector", "2", "--vertex-angles", "1"],
        [],
    ],
)
def test_cli_main_exits_2_with_one_line(monkeypatch, capsys, argv):
    # the real entry point (scenarios.cli.main) with only this subcommand registered
    monkeypatch.setattr(cli, "COMMANDS", ("scenarios.cmd_design",))
    try:
        rc = cli.main(["design", *argv])
    except SystemExit as exc:  # argparse errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("jetracer-ilc: error:")
    assert "Traceback" not in err


def test_cli_subprocess_bad_argument():
    # what a user runs: `python -m scenarios design --sectors 0`
    p = subprocess.run(
        [sys.executable, "-m", "scenarios", "design", "--sectors", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "sectors must be an integer >= 1" in p.stderr
