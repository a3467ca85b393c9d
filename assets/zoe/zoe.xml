<!--
  Zoë, the passively steered Atacama rover (Seegmiller & Wettergreen, IROS 2011).

  MuJoCo frame: x forward, y left, z up. The paper's robot frame (x right,
  y forward) is this one turned by 90° about z, a proper rotation, so steer
  angles θ and axle roll φ keep their signs. Every number's source is in
  README.md next to this file.

  Kinematic chain, as in the paper's eq. (6): chassis -> (roll hinge, then
  steer hinge) at y = ±L/2 -> axle -> four wheels D below the joints.
  No steering actuator anywhere: Zoë steers only through wheel-speed
  differences.
-->
<mujoco model="zoe">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="zoe">
      <!-- rover geoms collide with the terrain (contype 1) but not with each other -->
      <geom contype="2" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="passive_roll">
        <!-- axle roll about the forward axis; range: low-confidence public value (README) -->
        <joint type="hinge" axis="1 0 0" range="-0.5 0.5" damping="5" armature="0.01"/>
      </default>
      <default class="passive_steer">
        <!-- axle steer (yaw) about the rolled axle's z; range: low-confidence public value -->
        <joint type="hinge" axis="0 0 1" range="-0.785398 0.785398" damping="5" armature="0.01"/>
      </default>
      <default class="wheel">
        <!-- armature: reflected inertia of the geared drive; keeps the force-limited servo stable (README) -->
        <joint type="hinge" axis="0 1 0" damping="0" armature="4"/>
        <!-- cylinder, axis along y: radius Rw = 0.325 m (Table I), 0.2 m wide -->
        <geom type="cylinder" size="0.325 0.1" zaxis="0 1 0" mass="3.95" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="wheel_motor">
        <!-- stiff velocity servo: holds its rate under climbing torque (README) -->
        <velocity kv="3000" forcerange="-500 500" ctrlrange="-4 4"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0.444" childclass="zoe">
      <freejoint name="root"/>
      <!-- 178.2 kg = 90 % of 198 kg (wmrde zoe.m); centre 0.35 m above the joints -->
      <geom name="chassis" type="box" size="0.8 0.6 0.2" pos="0 0 0.35" mass="178.2" rgba="0.85 0.85 0.8 1"/>
      <geom name="mast" class="visual" type="cylinder" size="0.04 0.5" pos="0.5 0 1.05" mass="0"
            rgba="0.6 0.6 0.6 1"/>
      <site name="imu" pos="0 0 0" size="0.03"/>
      <!-- follows the rover's position, not its orientation: steady video on rough ground -->
      <camera name="track" mode="track" pos="-2.5 5.5 2.2" xyaxes="-0.878 -0.479 0 0.146 -0.267 0.952"/>

      <body name="front_axle" pos="0.955 0 0">
        <joint name="front_roll" class="passive_roll"/>
        <joint name="front_steer" class="passive_steer"/>
        <!-- 2 kg axle beam, joint D = 0.119 m above the wheel centres (Table I) -->
        <geom name="front_axle" class="visual" type="box" size="0.08 0.72 0.06" pos="0 0 -0.119" mass="2"
              rgba="0.3 0.3 0.35 1"/>
        <site name="front_axle" pos="0 0 -0.119" size="0.02"/>
        <body name="wheel_fl" pos="0 0.82 -0.119">
          <joint name="wheel_fl" class="wheel"/>
          <geom name="wheel_fl" class="wheel"/>
        </body>
        <body name="wheel_fr" pos="0 -0.82 -0.119">
          <joint name="wheel_fr" class="wheel"/>
          <geom name="wheel_fr" class="wheel"/>
        </body>
      </body>

      <body name="rear_axle" pos="-0.955 0 0">
        <joint name="rear_roll" class="passive_roll"/>
        <joint name="rear_steer" class="passive_steer"/>
        <geom name="rear_axle" class="visual" type="box" size="0.08 0.72 0.06" pos="0 0 -0.119" mass="2"
              rgba="0.3 0.3 0.35 1"/>
        <site name="rear_axle" pos="0 0 -0.119" size="0.02"/>
        <body name="wheel_rl" pos="0 0.82 -0.119">
          <joint name="wheel_rl" class="wheel"/>
          <geom name="wheel_rl" class="wheel"/>
        </body>
        <body name="wheel_rr" pos="0 -0.82 -0.119">
          <joint name="wheel_rr" class="wheel"/>
          <geom name="wheel_rr" class="wheel"/>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- roll-averaging linkage: φ_rear = -φ_front (paper) -->
    <joint name="roll_linkage" joint1="rear_roll" joint2="front_roll" polycoef="0 -1 0 0 0"/>
  </equality>

  <actuator>
    <velocity name="wheel_fl" joint="wheel_fl" class="wheel_motor"/>
    <velocity name="wheel_fr" joint="wheel_fr" class="wheel_motor"/>
    <velocity name="wheel_rl" joint="wheel_rl" class="wheel_motor"/>
    <velocity name="wheel_rr" joint="wheel_rr" class="wheel_motor"/>
  </actuator>

  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framepos name="imu_pos" objtype="site" objname="imu"/>
    <jointpos name="front_steer" joint="front_steer"/>
    <jointpos name="rear_steer" joint="rear_steer"/>
    <jointpos name="front_roll" joint="front_roll"/>
    <jointpos name="rear_roll" joint="rear_roll"/>
    <jointvel name="wheel_fl" joint="wheel_fl"/>
    <jointvel name="wheel_fr" joint="wheel_fr"/>
    <jointvel name="wheel_rl" joint="wheel_rl"/>
    <jointvel name="wheel_rr" joint="wheel_rr"/>
    <jointpos name="wheel_fl_angle" joint="wheel_fl"/>
    <jointpos name="wheel_fr_angle" joint="wheel_fr"/>
    <jointpos name="wheel_rl_angle" joint="wheel_rl"/>
    <jointpos name="wheel_rr_angle" joint="wheel_rr"/>
  </sensor>
</mujoco>
