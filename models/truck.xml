<!--
  Scaled RC truck (Traxxas Maxx class, Table I of Han & Yi, AIM 2022) for ski-stunt driving
  on its RIGHT-side wheels.  All names used by code are in twin/names.py.

  Frame of the chassis body: origin at the centre of the rear axle on the ground (four-wheel
  pose), x forward, y left, z up.  Angles in radians (angle="radian").

  Geometry and mass (checked by tests/test_twin_model.py, measured by twin/params.py):
    wheelbase l1 = 0.48 m; tyre radius r = 0.085 m, width 0.07 m; tyre outer edges at
    y = +-0.25 m, so the stunt-side contact line C1C2 (outer edge of the right tyres) is
    y_G = 0.25 m from the CoM; CoM at x = 0.24 m, z = 0.29 m (z_G); total mass 11.4 kg:
    chassis 9.6 + 4 wheels x 0.4 + 2 knuckles x 0.1.
    phi_G = pi/2 - atan(z_G / y_G) = 40.76 deg.
  Inertia: chassis box-like 9.6 kg, 0.60 x 0.35 x 0.20 m  ->  diag(0.15, 0.32, 0.386) kg m^2
    about its CoM; with the wheels that gives ~2.0 kg m^2 about the contact line (DESIGN 2,
    item 7: Table I's 1.35 is below m l_G^2 = 1.67 and cannot be physical).
  Steering: Ackermann; the servo drives the right (stunt-side) knuckle, which is the exact
    bicycle-equivalent wheel for the contact line C1C2 (yaw_rate = v tan(steer) / l1 at C2
    in four-wheel pose); the left knuckle follows through a joint equality (quartic fit of
    cot(d_L) = cot(d_R) - w / l1, w = 0.43 m wheel track, error < 0.5 deg over +-32 deg).
    PID position servo, rate-limited by slewmax = 6 rad/s (0.17 s / 60 deg, a standard RC
    servo), ctrlrange +-30 deg.
  Drive: rear-wheel drive, one velocity servo per rear wheel (motor + electronic
    differential: the twin sets each wheel's target from the commanded speed and the
    path curvature); the front wheels roll free.  A locked 4WD scrubs speed in turns
    (DESIGN 2b); RWD keeps the two-wheel contact line driven by the right rear wheel.
  Tyres: cylinders, condim 3 (condim 4/6 brakes a tilted wheel, DESIGN 2b), friction 1.2
    (ground 0.1: MuJoCo takes the larger friction of a pair, so the tyre sets it).
  Training wheel: frictionless sphere outrigger on the right side that touches the ground
    at roll = +5 deg beyond balance (body tilt phi_G + 5 deg = 45.76 deg); own priority,
    condim 1, stiff over-damped solref so it neither bounces the truck back nor trips it.
  Collision groups: truck geoms contype 2 / conaffinity 1, world geoms contype 1 /
    conaffinity 2: the truck never collides with itself.
-->
<mujoco model="skistunt_truck">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <default class="truck">
      <geom contype="2" conaffinity="1" condim="3" friction="0.5 0.005 0.0001"/>
      <default class="tyre">
        <geom type="cylinder" size="0.085 0.035" zaxis="0 1 0" condim="3" friction="1.2 0.005 0.0001"
              rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
      <default class="wheel_joint">
        <joint type="hinge" axis="0 1 0" damping="0.0005" armature="0.0002"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0" childclass="truck">
      <freejoint name="chassis_free"/>
      <inertial pos="0.235 0 0.3284375" mass="9.6" diaginertia="0.15 0.32 0.386"/>
      <!-- collision shell: touching the ground with it means a rollover -->
      <geom name="chassis_shell" type="box" pos="0.24 0 0.27" size="0.32 0.2 0.13"
            rgba="0.8 0.2 0.1 0.6"/>
      <geom name="chassis_deck" class="visual" type="box" pos="0.24 0 0.15" size="0.3 0.16 0.01"
            rgba="0.3 0.3 0.3 1"/>
      <!-- training-wheel outrigger (right side): arm is visual only, the sphere collides -->
      <geom name="training_arm" class="visual" type="capsule" fromto="0.24 -0.18 0.16 0.24 -0.3319 0.12"
            size="0.008" rgba="0.6 0.6 0.6 1"/>
      <geom name="training_wheel" type="sphere" pos="0.24 -0.3319 0.12" size="0.025"
            priority="5" condim="1" friction="0 0 0" solref="0.004 2" solimp="0.95 0.99 0.001"
            rgba="0.9 0.9 0.1 1"/>
      <site name="imu" pos="0.24 0 0.29" size="0.01"/>
      <site name="c2" pos="0 -0.25 0" size="0.008" rgba="0 1 0 1"/>
      <site name="c1" pos="0.48 -0.25 0" size="0.008" rgba="0 1 0 1"/>
      <site name="com_nominal" pos="0.24 0 0.29" size="0.006" rgba="1 0 1 1"/>

      <body name="wheel_rl" pos="0 0.215 0.085">
        <joint name="wheel_rl_spin" class="wheel_joint"/>
        <inertial pos="0 0 0" mass="0.4" diaginertia="0.0012 0.002 0.0012"/>
        <geom name="tyre_rl" class="tyre"/>
      </body>
      <body name="wheel_rr" pos="0 -0.215 0.085">
        <joint name="wheel_rr_spin" class="wheel_joint"/>
        <inertial pos="0 0 0" mass="0.4" diaginertia="0.0012 0.002 0.0012"/>
        <geom name="tyre_rr" class="tyre"/>
      </body>
      <body name="knuckle_fl" pos="0.48 0.215 0.085">
        <joint name="steer_fl" type="hinge" axis="0 0 1" range="-0.7 1.0" damping="0.01"
               armature="0.0005"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="0.0001 0.0001 0.0001"/>
        <body name="wheel_fl">
          <joint name="wheel_fl_spin" class="wheel_joint"/>
          <inertial pos="0 0 0" mass="0.4" diaginertia="0.0012 0.002 0.0012"/>
          <geom name="tyre_fl" class="tyre"/>
        </body>
      </body>
      <body name="knuckle_fr" pos="0.48 -0.215 0.085">
        <joint name="steer_fr" type="hinge" axis="0 0 1" range="-0.6 0.6" damping="0.01"
               armature="0.0005"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="0.0001 0.0001 0.0001"/>
        <body name="wheel_fr">
          <joint name="wheel_fr_spin" class="wheel_joint"/>
          <inertial pos="0 0 0" mass="0.4" diaginertia="0.0012 0.002 0.0012"/>
          <geom name="tyre_fr" class="tyre"/>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- Ackermann: steer_fl = p(steer_fr), quartic fit of cot(dL) = cot(dR) - 0.43/0.48 -->
    <joint name="ackermann" joint1="steer_fl" joint2="steer_fr"
           polycoef="0 1.01522199 0.93541643 0.61652686 -0.01237204" solref="0.005 1"/>
  </equality>

  <actuator>
    <!-- steering servo on the stunt-side knuckle: +-30 deg (0.5236 rad), 6 rad/s slew -->
    <pid name="steer_servo" joint="steer_fr" input="pos" kp="60" kv="1.2" slewmax="6.0"
         ctrlrange="-0.5235988 0.5235988" forcerange="-12 12"/>
    <!-- rear-wheel drive: velocity servos [rad/s of the wheel], torque-limited motor -->
    <velocity name="drive_rl" joint="wheel_rl_spin" kv="0.4" ctrlrange="-120 120" forcerange="-4 4"/>
    <velocity name="drive_rr" joint="wheel_rr_spin" kv="0.4" ctrlrange="-120 120" forcerange="-4 4"/>
  </actuator>

  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <velocimeter name="imu_vel" site="imu"/>
    <jointvel name="enc_rl" joint="wheel_rl_spin"/>
    <jointvel name="enc_rr" joint="wheel_rr_spin"/>
    <jointvel name="enc_fl" joint="wheel_fl_spin"/>
    <jointvel name="enc_fr" joint="wheel_fr_spin"/>
    <jointpos name="steer_pos" joint="steer_fr"/>
    <contact name="touch_rl" geom1="tyre_rl" data="found"/>
    <contact name="touch_rr" geom1="tyre_rr" data="found"/>
    <contact name="touch_fl" geom1="tyre_fl" data="found"/>
    <contact name="touch_fr" geom1="tyre_fr" data="found"/>
    <contact name="touch_training" geom1="training_wheel" data="found"/>
    <contact name="touch_shell" geom1="chassis_shell" data="found"/>
  </sensor>
</mujoco>
