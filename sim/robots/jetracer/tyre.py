"""Tyre forces below the friction limit for the MuJoCo car (docs/tyre_model.md).

MuJoCo's soft contacts are nearly kinematic below the friction limit (docs/theory.md §9). With
`model = "dugoff"` the tyre contacts keep only their normal force (condim 1, frictionless)
and every physics step the tangential force of each tyre comes from its slip instead:

    V       = max(|v_x|, v_low)          v_x: hub velocity along the wheel heading
    kappa   = -u_x / V = (omega r_c - v_x) / V      slip ratio (driving positive)
    tan(a)  = u_y / V                    slip angle a (tyre moving left of its heading > 0)
    Fx0     = C_kappa kappa,  Fy0 = -C_alpha tan(a)          linear tyre
    lam     = mu Fz / (2 sqrt(Fx0^2 + Fy0^2))
    f(lam)  = 1 if lam >= 1 else lam (2 - lam)               Dugoff saturation
    Fx, Fy  = f(lam) Fx0, f(lam) Fy0

u_x, u_y: velocity of the tyre material at the contact point (r_c below the wheel centre)
along and left of the heading in the floor plane; Fz: the contact's normal force; mu: the
tyre geom's friction (the plant's floor, trial and patch mu). Dugoff, Fancher & Segel (1970)
in the practical-slip form without the (1 + kappa) factors (Rajamani, Vehicle Dynamics and
Control, 2nd ed. 2012, ch. 13, gives the full form). It is exactly linear up to half the
friction limit, C^1 at lam = 1, tends to mu Fz without exceeding it, and combines the two
directions on a friction circle (an ellipse in slip).

Numerics (physics step 2 ms, implicitfast): below v_low the tyre is a damper of C / v_low.
As an explicit force that damper is unstable: the wheel-spin mode (wheel inertia against
C_kappa r^2 / V) has a time constant of ~30 us, and explicit forces diverged at rest already
with v_low = 0.2 m/s. So the force goes in through MuJoCo's implicit integrator: per tyre two
affine actuators with a site transmission at the contact point (add_tyre_actuators) carry
F(u_n) + dF/du (u - u_n); MuJoCo applies F(u_n) exactly and puts dF/du into its implicit
velocity Jacobian, i.e. backward Euler on the slip velocity through the full Jacobian (spin,
chassis translation and rotation). The bias also cancels the turn of the patch axes within a
step, which otherwise offsets every slip angle by yaw rate x timestep.

Also here: the linear single-track (bicycle) model's steady state, which the validation
compares against (sim/validation/validate.py).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ilc.errors import JetracerError
from sim.robots.channels import WHEELS  # order of every per-wheel array and channel
from sim.robots.params import TYRE_MODELS, TyreParams

# -- the tyre, as plain functions --------------------------------------------------------


def dugoff(
    kappa: np.ndarray,
    tan_alpha: np.ndarray,
    fz: np.ndarray,
    mu: np.ndarray,
    c_kappa: np.ndarray,
    c_alpha: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Dugoff tyre forces Fx, Fy (N, along and left of the wheel heading; see the module
    docstring) of slip ratio kappa and tan(slip angle), load fz (N) and friction mu."""
    fx, fy, _, _ = dugoff_jacobian(kappa, tan_alpha, fz, mu, c_kappa, c_alpha)
    return fx, fy


def dugoff_jacobian(
    kappa: np.ndarray,
    tan_alpha: np.ndarray,
    fz: np.ndarray,
    mu: np.ndarray,
    c_kappa: np.ndarray,
    c_alpha: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`dugoff`'s Fx, Fy and the diagonal of its Jacobian, dFx/dkappa (N, >= 0) and
    dFy/dtan(alpha) (N, <= 0), for the implicit integration."""
    kappa, tan_alpha = np.asarray(kappa, float), np.asarray(tan_alpha, float)
    fx0 = c_kappa * kappa
    fy0 = -c_alpha * tan_alpha
    lin = np.hypot(fx0, fy0)
    cap = mu * np.maximum(fz, 0.0)
    moving = lin > 0.0
    safe = np.where(moving, lin, 1.0)
    lam = np.where(moving, cap / (2.0 * safe), np.inf)
    sat = lam < 1.0
    lam = np.minimum(lam, 1.0)  # only the saturated branch uses it
    f = np.where(sat, lam * (2.0 - lam), 1.0)
    # d(f F0_i)/d F0_i = f + F0_i f'(lam) dlam/dF0_i, f' = 2 - 2 lam, dlam/dF0_i = -lam F0_i/lin^2
    drop = (2.0 - 2.0 * lam) * lam / (safe * safe)
    gx = np.where(sat, f - drop * fx0 * fx0, 1.0)
    gy = np.where(sat, f - drop * fy0 * fy0, 1.0)
    return f * fx0, f * fy0, c_kappa * gx, -c_alpha * gy


# -- the linear single-track model (validation reference) ---------------------------------


def understeer_gradient(
    mass: float, l_f: float, l_r: float, c_front: float, c_rear: float
) -> float:
    """s^2/m, K_us = m (l_r / C_f - l_f / C_r) / L with per-axle cornering stiffnesses
    C_f, C_r (N/rad, 2 x per tyre); Rajamani (2012) ch. 3, K_v there with 2 C_alpha per axle."""
    return mass * (l_r / c_front - l_f / c_rear) / (l_f + l_r)


def single_track_steady_state(
    v: float,
    delta: float,
    mass: float,
    l_f: float,
    l_r: float,
    c_front: float,
    c_rear: float,
    yaw_damping: float = 0.0,
) -> tuple[float, float]:
    """Steady yaw rate (rad/s) and CoG sideslip beta (rad) of the linear single-track model.

    v: CoG speed (m/s); delta: front steering angle (rad); l_f, l_r: CoG to front / rear axle
    (m); c_front, c_rear: per-axle cornering stiffness (N/rad). yaw_damping c_d (N m s/rad):
    an extra yaw moment -c_d r from the drive (a damped differential, sim/validation/validate.py);
    with
    c_d = 0 this is the textbook result (Rajamani 2012, ch. 3; Gillespie 1992, ch. 6):

        r = v delta / (L + K_us v^2),   beta = (l_r - l_f m v^2 / (C_r L)) delta / (L + K_us v^2)

    General c_d: Fyf + Fyr = m v r, l_f Fyf - l_r Fyr = c_d r, Fyf = C_f (delta - beta -
    l_f r / v), Fyr = C_r (-beta + l_r r / v) solved for r and beta.
    """
    big_l = l_f + l_r
    k_us = understeer_gradient(mass, l_f, l_r, c_front, c_rear)
    extra = yaw_damping * v * (1.0 / c_front + 1.0 / c_rear) / big_l
    r = v * delta / (big_l + k_us * v * v + extra)
    # rear axle: C_r alpha_r = Fyr = (m v l_f - c_d) r / L, alpha_r = -beta + l_r r / v
    beta = l_r * r / v - (mass * v * l_f - yaw_damping) * r / (c_rear * big_l)
    return float(r), float(beta)


# -- applying the model in MuJoCo ---------------------------------------------------------


def add_tyre_actuators(spec: mujoco.MjSpec) -> None:
    """Add to the car's MjSpec, per wheel, a site 'tyre_patch_<w>' on the wheel body and two
    actuators 'tyre_fx_<w>', 'tyre_fy_<w>' that push at it along its x and y axes (site
    transmission). TyreForces moves the site to the contact point, axes heading / left /
    floor normal, and sets the actuators' affine bias to the tyre force and its velocity
    derivative, so MuJoCo's implicit integrator sees d(force) / d(slip velocity)."""
    for w in WHEELS:
        wheel = spec.body(f"wheel_{w}")
        if wheel is None:
            raise KeyError(f"wheel_{w}")
        wheel.add_site(name=f"tyre_patch_{w}", size=[0.002, 0, 0], group=5)
        for axis, gear in (("fx", [1, 0, 0, 0, 0, 0]), ("fy", [0, 1, 0, 0, 0, 0])):
            spec.add_actuator(
                name=f"tyre_{axis}_{w}",
                trntype=mujoco.mjtTrn.mjTRN_SITE,
                target=f"tyre_patch_{w}",
                gear=gear,
                gaintype=mujoco.mjtGain.mjGAIN_FIXED,
                biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                gainprm=[0.0] * 10,
                ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                forcelimited=mujoco.mjtLimited.mjLIMITED_FALSE,
            )


class TyreForces:
    """Applies `dugoff` at the four tyres of a model built with `add_tyre_actuators`.

    Per physics step: `place(m, d)` before mj_step1 (moves the patch sites to the contact
    points of the current positions), `apply(m, d)` between mj_step1 and mj_step2 (slip from
    this step's velocities; Fz is the contact sensors' normal force of the previous step,
    one timestep old). `setup(m)` makes the tyre contacts frictionless (condim 1);
    `reset(m)` zeroes the patch actuators and the diagnostics. After each apply: `force`
    (4, 2) N [Fx, Fy], `kappa` (4,), `tan_alpha` (4,) and `grip_use` (4,) = |F| / (mu Fz)
    of the step's slip, wheels FL, FR, RL, RR (the force MuJoCo applies adds dF/du times
    the velocity change of the step).
    """

    def __init__(self, m: mujoco.MjModel, params: TyreParams, radius: float) -> None:
        if not params.enabled:
            raise ValueError("TyreForces needs a tyre model other than 'native'")
        self.params = params
        self.radius = float(radius)  # m, unloaded tyre radius (the sphere's)
        self._tyre = np.array([m.geom(f"tyre_{w}").id for w in WHEELS])
        self._wheel = np.array([m.body(f"wheel_{w}").id for w in WHEELS])
        self._parent = m.body_parentid[self._wheel]  # knuckle or chassis: the heading's body
        self._patch = np.array([m.site(f"tyre_patch_{w}").id for w in WHEELS])
        self._hub_site = np.array([m.site(f"hub_{w}").id for w in WHEELS])
        self._hub_vx = np.array([m.sensor(f"hub_{w}_vel").adr[0] for w in WHEELS])
        self._fz_adr = np.array([m.sensor(f"tyre_{w}_contact").adr[0] + 1 for w in WHEELS])
        self._act_x = np.array([m.actuator(f"tyre_fx_{w}").id for w in WHEELS])
        self._act_y = np.array([m.actuator(f"tyre_fy_{w}").id for w in WHEELS])
        for g, b in zip(self._tyre, self._wheel, strict=True):
            if m.geom_bodyid[g] != b or np.any(m.geom_pos[g]):  # wheel origin = tyre centre
                raise JetracerError("model tyre geoms must sit at their wheel body's origin")
        floor = m.geom("floor")
        if floor.bodyid[0] != 0:
            raise JetracerError("model geom 'floor' must belong to the world body")
        self._normal = n = np.array(floor_normal(m))  # world; the floor is static
        self._n_cross = np.array(((0, -n[2], n[1]), (n[2], 0, -n[0]), (-n[1], n[0], 0)))
        self._floor_pos = m.geom_pos[floor.id].copy()
        self._c_kappa = params.longitudinal_stiffness
        front, rear = params.cornering_stiffness_front, params.cornering_stiffness_rear
        self._c_alpha = np.array([front, front, rear, rear])
        self._quat = np.empty(4)
        self.reset(m)

    def setup(self, m: mujoco.MjModel) -> None:
        """Tyre contacts carry the normal force only; this model gives the tangential one.
        The patch sites move every step, so MuJoCo must not copy their body's frame."""
        m.geom_condim[self._tyre] = 1
        m.site_sameframe[self._patch] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE

    def reset(self, m: mujoco.MjModel) -> None:
        """Zero the patch actuators (they hold the last step's force) and the diagnostics;
        call before the mj_forward of a reset, so that trials start alike."""
        m.actuator_biasprm[self._act_x, :3] = 0.0
        m.actuator_biasprm[self._act_y, :3] = 0.0
        self.force = np.zeros((4, 2))
        self.kappa = np.zeros(4)
        self.tan_alpha = np.zeros(4)
        self.grip_use = np.zeros(4)

    def place(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """Patch sites at the contact points (the middle of the sphere-floor overlap, as
        MuJoCo's contact pos), axes: heading and its left in the floor plane, normal."""
        mujoco.mj_kinematics(m, d)
        n = self._normal
        heading = d.site_xmat[self._hub_site][:, 0::3]  # (4, 3) hub x axes, world
        ex = heading - np.outer(heading @ n, n)
        ex /= np.sqrt(np.einsum("ki,ki->k", ex, ex))[:, None]
        ey = ex @ self._n_cross.T  # n x ex
        rot = d.xmat[self._wheel].reshape(4, 3, 3)  # wheel frames, world
        down = n @ rot  # (4, 3) R^T n: the normal in each wheel's frame
        height = np.einsum("ki,i->k", d.xpos[self._wheel] - self._floor_pos, n)
        arm = 0.5 * (self.radius + height)  # m, centre to contact point
        m.site_pos[self._patch] = -arm[:, None] * down
        local = np.empty((4, 3, 3))  # R^T [ex ey n], row-major per wheel
        local[:, :, 0] = np.einsum("kji,kj->ki", rot, ex)
        local[:, :, 1] = np.einsum("kji,kj->ki", rot, ey)
        local[:, :, 2] = down
        quat = self._quat
        for i, s in enumerate(self._patch):
            mujoco.mju_mat2Quat(quat, local[i].ravel())
            m.site_quat[s] = quat

    def apply(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """Tyre forces of this step's slip into the patch actuators (bias = F - dF/du u)."""
        u_x = d.actuator_velocity[self._act_x]  # m/s, tyre material at the patch, along
        u_y = d.actuator_velocity[self._act_y]  # the heading / to its left: -(slip velocity)
        hub_x = d.sensordata[self._hub_vx]  # m/s, hub velocity along the heading
        big_v = np.maximum(np.abs(hub_x), self.params.low_speed)
        kappa, tan_a = -u_x / big_v, u_y / big_v
        fz = d.sensordata[self._fz_adr]
        mu = m.geom_friction[self._tyre, 0]
        fx, fy, dfx, dfy = dugoff_jacobian(kappa, tan_a, fz, mu, self._c_kappa, self._c_alpha)
        kx = -dfx / big_v  # N s/m, dFx/du_x <= 0
        ky = dfy / big_v  # N s/m, dFy/du_y <= 0
        # MuJoCo adds K J (qvel' - qvel) to the force; J qvel' - J qvel is the change of u
        # minus dJ qvel, the turn of the patch axes (rate spin_n about the normal) against
        # the hub velocity; adding K dJ qvel makes it backward Euler in u (in a steady turn
        # without it the tyre sees a slip angle offset by the yaw rate x h, 0.12 deg at 1 rad/s)
        spin_n = d.cvel[self._parent, :3] @ self._normal  # rad/s
        h = m.opt.timestep
        hub_y = d.sensordata[self._hub_vx + 1]
        bias = m.actuator_biasprm
        bias[self._act_x, 0] = fx - kx * u_x + kx * h * spin_n * hub_y
        bias[self._act_x, 2] = kx
        bias[self._act_y, 0] = fy - ky * u_y - ky * h * spin_n * hub_x
        bias[self._act_y, 2] = ky
        self.force = np.stack((fx, fy), axis=1)
        self.kappa = kappa
        self.tan_alpha = tan_a
        cap = mu * np.maximum(fz, 0.0)
        self.grip_use = np.where(cap > 0, np.hypot(fx, fy) / np.where(cap > 0, cap, 1.0), 0.0)


def floor_normal(m: mujoco.MjModel) -> tuple[float, float, float]:
    """World direction of the floor plane's normal (its geom z axis)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, m.geom_quat[m.geom("floor").id])
    return float(mat[2]), float(mat[5]), float(mat[8])


__all__ = [
    "TYRE_MODELS",
    "WHEELS",
    "TyreForces",
    "TyreParams",
    "add_tyre_actuators",
    "dugoff",
    "dugoff_jacobian",
    "single_track_steady_state",
    "understeer_gradient",
]
