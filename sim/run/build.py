"""Everything a run is made of, built from a resolved scenario in one place: the reference
on the trial grid with its feasibility check and trial 1's input, the car, the plant (its
kind's factory in sim/robots, seen through the camera when [measurement] is enabled), the
replay protocol's learner, the gains, the learning law and the recorder (which draws what
the plant describes, Plant.world(), and records the channels it declares).
sim.run.runner.prepare only calls these.

The scenario's sections are the runtime parameter objects themselves (sim/robots/params.py,
ilc/options.py, ilc/laws.py), so building is passing them on; what is computed here is only
what needs more than one section: the per-trial friction draws (seed and trial count), a
model path relative to the scenario file, the gains (LMI design or the paper's).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc.errors import JetracerError
from ilc.laws import LAWS, make_law
from ilc.options import CameraModel, camera_q_cutoff
from ilc.update import GainSchedule, LearningLaw
from sim.robots import robot
from sim.robots.kinematic import KinematicPlant
from sim.robots.measurement import MeasuredPlant
from sim.robots.params import PlantParams
from sim.robots.plant import Plant, TrialIntegrator, conforms
from sim.scenario.feasibility import Feasibility, check_reference
from sim.scenario.references import (
    Reference,
    ReferenceSamples,
    build_reference,
    time_grid,
    with_run_up,
)
from sim.scenario.references import first_input as reference_first_input

if TYPE_CHECKING:
    from sim.recording import Recorder
    from sim.recording.writer import RecorderProcess
    from sim.scenario.config import Scenario


def friction_draws(scenario: Scenario) -> tuple[float, ...] | None:
    """The floor mu of each trial when plant.friction_random = [low, high]: U(low, high)
    draws from numpy's default_rng(seed), one per trial in trial order; else None."""
    fr = scenario.plant.friction_random
    if fr is None:
        return None
    rng = np.random.default_rng(scenario.seed)
    return tuple(float(x) for x in rng.uniform(fr[0], fr[1], scenario.ilc.trials))


def design_friction(scenario: Scenario) -> float:
    """The contact mu that what is sized once for the whole run is sized for (the
    reference's lateral-acceleration check, noilc_box's launch cap): plant.friction, or
    where the floor changes per trial (plant.friction_random's draws,
    plant.friction_per_trial) the worst (lowest) of the trials' values, so every trial's
    floor holds what the run was sized for; times the tyres' grip (tyre_grip)."""
    per_trial = friction_draws(scenario) or scenario.plant.friction_per_trial
    floor = scenario.plant.friction if not per_trial else float(min(per_trial))
    return tyre_grip(scenario) * floor


def tyre_grip(scenario: Scenario) -> float:
    """The factor the car's tyres put on every floor mu (plant.car.tyre_friction: the
    contact's sliding friction is grip x the floor's), 1.0 without it."""
    car = scenario.plant.car
    return 1.0 if car is None or car.tyre_friction is None else float(car.tyre_friction)


def feasibility_patches(scenario: Scenario) -> tuple:
    """The floor patches the reference's friction check sees, each mu times the tyres'
    grip (the contact's mu, as for the floor); () where the kind takes none (sim.robots.params)."""
    p = scenario.plant
    grip = tyre_grip(scenario)
    if grip == 1.0:
        return tuple(p.patches)
    return tuple(dataclasses.replace(q, friction=q.friction * grip) for q in p.patches)


def reference(s: Scenario) -> tuple[Reference, ReferenceSamples]:
    """The scenario's path with its run-up (sim.scenario.references.with_run_up) and its samples on
    the trial grid of plant.control_period."""
    path = with_run_up(build_reference(s.reference), s.reference.run_up)
    return path, path.sample(time_grid(path.duration, s.plant.control_period))


def enforced_limits(s: Scenario) -> tuple[str, ...]:
    """Limits the plant applies (reference checks against the others are information)."""
    return robot(s.plant.kind).enforced_limits(bool(s.plant.limits))


def feasibility(s: Scenario, samples: ReferenceSamples) -> Feasibility:
    """The reference's feasibility on the car and the floor (sim.scenario.feasibility); a limit the
    plant enforces that the reference exceeds is refused (JetracerError) unless
    allow_infeasible is set."""
    vehicle = s.vehicle
    feas = check_reference(
        samples,
        vehicle,
        design_friction(s),  # the worst of a friction_random draw
        enforced_limits(s),
        run_up=s.reference.run_up,
        patches=feasibility_patches(s),
    )
    if not feas.feasible and not s.allow_infeasible:
        raise JetracerError(
            f"reference '{s.reference.kind}' is infeasible for the {s.plant.kind} plant: "
            + "; ".join(feas.problems(only_enforced=True))
            + ". Slow it down (reference.duration) or set allow_infeasible = true to measure "
            "what the ILC does anyway"
        )
    return feas


def first_input(s: Scenario, samples: ReferenceSamples) -> np.ndarray:
    """Trial 1's input (S, 2) [v, omega] on the samples' grid ([initial_input])."""
    return reference_first_input(s.initial_input, samples)


def plant_params(scenario: Scenario) -> PlantParams:
    """[plant] as the plant takes it: a relative model path made relative to the scenario
    file's folder, friction_random drawn into friction_per_trial."""
    p = scenario.plant
    changes: dict[str, Any] = {}
    if p.model is not None and not Path(p.model).is_absolute():
        changes["model"] = str(Path(scenario.base_dir) / p.model)
    draws = friction_draws(scenario)
    if draws is not None:
        changes.update(friction_per_trial=draws, friction_random=None)
    return dataclasses.replace(p, **changes) if changes else p


def true_plant(scenario: Scenario) -> Plant:
    """The scenario's plant with the exact pose: its kind's factory (sim.robots)."""
    params = plant_params(scenario)
    return robot(params.kind).make(scenario, params)


def plant(scenario: Scenario) -> Plant:
    """The scenario's plant, seen through the camera of [measurement] when enabled (kind =
    "rendered": its frames rendered and read by the ArUco logger, `rendered_frames`)."""
    m = scenario.measurement
    if m.enabled and m.kind == "rendered":
        # before MuJoCo is first imported: it fixes its GL back end then
        from carlab.sim_camera import rendering_problem

        why = rendering_problem()
        if why:
            raise JetracerError(f"measurement.kind = 'rendered' cannot render here: {why}")
    p = true_plant(scenario)
    if not m.enabled:
        return p
    frames = rendered_frames(scenario, p) if m.kind == "rendered" else None
    return MeasuredPlant(p, m, seed=scenario.seed, frames=frames)


def rendered_frames(scenario: Scenario, p: Plant):
    """The overhead camera of [measurement] (kind = "rendered") drawing plant p's car:
    carlab.sim_camera.RenderedFrames (the lab's four floor markers, the roof marker)."""
    from carlab.sim_camera import LabCamera, RenderedFrames

    m = scenario.measurement
    cam = LabCamera(
        height=m.camera_height,
        width=m.image_width,
        height_px=m.image_height,
        marker_size=m.marker_size,
    )
    return RenderedFrames(cam, p)


def learner(scenario: Scenario) -> KinematicPlant:
    """The paper's offline learner for the replay protocols: the kinematic model at the
    robot's control period with the car's steering and speed limits (the unicycle for a
    robot without steering: sim.robots.Robot.learner_limits)."""
    return KinematicPlant(
        scenario.vehicle,
        PlantParams(
            kind=KinematicPlant.name,
            control_period=scenario.plant.control_period,
            integrator="fixed",
            limits=robot(scenario.plant.kind).learner_limits,
        ),
    )


def gains(
    scenario: Scenario, samples: ReferenceSamples | None = None, *, cache: bool = True
) -> tuple[GainSchedule, dict[str, Any]]:
    """The switched gains of the scenario and a JSON-ready description with certificates.

    samples: the reference on the trial grid, whose duration and sampling the design
    objective needs (ilc.objective); built from the scenario when not given. The dict's
    "start_window" is the rectified start the design model asks for (s); a designed
    schedule's dict also has "cache", the sim.run.design_cache.Outcome (cache False: the
    design is solved, the cache neither read nor written)."""
    from ilc.certificate import certify_sector
    from ilc.paper import K1_SINGLE, K2_SINGLE, paper_quadrant_gains
    from ilc.sectors import make_partition

    s = scenario
    ilc = s.ilc
    if ilc.gains == "paper":
        if ilc.sectors == 4:
            K1, K2 = paper_quadrant_gains()
        else:
            K1, K2 = K1_SINGLE[None], K2_SINGLE[None]
        part = make_partition(
            ilc.sectors,
            ilc.vertices_per_sector,
            list(ilc.vertex_angles) if ilc.vertex_angles else None,
        )
        sectors = [
            {
                "index": sec.index,
                "lo": sec.lo,
                "hi": sec.hi,
                "vertices": list(sec.vertices),
                "K1": K1[sec.index],
                "K2": K2[sec.index],
                "certificate": certify_sector(
                    K1[sec.index], K2[sec.index], sec.lo, sec.hi, sec.vertices
                ).to_dict(),
            }
            for sec in part.sectors
        ]
        return GainSchedule(K1, K2), {
            "source": "paper (Sec. 4, docs/theory.md §6)",
            "sectors": sectors,
            "start_window": 0.0,
        }
    from ilc.objective import DesignObjective, LagRange, start_window
    from sim.run.design_cache import design as cached_design

    dc = s.design
    objective = lag = None
    window = 0.0
    if dc.objective == "contraction":
        if samples is None:
            ref = build_reference(s.reference)
            samples = ref.sample(time_grid(ref.duration, s.plant.control_period))
        dt = s.plant.control_period
        duration = float(samples.time[-1] - samples.time[0])
        objective = DesignObjective(
            duration=duration,
            period=dt,
            harmonics=dc.harmonics,
            decay_per_trial=dc.decay_per_trial,
        )
        # The update learns from the camera's log, time-aligned to the frames' capture
        # (sim.robots.measurement.logged_trial): no latency in the learning. Only the current-trial
        # feedback K1 sees the late pose, and its loop is far slower than a latency (its
        # bandwidth, a decay rate of decay_per_trial per trial, times the latency is ~1e-3
        # rad of phase): the design models none.
        latency = 0.0
        lag = LagRange(dc.tau_v, dc.delay_v, dc.tau_delta, dc.yaw_gain, (latency, latency))
        speed = np.abs(samples.speed)
        window = start_window(lag, float(speed[0]), float(speed.max()))
        if s.plant.start == "rolling":  # the car starts at the path's speed: nothing to rectify
            window = 0.0
    design, outcome = cached_design(
        ilc.sectors,
        vertices_per_sector=ilc.vertices_per_sector,
        vertex_angles=list(ilc.vertex_angles) if ilc.vertex_angles else None,
        lemma=ilc.lemma,
        objective=objective,
        lag=lag,
        use_cache=cache,
    )
    return design.schedule, {
        "source": f"designed ({dc.objective}, {dc.model} model)",
        **design.to_dict(),
        "start_window": window,
        "cache": outcome,
    }


def law(
    scenario: Scenario, samples: ReferenceSamples, first_input: np.ndarray, *, cache: bool = True
) -> tuple[LearningLaw, dict[str, Any]]:
    """The scenario's learning law on the reference samples (trial grid) and the JSON-ready
    description of its gains (the LMI design or the paper's, with certificates)."""
    ilc = scenario.ilc
    schedule, design = None, {"source": f"law '{ilc.law}' (no LMI design)"}
    if LAWS[ilc.law].gains:
        schedule, design = gains(scenario, samples, cache=cache)
    built = make_law(
        ilc.law,
        schedule=schedule,
        reference=samples,
        vehicle=scenario.vehicle,
        dt=scenario.plant.control_period,
        options=ilc.options,
        schedule_on=ilc.schedule_on,
        first_input=first_input,
        start_window=design.get("start_window", 0.0),
        model=ilc.model,
        start_speed=float(samples.speed[0]) if scenario.plant.start == "rolling" else 0.0,
        friction=design_friction(scenario),
        wheels=robot(scenario.plant.kind).wheel_geometry(scenario.plant.model),
    )
    if scenario.measurement.enabled and LAWS[ilc.law].camera:  # the law is a DLRPLaw
        # the camera's model, and the Q-filter its noise and frame period ask for
        # (ilc/options.py eq. C) unless [ilc.options] sets one
        camera = camera_model(scenario)
        opts = built.options
        cutoff = camera_q_cutoff(camera)
        if opts.q_filter_cutoff_hz is None and cutoff is not None:
            opts = dataclasses.replace(opts, q_filter_cutoff_hz=cutoff)
        built = dataclasses.replace(built, camera=camera, options=opts)
    return built, design


def camera_model(scenario: Scenario) -> CameraModel:
    """The scenario's camera as a law takes it (ilc.options.CameraModel)."""
    m = scenario.measurement
    return CameraModel(m.noise_xy, m.noise_theta, m.period, m.latency, m.drop_rate)


def recorder(
    scenario: Scenario,
    path: Path,
    run_id: str,
    samples: ReferenceSamples,
    plant: Plant,
    properties: dict[str, Any],
    connect: str | None = None,
    law: LearningLaw | None = None,
) -> Recorder | RecorderProcess:
    """The run's recording (sim/recording) at `path`: the world the plant describes, its
    declared channels and the experiment's, the reference samples, and `properties` (the
    scenario, setup, gains and versions) shown as the recording's properties.

    law: the run's law; a law without heading sectors logs no `sector` channel, so the
    blueprint the recording opens with is built without its view (else the first trial
    finds the channels differ and builds and sends the blueprint a second time).

    Written by a writer process (sim.recording.writer.RecorderProcess) when
    `sim.recording.writer.wanted` says so, else in this process."""
    from sim.robots.channels import EXPERIMENT_CHANNELS

    expected = EXPERIMENT_CHANNELS
    if law is not None and law.active_sector(samples.state, samples.state) is None:
        expected = tuple(c for c in expected if c != "sector")
    # a plant that integrates whole trials (RK45) reports none of its per-step channels
    integrates = conforms(plant, TrialIntegrator) and plant.integrates_trial
    declared = () if integrates else tuple(plant.channels)
    args = (path, run_id, properties, samples, scenario.ilc.trials, plant.world())
    kwargs = {
        "channels": (*declared, *expected),
        "world_every": scenario.recording.world_every,
    }
    from sim.recording.writer import RecorderProcess, wanted

    if wanted(scenario, connect):  # sim/recording/writer.py: the same Recorder, apart
        try:
            return RecorderProcess(*args, **kwargs)
        except OSError as exc:  # no process can be started here: write in this one
            import warnings

            warnings.warn(
                f"recording: cannot start the writer process ({exc}); writing the "
                "recording in the run's own process",
                stacklevel=2,
            )
    from sim.recording import Recorder

    return Recorder(*args, connect=connect, **kwargs)
