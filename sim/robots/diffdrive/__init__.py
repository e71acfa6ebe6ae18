"""A JetBot-like differential-drive robot on full dynamics (MuJoCo): two driven wheels and a
ball caster, whose kinematics are exactly the paper's unicycle (eq. 23, docs/theory.md).

    diffdrive.xml  the MJCF model (every value with its source or "est.")
    params.py      DiffDriveParams, what a scenario may set
    plant.py       DiffDrivePlant, the Plant protocol of sim/robots/plant.py
    limits.py      the input map (v, omega) -> wheel speeds within the motors' range

Its validation against the unicycle: sim/validation/diffdrive.py (validate-model --plant diffdrive).
"""

from sim.robots.diffdrive.params import DEFAULT_MODEL_PATH, DiffDriveParams

__all__ = ["DEFAULT_MODEL_PATH", "DiffDriveParams"]
