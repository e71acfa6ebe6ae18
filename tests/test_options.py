"""Learning options (issue 6, ilc/options.py eq. O): off by default, each doing what its
equation says, and the ellipse still learned with each one switched on."""

import math
from pathlib import Path

import numpy as np
import pytest

from ilc.errors import JetracerError
from ilc.options import LearningOptions, lead, learned_feedforward, project, q_filter
from ilc.trial import TrialData, error_derivative
from ilc.update import DLRPLaw, GainSchedule
from sim.robots.vehicle import VehicleParams, apply_limits
from sim.run.experiment import run_experiment
from sim.run.runner import prepare
from sim.scenario import config

DT = 0.02
TIME = np.arange(315) * DT  # the ellipse grid: T = 2 pi at 20 ms
RNG = np.random.default_rng(6)
VEH = VehicleParams()
LIMITS = {
    "v_min": VEH.v_min,
    "v_max": VEH.v_max,
    "delta_max": VEH.delta_max,
    "wheelbase": VEH.wheelbase,
}


def _schedule(n: int = 4) -> GainSchedule:
    return GainSchedule(RNG.normal(size=(n, 2, 3)) * 0.1, RNG.normal(size=(n, 2, 3)) * 0.4)


def _trial() -> TrialData:
    t = TIME[:, None]
    error = 0.05 * np.sin(np.array([0.7, 1.3, 2.1]) * t + np.array([0.1, 0.5, 1.0]))
    error += 1e-3 * RNG.normal(size=error.shape)  # rough parts, so filters have work
    state = np.column_stack([np.cos(TIME), np.sin(TIME), TIME])
    u = np.column_stack([1.0 + 0.2 * np.sin(TIME), 1.0 + 0.3 * np.cos(2 * TIME)])
    return TrialData(TIME, state, u + 0.01 * RNG.normal(size=u.shape), error)


PREV = _trial()
SCHED = _schedule()
U1 = np.ones((len(TIME), 2))


def _ff(**opts) -> np.ndarray:
    law = DLRPLaw(SCHED, options=LearningOptions(**opts), first_input=U1, vehicle=VEH)
    return law.feedforward(PREV)


def _correction(**opts) -> np.ndarray:
    return _ff(**opts) - PREV.input[None]


def test_default_options_are_the_plain_law_bit_for_bit():
    # The paper's eq. (28) feedforward as it was written before the options existed.
    edot = error_derivative(PREV.error, PREV.time)
    plain = PREV.input[None] + np.einsum("sij,tj->sti", SCHED.K2, edot)
    assert np.array_equal(DLRPLaw(SCHED).feedforward(PREV), plain)
    # Options present but all off (vehicle limits given): still the same bits ...
    assert not LearningOptions().active
    assert np.array_equal(_ff(), plain)
    # ... and the full option pipeline with everything off reproduces them too.
    full = learned_feedforward(PREV.input, edot, SCHED.K2, TIME, LearningOptions(), U1)
    assert np.array_equal(full, plain)
    # The controller of the next trial is the same function of (t, x).
    a = DLRPLaw(SCHED).controller(PREV, PREV.state)
    b = DLRPLaw(SCHED, options=LearningOptions(), vehicle=VEH).controller(PREV, PREV.state)
    for t, x in zip(TIME[::7], PREV.state[::7] + 0.01, strict=True):
        assert np.array_equal(a(float(t), x), b(float(t), x))


def _fit(signal: np.ndarray, f: float, keep: slice) -> tuple[float, float]:
    """Least-squares (sin, cos) amplitudes of frequency f (Hz) over samples `keep`."""
    w = 2 * np.pi * f * TIME[keep]
    basis = np.column_stack([np.sin(w), np.cos(w), np.ones_like(w)])
    coef, *_ = np.linalg.lstsq(basis, signal[keep], rcond=None)
    return float(coef[0]), float(coef[1])


# (order, f): the part of the edge transient left 1 s from the ends, relative to eq. (Q)'s
# gain, measured as (cosine part, sine part - gain): order 2 (4e-13, 6e-13) at 0.8 Hz and
# (5e-9, 1e-8) at 10 Hz; order 4 (1e-9, 5e-10) and (4.1e-4, 4.9e-4), its poles less damped.
# Bounds about 2x those (rounding of the least-squares fit at the smallest).
TRANSIENT = {(2, 0.8): 1e-11, (2, 10.0): 2e-8, (4, 0.8): 2e-9, (4, 10.0): 1e-3}


@pytest.mark.parametrize("order", [2, 4])
def test_q_filter_is_zero_phase_butterworth(order):
    fc = 4.0  # Hz; fs = 50 Hz
    low, high = 0.8, 10.0  # Hz: one fifth of the cutoff, 2.5 times it

    def gain(f):  # eq. (Q): the prewarped Butterworth, squared by the forward-backward pass
        return 1.0 / (1.0 + (np.tan(np.pi * f * DT) / np.tan(np.pi * fc * DT)) ** (2 * order))

    keep = slice(50, -50)  # 1 s from each end, where the edge transient has decayed
    for f in (low, high):
        x = np.sin(2 * np.pi * f * TIME)[:, None]
        y = q_filter(x, DT, fc, order)[:, 0]
        s, c = _fit(y, f, keep)
        # Zero phase: the cosine part is the transient's only (one sample of delay would
        # make it sin(2 pi f dt) = 0.10 (0.8 Hz) and 0.95 (10 Hz) of the gain); the sine
        # part is the gain of eq. (Q) up to the same transient.
        assert abs(c) < TRANSIENT[(order, f)] * gain(f), (f, c, gain(f))
        assert s == pytest.approx(gain(f), rel=TRANSIENT[(order, f)]), (f, s, gain(f))
    # The Butterworth amounts: pass-band ~1, 2.5 fc down by (2.5^2n)-ish (1.5e-2, 2.4e-4).
    assert gain(low) > 0.998
    assert gain(high) == pytest.approx({2: 1.536e-2, 4: 2.432e-4}[order], rel=1e-3)
    # On the law: FF with Q is Q applied to the plain FF, sector by sector.
    plain = _ff()
    np.testing.assert_allclose(
        _ff(q_filter_cutoff_hz=fc, q_filter_order=order), q_filter(plain, DT, fc, order), atol=1e-15
    )


def test_q_filter_keeps_a_ramp_at_the_edges():
    # Odd extension: a straight line passes unchanged (the ends are not pulled to 0).
    # What is left is the start-up transient after the padding of 3 / fc = 3 s (150
    # samples): measured 7.67e-8 for order 2 at 1 Hz, 3.05e-5 for order 4. By hand the
    # transient decays as exp(-sigma t) with sigma the slowest pole's damping, w_c cos(45 deg)
    # for order 2 and w_c cos(67.5 deg) for order 4: after 3 s, exp(-0.707 * 6 pi) = 1.6e-6
    # and exp(-0.383 * 6 pi) = 7.4e-4, a ratio of 460 between the orders (measured 398; the
    # residues differ by order, so 25 %). Bounds 1.3x the measured residuals.
    ramp = np.column_stack([1.0 + 0.3 * TIME, -0.2 * TIME])
    left = [np.abs(q_filter(ramp, DT, 1.0, order) - ramp).max() for order in (2, 4)]
    assert left[0] < 1e-7 and left[1] < 4e-5, left
    decay = [np.exp(-np.cos(np.deg2rad(a)) * 2 * np.pi * 3.0) for a in (45.0, 67.5)]
    assert left[1] / left[0] == pytest.approx(decay[1] / decay[0], rel=0.25)


def test_q_filter_rejects_cutoff_above_nyquist():
    with pytest.raises(JetracerError, match="Nyquist"):
        _ff(q_filter_cutoff_hz=30.0)


def test_gain_scale_scales_the_correction_exactly():
    # With u_k = 0 the feedforward is the correction g K2_s edot_k itself.
    still = TrialData(TIME, PREV.state, np.zeros_like(PREV.input), PREV.error)

    def corr(g):
        return DLRPLaw(SCHED, options=LearningOptions(gain_scale=g)).feedforward(still)

    # 0.5 is a power of two: scaling K2 by it scales every product and sum exactly.
    assert np.array_equal(corr(0.5), 0.5 * corr(1.0))
    # Otherwise to the rounding of the products and the 3-term sum (a few ulp).
    np.testing.assert_allclose(corr(0.3), 0.3 * corr(1.0), rtol=1e-14, atol=1e-17)
    base = _correction()
    # K1 is not scaled: the running-trial feedback is the same.
    a = DLRPLaw(SCHED).controller(PREV, PREV.state)
    b = DLRPLaw(SCHED, options=LearningOptions(gain_scale=0.5)).controller(PREV, PREV.state)
    x = PREV.state[40] + 0.02
    np.testing.assert_allclose(
        b(TIME[40], x) - a(TIME[40], x), -0.5 * base[SCHED.sector(x[2]), 40], atol=1e-14
    )


def test_forgetting_pulls_toward_u1_by_lambda():
    lam = 0.25
    # FF(lambda) = FF(0) - lambda (u_k - u_1): the correction itself is untouched.
    np.testing.assert_allclose(
        _ff(forgetting=lam), _ff() - lam * (PREV.input - U1)[None], rtol=0, atol=1e-14
    )
    # With no error left, each trial shrinks the distance to u_1 by (1 - lambda).
    zero = TrialData(TIME, PREV.state, PREV.input, np.zeros_like(PREV.error))
    one = GainSchedule(SCHED.K1[:1], SCHED.K2[:1])
    law = DLRPLaw(one, options=LearningOptions(forgetting=lam), first_input=U1)
    u = PREV.input
    for k in range(1, 6):
        u = law.feedforward(TrialData(TIME, zero.state, u, zero.error))[0]
        np.testing.assert_allclose(u - U1, (1 - lam) ** k * (PREV.input - U1), atol=1e-14)
    with pytest.raises(JetracerError, match="u_1"):
        DLRPLaw(SCHED, options=LearningOptions(forgetting=lam)).feedforward(PREV)


def test_phase_lead_shifts_edot_by_tau():
    edot = error_derivative(PREV.error, PREV.time)
    n = len(TIME)
    # tau = 3 dt: an index shift, the last sample held.
    idx = np.minimum(np.arange(n) + 3, n - 1)
    np.testing.assert_array_equal(lead(edot, TIME, 3 * DT), edot[idx])
    base = _correction()
    np.testing.assert_allclose(_correction(phase_lead=3 * DT), base[:, idx], atol=1e-15)
    # tau = 2.5 dt: halfway between samples j+2 and j+3 (linear interpolation).
    half = lead(edot, TIME, 2.5 * DT)
    j = np.arange(n - 3)
    np.testing.assert_allclose(half[j], 0.5 * (edot[j + 2] + edot[j + 3]), atol=1e-15)
    np.testing.assert_array_equal(half[-3:], edot[[-1, -1, -1]])
    # A lead of a sinusoid is its phase advance: sin(w (t + tau)).
    w, tau = 1.1, 0.137
    s = np.sin(w * TIME)[:, None]
    np.testing.assert_allclose(
        lead(s, TIME, tau)[:-10, 0], np.sin(w * (TIME[:-10] + tau)), atol=w**2 * DT**2 / 8
    )


def _feasible(u: np.ndarray) -> bool:
    v, w = u[..., 0], u[..., 1]
    w_lim = np.abs(v) * np.tan(VEH.delta_max) / VEH.wheelbase
    return bool(
        np.all(v >= VEH.v_min)
        and np.all(v <= VEH.v_max)
        and np.all(np.abs(w) <= w_lim * (1 + 1e-12))
    )


def test_projection_lands_on_feasible_inputs():
    u = np.column_stack([RNG.uniform(-1, 4, 2000), RNG.uniform(-30, 30, 2000)])
    p = project(u, **LIMITS)
    assert _feasible(p)
    np.testing.assert_array_equal(project(p, **LIMITS), p)  # idempotent
    inside = np.array([_feasible(x) for x in u])
    assert inside.sum() > 100
    np.testing.assert_array_equal(p[inside], u[inside])  # feasible inputs untouched
    # The vehicle's own map, sample by sample (one model of the limits).
    for x, y in zip(u[:200], p[:200], strict=True):
        np.testing.assert_array_equal(apply_limits(x[0], x[1], VEH)[:2], y)
    # On the law: every sector's feedforward is feasible, even from an infeasible u_k.
    wild = TrialData(TIME, PREV.state, PREV.input * 5 - 2, PREV.error * 20)
    law = DLRPLaw(SCHED, options=LearningOptions(project_inputs=True), vehicle=VEH)
    ff = law.feedforward(wild)
    assert ff.shape == (SCHED.n_sectors, len(TIME), 2) and _feasible(ff)
    with pytest.raises(JetracerError, match="vehicle limits"):
        DLRPLaw(SCHED, options=LearningOptions(project_inputs=True))


@pytest.mark.parametrize(
    "opts, match",
    [
        ({"forgetting": 1.0}, "forgetting must lie in"),
        ({"gain_scale": -0.1}, "gain_scale must be >= 0"),
        ({"phase_lead": -0.02}, "phase_lead must be >= 0"),
        ({"q_filter_cutoff_hz": 0.0}, "q_filter_cutoff_hz must be > 0"),
        ({"q_filter_order": 0}, "q_filter_order must be"),
    ],
)
def test_bad_options_are_refused(opts, match):
    with pytest.raises(JetracerError, match=match):
        LearningOptions(**opts)


# --- End to end: the paper's ellipse (Sec. 5.1), kinematic plant, input held per 20 ms ---

# The paper's printed quadrant gains (docs/theory.md §6): no LMI solve, the published numbers.
BASE = {"plant.integrator": "fixed", "ilc.trials": 30, "ilc.gains": "paper"}
# case: (overrides, trial 30's rms_error measured, docs/learning_options.md's row). The
# runs are deterministic (fixed-step arcs): a 1e-12 relative change of u_1 moves every
# trial's rms_error by at most 7e-12 relative (measured: plain, Q 2 Hz, forgetting), so
# each value is pinned to 1e-8, and the doc's table must print it (3 digits). Not every
# option reaches ilc.tolerance = 1e-2 in 30 trials, and the docs say so: a Q-filter on the
# whole feedforward and forgetting leave an error at the fixed point, a smaller gain learns
# more slowly. A lead of one sample is what this plant's hold can use; 0.04 s reaches
# 2.4e-3 near trial 28 and then grows (docs), so it is not here.
CASES = {
    "plain": ({}, 6.580926580025191e-4, "none (the paper's law)"),
    "q_filter_5hz": ({"learning.q_filter_cutoff_hz": 5.0}, 1.3723766443330214e-3,
                     "`q_filter_cutoff_hz = 5`"),
    "q_filter_2hz": ({"learning.q_filter_cutoff_hz": 2.0}, 1.4556492503413475e-2,
                     "`q_filter_cutoff_hz = 2`"),
    "gain_scale_0.5": ({"learning.gain_scale": 0.5}, 2.9913787816377144e-2,
                       "`gain_scale = 0.5`"),
    "gain_scale_1.5": ({"learning.gain_scale": 1.5}, 9.960417599078484e-5,
                       "`gain_scale = 1.5`"),
    "forgetting_0.005": ({"learning.forgetting": 0.005}, 2.121282820213391e-2,
                         "`forgetting = 0.005`"),
    "phase_lead_0.02": ({"learning.phase_lead": 0.02}, 6.438113792488533e-4,
                        "`phase_lead = 0.02`"),
    "project": ({"learning.project_inputs": True, "plant.limits": True},
                6.580926580025191e-4, "`project_inputs = true`, `plant.limits = true`"),
}  # fmt: skip


def _options_doc_table() -> dict[str, list[str]]:
    """docs/learning_options.md's "Measured on the ellipse" table, {option cell: cells}."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "learning_options.md").read_text()
    section = text.split("### Measured on the ellipse", 1)[1]
    rows = {}
    for line in section.splitlines():
        if line.startswith("|") and not line.startswith(("| option", "|---")):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells
        elif rows and not line.startswith("|"):
            break
    return rows


def _run(over, n=None):
    prep = prepare(config.load("ellipse", {**BASE, **over}))
    s = prep.scenario
    return prep, run_experiment(
        prep.plant,
        prep.law,
        prep.samples.time,
        prep.samples.state,
        prep.first_input,
        n or s.ilc.trials,
        tolerance=s.ilc.tolerance,
    )


def _rms_of(res) -> np.ndarray:
    return np.array([m["rms_error"] for m in res.metrics])


@pytest.mark.parametrize("case", list(CASES))
def test_ellipse_still_learns_with_each_option(case):
    over, measured, doc_row = CASES[case]
    prep, res = _run(over)
    rms = _rms_of(res)
    assert len(rms) == 30 and np.all(np.isfinite(rms))
    assert prep.law.options.active == (case != "plain")
    assert rms[-1] == pytest.approx(measured, rel=1e-8), (case, rms[-1])
    # Learning, not a lucky last trial: 20x below trial 1 (1.25) and the last 5 trials
    # each within 1 percent of the one before or lower.
    assert rms[-1] < rms[0] / 20, (case, rms[0], rms[-1])
    assert np.all(rms[-5:] <= 1.01 * rms[-6:-1]), (case, rms[-6:])
    # what docs/learning_options.md prints for the case: the value and the status
    cells = _options_doc_table()[doc_row]
    assert cells[1].split()[0] == f"{rms[-1]:.2e}".replace("e-0", "e-"), (case, cells[1])
    assert cells[2].split(":")[0].split()[0] == res.status, (case, cells[2], res.status)


def test_forgetting_floor_grows_with_lambda():
    # At the fixed point lambda (u* - u_1) balances the correction, so the error cannot go
    # to 0; measured 2.1e-2 (lambda = 0.005) and 7.9e-2 (0.02) at trial 30.
    low = _rms_of(_run({"learning.forgetting": 0.005})[1])[-1]
    high = _rms_of(_run({"learning.forgetting": 0.02})[1])[-1]
    assert 1.5e-2 < low < high < 1.2e-1, (low, high)


def test_projection_stops_wind_up_when_a_limit_binds():
    # Steering limit 15 deg against the 16.7 deg the ellipse needs (docs/theory.md §5 item 5): the
    # reference is infeasible, the error stays ~9e-2 either way. Without P the learned
    # steering runs 2.5 rad/s past the limit (measured); with P it stays on it.
    over = {"plant.limits": True, "vehicle.steering_limit_deg": 15.0, "allow_infeasible": True}
    w_lim_of = np.tan(np.deg2rad(15.0)) / VEH.wheelbase
    excess = {}
    for project_inputs in (False, True):
        prep, res = _run({**over, "learning.project_inputs": project_inputs})
        ff = prep.law.feedforward(res.trials[-1])
        excess[project_inputs] = float(np.max(np.abs(ff[..., 1]) - w_lim_of * np.abs(ff[..., 0])))
        assert _rms_of(res)[-1] < 0.1
    assert excess[False] > 1.0 and excess[True] <= 1e-12, excess


def test_camera_latency_does_not_reach_the_update():
    # The robot's loop: 60 ms control and camera frames, the ellipse at robot speed
    # (ellipse_slow, T = 28 s). A lab's tracker stamps each frame with its capture time, and
    # the rig learns from that log (sim.robots.measurement.logged_trial), so 60 ms of latency
    # reaches only the current-trial feedback K1 (which sees the late pose), not the D-type
    # update: trial 30 matches the same camera without latency, 8.46e-3 against 8.62e-3
    # measured (2 %; 5 % allowed). Learning from the late pose as the controller saw it, the
    # same run diverged (rms 4.3 at trial 30, before the log was time-aligned).
    over = {"plant.control_period": 0.06, "measurement.enabled": True}

    def last(extra):
        prep = prepare(config.load("ellipse_slow", {**BASE, **over, **extra}))
        res = run_experiment(
            prep.plant, prep.law, prep.samples.time, prep.samples.state, prep.first_input, 30
        )
        return res.metrics[-1]

    late, prompt = last({"measurement.latency": 0.06}), last({"measurement.latency": 0.0})
    assert late["rms_error_true"] == pytest.approx(prompt["rms_error_true"], rel=5e-2)
    assert late["rms_error_true"] < 1e-2, late


def test_noise_ratio_gain_is_the_share_of_the_error_that_repeats():
    # Eq. (G), Mishra and Alleyne (ACC 2010): g = 1 - R / Sigma per learned channel. An
    # error of constant 4 cm in x (Sigma_pos = 1.6e-3 m^2) and 0.02 rad in theta
    # (Sigma_theta = 4e-4 rad^2) through a camera of 2 mm and 0.01 rad: R_pos = 2 (2e-3)^2
    # = 8e-6, R_theta = 1e-4, so g = (1 - 8e-6 / 1.6e-3, 1 - 1e-4 / 4e-4) = (0.995, 0.75);
    # an error below the noise learns nothing (g = 0).
    from ilc.options import CameraModel, noise_ratio_gain

    cam = CameraModel(noise_xy=0.002, noise_theta=0.01, period=0.06)
    e = np.tile([0.04, 0.0, 0.02], (100, 1))
    np.testing.assert_allclose(noise_ratio_gain(e, cam), [0.995, 0.75], rtol=1e-12)
    np.testing.assert_array_equal(noise_ratio_gain(np.full((100, 3), 1e-3), cam), [0.0, 0.0])
    # DLRP through that camera: K2's rows (v, omega) scaled by g, K1 untouched.
    K1 = np.array([[-0.1, -0.1, 0.0], [0.0, 0.0, -0.2]])
    K2 = np.array([[0.8, 0.8, 0.0], [0.0, 0.0, 1.0]])
    time = np.arange(100) * 0.06
    err = np.column_stack([0.04 * np.sin(time), 0.03 * np.cos(time), 0.02 * np.sin(2 * time)])
    prev = TrialData(time, np.zeros((100, 3)), np.ones((100, 2)), err)
    g = noise_ratio_gain(err, cam)
    plain = DLRPLaw(GainSchedule(K1, K2 * g[:, None]))
    seen = DLRPLaw(GainSchedule(K1, K2), camera=cam)
    np.testing.assert_array_equal(seen.feedforward(prev), plain.feedforward(prev))


def test_q_filter_ends_fit_average_the_end_samples():
    # Eq. (QE). A zero-phase filter with kernel h on the signal extended odd about a0 gives
    # y(0) = h0 x(0) + (1 - h0) a0: with a0 = x(0) ("sample", scipy's odd padding) the end
    # sample comes back unfiltered, std 1 for unit white noise; with a0 the end of the
    # least-squares line through m = ceil(1 / (f_c dt)) samples ("fit"), whose weight on
    # x(0) equals its variance V = (4m - 2) / (m (m + 1)), Var y(0) = V + h0^2 (1 - V), just
    # above V (m = 8: sqrt(V) = 0.645; measured 0.68). 4000 draws: 1.1 % sampling error on
    # a std, so 5 % for "sample" and [0.97, 1.10] sqrt(V) for "fit" (h0^2 (1 - V) <= 0.1 V).
    dt, fc = 0.06, 1.0 / (8 * 0.06)
    m = math.ceil(1.0 / (fc * dt))
    V = (4 * m - 2) / (m * (m + 1))
    noise = np.random.default_rng(0).standard_normal((4000, 467, 1))
    odd = q_filter(noise, dt, fc, 2, ends="sample")
    fit = q_filter(noise, dt, fc, 2, ends="fit")
    for y in (odd, fit):  # the interior is the same filter either way
        np.testing.assert_allclose(y[:, 100:-100], odd[:, 100:-100], atol=1e-12)
    for end in (0, -1):
        assert odd[:, end, 0].std() == pytest.approx(1.0, rel=0.05)
        assert 0.97 * math.sqrt(V) <= fit[:, end, 0].std() <= 1.10 * math.sqrt(V)
    # a ramp (value and slope) passes both ways: the line through it is itself
    t = np.arange(467) * dt
    ramp = np.column_stack([0.3 + 0.1 * t, -0.2 * t])
    np.testing.assert_allclose(q_filter(ramp, dt, fc, 2, ends="fit"), ramp, atol=1e-7)


def test_falling_gain_is_the_ratio_until_the_floor_then_a_over_n():
    # Eq. (GA) by hand, camera noise R = (0.05, 0.001). Channel 0's mean squares 1, 0.25,
    # 0.16 (RMS ratios 0.5, 0.8: the slowest contraction gamma_min = 0.2, a = 5), then 0.2
    # > 0.16 at trial 4 with R / sigma = 0.25 >= 0.1: the floor. At trial 6 (n = 2 trials
    # past it) the factor is min(G, 5 / 7), G = 1 - 0.05 / 0.3; channel 1, whose error only
    # falls, keeps eq. (G)'s 1 - 0.001 / 0.05.
    from ilc.options import falling_gain

    R = np.array([0.05, 0.001])
    sigma = np.array([[1.0, 1.0], [0.25, 0.5], [0.16, 0.25], [0.2, 0.2], [0.1, 0.1], [0.3, 0.05]])
    np.testing.assert_allclose(falling_gain(sigma, R), [5.0 / 7.0, 0.98], rtol=1e-12)
    np.testing.assert_allclose(falling_gain(sigma[:4], R), [0.75, 0.995], rtol=1e-12)
    # trial 5 (n = 1): G = 1 - 0.05 / 0.1 = 0.5 is below a / (n + a) = 5 / 6 and wins
    np.testing.assert_allclose(falling_gain(sigma[:5], R), [0.5, 0.99], rtol=1e-12)
    # a rise far above the noise (R / sigma < 0.1 in every channel) is the learner's own
    # transient, not the floor: eq. (G) alone
    big = np.array([[1.0, 1.0], [2.0, 2.0], [1.5, 1.5]])
    np.testing.assert_allclose(falling_gain(big, R), 1 - R / 1.5, rtol=1e-12)


def test_dlrp_through_a_camera_keeps_its_gain_history_in_its_memory():
    # Eq. (GA) reads every trial so far; the file loop builds a fresh law each turn and
    # gives it the memory back (sim/lab/robot_loop.py), so a restored law must update as the
    # one that ran the trials: the same bits. Without a camera dlrp keeps nothing.
    from ilc.options import CameraModel

    cam = CameraModel(noise_xy=0.002, noise_theta=0.01, period=0.06)
    K1 = np.array([[-0.1, -0.1, 0.0], [0.0, 0.0, -0.2]])
    K2 = np.array([[0.8, 0.8, 0.0], [0.0, 0.0, 1.0]])
    time = np.arange(200) * 0.06
    ref = np.zeros((200, 3))

    def trial(scale: float) -> TrialData:  # errors that fall, then rise near the noise
        e = scale * np.column_stack([np.sin(time), np.cos(time), 0.5 * np.sin(2 * time)])
        return TrialData(time, -e, np.ones((200, 2)), e)

    ran = DLRPLaw(GainSchedule(K1, K2), camera=cam)
    for scale in (0.2, 0.05, 0.01, 0.012):
        ran.controller(trial(scale), ref)
    fresh = DLRPLaw(GainSchedule(K1, K2), camera=cam)
    fresh.restore(ran.memory())
    assert ran.memory()["gain_sigma"].shape == (4, 2)
    nxt = trial(0.011)
    np.testing.assert_array_equal(fresh.feedforward(nxt), ran.feedforward(nxt))
    # the floor was seen (trial 4 rose, R / sigma_theta = 1e-4 / 1.8e-5 >= 0.1): the
    # restored law's gain is below eq. (G)'s, which a law without the history would use
    assert not np.array_equal(
        DLRPLaw(GainSchedule(K1, K2), camera=cam).feedforward(nxt), ran.feedforward(nxt)
    )
    assert DLRPLaw(GainSchedule(K1, K2)).memory() == {}
