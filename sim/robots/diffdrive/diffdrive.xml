<!--
  A JetBot-like differential-drive robot: two driven wheels on one axle, one DC gear motor
  each, and a passive ball caster ahead of the axle; Jetson Nano on the deck (Waveshare's
  JetBot class, the JetRacer's sibling on the same Jetson Nano).

  Units: SI (m, kg, s, rad, N, N m). Sources: "REF" = docs/theory.md §9 (MuJoCo facts, the
  same as sim/models/jetracer.xml uses); "car" = the value of sim/models/jetracer.xml, kept
  because the two robots share the motor and tyre modelling; "est." = our estimate for a
  JetBot-class robot (no datasheet at hand), to be replaced by measurement.

  Frames: the chassis body origin is the midpoint of the driven axle at wheel-centre height;
  x forward (towards the caster), y left, z up. The kinematic reference point of the
  unicycle (eq. 23) is that midpoint: site "rear_axle" (the driven axle is the rear one,
  the caster rides ahead). sim/robots/diffdrive/plant.py reads track and wheel radius from
  this file (body and geom positions).

  Derived numbers (checked in tests/test_diffdrive.py):
    track b = 2 * 0.06 = 0.12 m (est.); wheel radius r = 0.03 m (est., 60 mm wheels);
    total mass m = 0.70 + 2 * 0.05 = 0.80 kg (est.);
    centre of gravity x_cg = 0.70 * 0.035 / 0.80 = 0.0306 m ahead of the axle, so the
    caster (0.075 m ahead) carries 0.0306 / 0.075 = 41 percent of the weight (3.2 N) and
    each driven wheel 2.3 N; height h = 0.03 + 0.70 * 0.02 / 0.80 = 0.0475 m;
    speed loop, proportional part alone: tau_v = (m r^2 / 2 + J_w) / kv with
      J_w = 2.25e-5 + 2e-5 kg m^2 per wheel = (0.80 * 0.03^2 / 2 + 4.25e-5) / 0.003
      = 0.134 s; with the integral part (ki = 0.006) the 63 percent rise is 0.12 s with
      13 percent overshoot (validate-model of the diffdrive measures it);
    top wheel speed 30 rad/s -> 0.9 m/s straight, 2 * 0.9 / 0.12 = 15 rad/s turning in place.
-->
<mujoco model="diffdrive">
  <!-- every body carries an explicit inertial; geoms only collide or show -->
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>

  <!-- REF: 0.002 s, implicitfast, elliptic cone, impratio 10, Newton (as the car) -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"
          solver="Newton" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <default>
    <!-- tyre collision geom: sphere (REF: cylinders chatter in turns), sliding friction only
         (condim 3), priority 1 so the tyre's friction is the contact's (the plant sets the
         floor mu on it), as the car's. friction[0] = 1.0: dry floor (car, est.) -->
    <default class="tyre">
      <geom type="sphere" size="0.03" condim="3" priority="1" friction="1.0 0.005 0.0001"
            contype="2" conaffinity="1" rgba="0.1 0.1 0.1 0"/>
    </default>
    <!-- visual-only wheel: cylinder radius 0.03 m, half width 0.005 m (est., 60 x 10 mm
         wheels), axis along the axle (body y) -->
    <default class="wheel_visual">
      <geom type="cylinder" size="0.03 0.005" zaxis="0 1 0" contype="0" conaffinity="0"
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
    <!-- plane floor, half size 10 m x 10 m (car, est. lab floor; leaving it fails the
         trial); contype 1 / conaffinity 2: tyres, caster and chassis box only -->
    <geom name="floor" type="plane" size="10 10 0.05" material="grid" contype="1"
          conaffinity="2" friction="1.0 0.005 0.0001"/>

    <!-- chassis; free joint; the plant places it at reset (axle midpoint at the start pose) -->
    <body name="chassis" pos="0 0 0.03">
      <freejoint name="root"/>
      <!-- chassis plate + Jetson Nano + 3 x 18650 pack + motors: 0.70 kg (est.); its centre
           of mass 0.035 m ahead of the axle (the battery pack low over the caster) and
           0.02 m above it (est.); inertia of a 0.15 x 0.10 x 0.06 m uniform box of 0.70 kg,
           (b^2 + c^2) / 12 etc. (est.) -->
      <inertial pos="0.035 0 0.02" mass="0.70" diaginertia="0.000793 0.00152 0.0019"/>
      <!-- kinematic reference point: the axle midpoint (unicycle, eq. 23), chassis axes -->
      <site name="rear_axle" pos="0 0 0" size="0.006" rgba="1 0 0 1"/>
      <!-- non-spinning hub sites of the two wheels: hub velocity for the slip ratio -->
      <site name="hub_left" pos="0 0.06 0" size="0.003"/>
      <site name="hub_right" pos="0 -0.06 0" size="0.003"/>
      <!-- deck: visual box 0.15 x 0.10 x 0.05 m (est.), bottom 0.015 m above the axle -->
      <geom name="deck" class="visual" type="box" pos="0.03 0 0.04" size="0.075 0.045 0.025"
            rgba="0.85 0.55 0.1 0.8"/>
      <!-- collision box (same extent): touches the floor only when the robot tips over;
           contype 2 / conaffinity 1: floor only -->
      <geom name="chassis_box" type="box" pos="0.03 0 0.04" size="0.075 0.045 0.025"
            contype="2" conaffinity="1" rgba="0 0 0 0"/>
      <!-- ball caster 0.075 m ahead of the axle (est.), ball radius 0.01 m (est., a 3/4 in
           ball caster) resting on the floor with the wheels. condim 1: a normal force and no
           friction, the ideal free-rolling ball (est.: a real caster adds a small rolling
           and swivel drag, not modelled); priority 2 so that the contact takes the caster's
           condim (with equal priorities MuJoCo takes the larger, the floor's 3). Drawn as its
           ball. -->
      <geom name="caster" type="sphere" pos="0.075 0 -0.02" size="0.01" condim="1"
            priority="2" contype="2" conaffinity="1" rgba="0.7 0.7 0.7 1"/>

      <!-- driven wheels at y = +-b/2 = +-0.06 m (est.); wheel 0.05 kg (est.), I = m r^2 / 2
           = 2.25e-5 about the axle, m (3 r^2 + w^2) / 12 = 1.15e-5 about the others;
           armature 2e-5 kg m^2: motor rotor inertia through the gearbox (car, est.);
           bearing damping 1e-5 N m s/rad (car, est.); actuatorfrcrange: the motor's torque
           limit, 0.05 N m on the sum of its two actuators (est., gear-motor stall torque,
           see the actuators) -->
      <body name="wheel_left" pos="0 0.06 0">
        <inertial pos="0 0 0" mass="0.05" diaginertia="1.15e-5 2.25e-5 1.15e-5"/>
        <joint name="spin_left" type="hinge" axis="0 1 0" damping="1e-5" armature="2e-5"
               actuatorfrcrange="-0.05 0.05"/>
        <geom name="tyre_left" class="tyre"/>
        <geom class="wheel_visual"/>
      </body>
      <body name="wheel_right" pos="0 -0.06 0">
        <inertial pos="0 0 0" mass="0.05" diaginertia="1.15e-5 2.25e-5 1.15e-5"/>
        <joint name="spin_right" type="hinge" axis="0 1 0" damping="1e-5" armature="2e-5"
               actuatorfrcrange="-0.05 0.05"/>
        <geom name="tyre_right" class="tyre"/>
        <geom class="wheel_visual"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- One DC gear motor per wheel with a wheel-speed loop on its encoder (est.: JetBot-class
         kits with encoder motors run a PI speed loop on the driver board). Proportional
         part as the car's motor (REF): the back-EMF damping of a voltage-driven DC motor,
         torque (K/R) (V - K w) = kv (w_cmd - w), a velocity actuator, kv = 0.003 N m s/rad
         (car, est.). Integral part: an intvelocity actuator on the same joint, torque
         ki (integral of w_cmd - wheel angle), ki = 0.006 N m/rad (est.): without it a
         steady load leaves a speed error, and in a turn the yaw moment of the lateral tyre
         force about the CoG (m v omega x_cg) makes the yaw rate droop by
         2 r^2 m v x_cg / (b^2 kv) (31 percent at 0.3 m/s with this CoG). Torque limit
         0.05 N m per wheel on the sum (the joints' actuatorfrcrange, est., gear-motor
         stall): 1.7 N at the tyre, launches at 4.2 m/s^2, below g x_cg / h = 6.3 m/s^2
         where the caster would lift (header) and below the grip of a dry floor (each
         driven wheel carries 2.3 N).
         Commands in rad/s of the wheel, +-30 rad/s (est.: a 1:48 gear motor near 290 rpm
         no-load), 0.9 m/s with r = 0.03 m; the activation range of the integral part is
         the wheel angle, unbounded in practice (+-1e6 rad). -->
    <velocity name="motor_left" joint="spin_left" kv="0.003" ctrlrange="-30 30"/>
    <velocity name="motor_right" joint="spin_right" kv="0.003" ctrlrange="-30 30"/>
    <intvelocity name="motor_left_i" joint="spin_left" kp="0.006" ctrlrange="-30 30"
                 actrange="-1e6 1e6"/>
    <intvelocity name="motor_right_i" joint="spin_right" kp="0.006" ctrlrange="-30 30"
                 actrange="-1e6 1e6"/>
  </actuator>

  <sensor>
    <!-- pose of the kinematic reference point (world frame) -->
    <framepos name="rear_axle_pos" objtype="site" objname="rear_axle"/>
    <framequat name="rear_axle_quat" objtype="site" objname="rear_axle"/>
    <!-- body-frame velocity of the axle midpoint (its y component is the unicycle's
         lateral slip, 0 without slip) and of each non-spinning hub -->
    <velocimeter name="axle_vel" site="rear_axle"/>
    <velocimeter name="hub_left_vel" site="hub_left"/>
    <velocimeter name="hub_right_vel" site="hub_right"/>
    <!-- wheel spin rates (rad/s), left then right -->
    <jointvel name="spin_left_vel" joint="spin_left"/>
    <jointvel name="spin_right_vel" joint="spin_right"/>
    <!-- tyre-floor and caster-floor contacts: found flag, force in the contact frame
         (normal first, N), contact point (world, m) -->
    <contact name="tyre_left_contact" geom1="floor" geom2="tyre_left" num="1" reduce="mindist"
             data="found force pos"/>
    <contact name="tyre_right_contact" geom1="floor" geom2="tyre_right" num="1" reduce="mindist"
             data="found force pos"/>
    <contact name="caster_contact" geom1="floor" geom2="caster" num="1" reduce="mindist"
             data="found force pos"/>
  </sensor>
</mujoco>
