<!--
  Waveshare JetRacer: four-wheel car, front Ackermann steering, one DC motor per rear wheel.

  Units: SI (m, kg, s, rad, N, N m). Sources: "paper" = Zaborniak et al. 2025 (docs/theory.md);
  "vehicle.py" = sim/robots/vehicle.py VehicleParams; "REF" = docs/theory.md §9 (MuJoCo facts);
  "est." = our estimate for the JetRacer (no datasheet at hand), to be replaced by measurement.

  Frames: the chassis body origin lies at mid-wheelbase on the centre line, at wheel-centre
  height; x forward, y left, z up. The kinematic reference point is the site "rear_axle".
  sim/robots/jetracer/plant.py reads wheelbase, track and wheel radius from this file (site, body and
  geom positions) and refuses a VehicleParams that disagrees.

  Derived numbers (checked in tests/test_mujoco_plant.py):
    wheelbase L = 0.075 - (-0.075) = 0.15 m (paper); front and rear track = 2 * 0.08 = 0.16 m
    (vehicle.py); total mass 1.0 + 2 * (0.02 + 0.04) + 2 * 0.04 = 1.2 kg;
    centre of gravity x = (1.0 * -0.021 + 0.12 * 0.075 + 0.08 * -0.075) / 1.2 = -0.015 m,
    i.e. 0.06 m ahead of the rear axle (60 percent of the weight on the rear axle);
    z = 1.0 * 0.036 / 1.2 = 0.030 m above the axle = 0.063 m above the ground.
-->
<mujoco model="jetracer">
  <!-- every body carries an explicit inertial; geoms only collide or show -->
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>

  <!-- REF: 0.002 s, implicitfast, elliptic cone, impratio 10, Newton (10 ms diverged) -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"
          solver="Newton" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <default>
    <!-- tyre collision geom: sphere (REF: cylinders chatter in turns), sliding friction only
         (condim 3). priority 1 makes the tyre's friction the contact's friction against the
         floor (priority 0), so the plant sets the surface mu under each wheel on the tyre geom.
         friction[0] = 1.0 is the default floor mu (dry floor, est.); the plant overwrites it. -->
    <default class="tyre">
      <geom type="sphere" size="0.033" condim="3" priority="1" friction="1.0 0.005 0.0001"
            contype="2" conaffinity="1" rgba="0.1 0.1 0.1 0"/>
    </default>
    <!-- visual-only wheel: cylinder radius 0.033 m (est., 65-66 mm RC tyres), half width
         0.0125 m (est.), axis along the wheel axle (body y) -->
    <default class="wheel_visual">
      <geom type="cylinder" size="0.033 0.0125" zaxis="0 1 0" contype="0" conaffinity="0"
            group="1" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.35 0.35 0.35" rgb2="0.45 0.45 0.45"/>
    <material name="grid" texture="grid" texrepeat="20 20" reflectance="0"/>
  </asset>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <!-- plane floor (REF: a plane, not boxes), half size 10 m x 10 m (est. lab floor; the
         plant reports leaving it as a failure). Floor friction does not enter the tyre
         contacts (tyre priority 1). contype 1 / conaffinity 2: collides with tyres and the
         chassis box only. -->
    <geom name="floor" type="plane" size="10 10 0.05" material="grid" contype="1"
          conaffinity="2" friction="1.0 0.005 0.0001"/>

    <!-- chassis; free joint; pose set by the plant at reset (rear axle at the start pose) -->
    <body name="chassis" pos="0 0 0.033">
      <freejoint name="root"/>
      <!-- chassis + Jetson Nano + 3 x 18650 pack + body shell: 1.0 kg (est.); its own centre
           of mass 0.054 m ahead of the rear axle and 0.036 m above the axle so that the whole
           car's CoG is at site "cog" (see header); inertia of a 0.25 x 0.16 x 0.08 m uniform
           box of 1.0 kg: (b^2+c^2)/12 etc. (est.) -->
      <inertial pos="-0.021 0 0.036" mass="1.0" diaginertia="0.00267 0.00574 0.00734"/>
      <!-- kinematic reference point: rear-axle midpoint (paper, Sec. 3), axes = chassis axes -->
      <site name="rear_axle" pos="-0.075 0 0" size="0.006" rgba="1 0 0 1"/>
      <!-- centre of gravity of the whole car (header): sideslip beta is measured here -->
      <site name="cog" pos="-0.015 0 0.030" size="0.006" rgba="0 0 1 1"/>
      <!-- non-spinning hub sites of the rear wheels: hub velocity for slip angle / ratio -->
      <site name="hub_rl" pos="-0.075 0.08 0" size="0.003"/>
      <site name="hub_rr" pos="-0.075 -0.08 0" size="0.003"/>
      <!-- body shell: visual box 0.24 x 0.14 x 0.06 m (est.); its bottom 0.043 m above ground -->
      <geom name="shell" class="visual" type="box" pos="0 0 0.04" size="0.12 0.07 0.03"
            rgba="0.1 0.4 0.8 0.6"/>
      <!-- collision box (same extent) touches the floor only when the car rolls over or
           bottoms out; contype 2 / conaffinity 1: floor only, never the tyres -->
      <geom name="chassis_box" type="box" pos="0 0 0.04" size="0.12 0.07 0.03"
            contype="2" conaffinity="1" rgba="0 0 0 0"/>

      <!-- Front left steering knuckle. Pivot at the wheel centre (zero scrub radius, est.),
           at x = +L/2 = 0.075 m (paper L = 0.15 m), y = +D/2 = 0.08 m (vehicle.py D = 0.16 m).
           Servo (est., standard hobby servo, 0.12 s / 60 deg): small-signal response of
           I s^2 + b s + kp with armature I = 1e-4 kg m^2, joint damping b = 0.032 N m s/rad,
           kp = 2 N m/rad: poles at -85 and -235 rad/s, -3 dB bandwidth about 12 Hz,
           equivalent first-order time constant b / kp = 16 ms (measured: 63 percent of a
           0.02 rad step in 18 ms); torque limit 0.28 N m gives a slew limit of
           0.28 / 0.032 = 8.75 rad/s (about 0.12 s / 60 deg; 90 percent of a 0.5 rad step in
           58 ms). Range +-0.75 rad covers the inner wheel at the bicycle limit 30 deg
           (eq. 21: 39.8 deg). -->
      <body name="knuckle_fl" pos="0.075 0.08 0">
        <inertial pos="0 0 0" mass="0.02" diaginertia="2e-6 2e-6 2e-6"/>
        <joint name="steer_fl" type="hinge" axis="0 0 1" range="-0.75 0.75" damping="0.032"
               armature="1e-4"/>
        <site name="hub_fl" pos="0 0 0" size="0.003"/>
        <!-- wheel 0.04 kg (est.); I = m r^2 / 2 about the axle; free rolling, bearing
             damping 1e-5 N m s/rad (est.) -->
        <body name="wheel_fl">
          <inertial pos="0 0 0" mass="0.04" diaginertia="1.2e-5 2.2e-5 1.2e-5"/>
          <joint name="spin_fl" type="hinge" axis="0 1 0" damping="1e-5"/>
          <geom name="tyre_fl" class="tyre"/>
          <geom class="wheel_visual"/>
        </body>
      </body>

      <!-- front right knuckle: mirror of the left one -->
      <body name="knuckle_fr" pos="0.075 -0.08 0">
        <inertial pos="0 0 0" mass="0.02" diaginertia="2e-6 2e-6 2e-6"/>
        <joint name="steer_fr" type="hinge" axis="0 0 1" range="-0.75 0.75" damping="0.032"
               armature="1e-4"/>
        <site name="hub_fr" pos="0 0 0" size="0.003"/>
        <body name="wheel_fr">
          <inertial pos="0 0 0" mass="0.04" diaginertia="1.2e-5 2.2e-5 1.2e-5"/>
          <joint name="spin_fr" type="hinge" axis="0 1 0" damping="1e-5"/>
          <geom name="tyre_fr" class="tyre"/>
          <geom class="wheel_visual"/>
        </body>
      </body>

      <!-- rear wheels at x = -L/2, y = +-D/2 (rear track = front track, est.); driven.
           armature 2e-5 kg m^2: motor rotor inertia reflected through the gearbox (est.) -->
      <body name="wheel_rl" pos="-0.075 0.08 0">
        <inertial pos="0 0 0" mass="0.04" diaginertia="1.2e-5 2.2e-5 1.2e-5"/>
        <joint name="spin_rl" type="hinge" axis="0 1 0" damping="1e-5" armature="2e-5"/>
        <geom name="tyre_rl" class="tyre"/>
        <geom class="wheel_visual"/>
      </body>
      <body name="wheel_rr" pos="-0.075 -0.08 0">
        <inertial pos="0 0 0" mass="0.04" diaginertia="1.2e-5 2.2e-5 1.2e-5"/>
        <joint name="spin_rr" type="hinge" axis="0 1 0" damping="1e-5" armature="2e-5"/>
        <geom name="tyre_rr" class="tyre"/>
        <geom class="wheel_visual"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- steering servos: targets are the Ackermann wheel angles (rad), see knuckle comment -->
    <position name="servo_fl" joint="steer_fl" kp="2" ctrlrange="-0.75 0.75"
              forcerange="-0.28 0.28"/>
    <position name="servo_fr" joint="steer_fr" kp="2" ctrlrange="-0.75 0.75"
              forcerange="-0.28 0.28"/>
    <!-- Rear drive, one DC gear motor per wheel (JetRacer AI kit; REF). A voltage-driven DC
         motor gives wheel torque (K/R) (V - K w) = kv (w_cmd - w) with V = K w_cmd: a velocity
         actuator whose gain kv = K^2 / R is the back-EMF damping, not a stiff servo, so the
         two wheels act as a differential (REF). kv = 0.003 N m s/rad (est.): speed time
         constant m r^2 / (2 kv) = 1.2 * 0.033^2 / 0.006 = 0.22 s. Torque limit 0.15 N m per
         wheel (est., stall / ESC current limit: 4.5 N per wheel, about 0.8 g on the whole
         car, so launches at full command spin the wheels). Command in rad/s of the wheel;
         +-80 rad/s covers the top speed 2.5 m/s / 0.033 m = 75.8 rad/s (vehicle.py). -->
    <velocity name="motor_rl" joint="spin_rl" kv="0.003" ctrlrange="-80 80"
              forcerange="-0.15 0.15"/>
    <velocity name="motor_rr" joint="spin_rr" kv="0.003" ctrlrange="-80 80"
              forcerange="-0.15 0.15"/>
  </actuator>

  <sensor>
    <!-- pose of the kinematic reference point (world frame) -->
    <framepos name="rear_axle_pos" objtype="site" objname="rear_axle"/>
    <framequat name="rear_axle_quat" objtype="site" objname="rear_axle"/>
    <!-- body-frame velocities: at the CoG (sideslip) and at each non-spinning hub, in the
         hub site's frame (x = wheel heading for the steered knuckles) -->
    <velocimeter name="cog_vel" site="cog"/>
    <velocimeter name="hub_fl_vel" site="hub_fl"/>
    <velocimeter name="hub_fr_vel" site="hub_fr"/>
    <velocimeter name="hub_rl_vel" site="hub_rl"/>
    <velocimeter name="hub_rr_vel" site="hub_rr"/>
    <!-- knuckle angles (rad) and wheel spin rates (rad/s), order FL, FR, RL, RR -->
    <jointpos name="steer_fl_pos" joint="steer_fl"/>
    <jointpos name="steer_fr_pos" joint="steer_fr"/>
    <jointvel name="spin_fl_vel" joint="spin_fl"/>
    <jointvel name="spin_fr_vel" joint="spin_fr"/>
    <jointvel name="spin_rl_vel" joint="spin_rl"/>
    <jointvel name="spin_rr_vel" joint="spin_rr"/>
    <!-- tyre-floor contact of each wheel (matched by geom name, one sphere-plane contact each;
         mindist reduction is deterministic): found flag, force in the contact frame (normal
         first, N) and contact point (world, m) -->
    <contact name="tyre_fl_contact" geom1="floor" geom2="tyre_fl" num="1" reduce="mindist"
             data="found force pos"/>
    <contact name="tyre_fr_contact" geom1="floor" geom2="tyre_fr" num="1" reduce="mindist"
             data="found force pos"/>
    <contact name="tyre_rl_contact" geom1="floor" geom2="tyre_rl" num="1" reduce="mindist"
             data="found force pos"/>
    <contact name="tyre_rr_contact" geom1="floor" geom2="tyre_rr" num="1" reduce="mindist"
             data="found force pos"/>
  </sensor>
</mujoco>
