<!-- Yahboom DOGZILLA S1 robot dog (robot only; scene.xml adds floor and light).
     Provenance of every number: README.md in this directory. Frames and joint conventions:
     dogzilla_gait/policies/kinematics.py (the base frame is its body frame: origin at the
     centre of the four shoulder axes, x forward, y left, z up). -->
<mujoco model="dogzilla_s1">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="100"/>

  <default>
    <default class="dogzilla">
      <!-- Servo: damping = stall torque / no-load speed (back-EMF), see README. -->
      <joint type="hinge" damping="0.0419" armature="0.00056" frictionloss="0.0172"/>
      <position kp="5.59" kv="0.036" forcerange="-0.44 0.44" inheritrange="1"/>
      <site group="4" size="0.004" rgba="1 0.3 0.1 1"/>
      <!-- Joint ranges: kinematics.JOINT_LIMITS_RAD (vendor MOTOR_LIMIT through the
           servo calibration kinematics.servo_to_joint). -->
      <default class="shoulder">
        <joint range="-0.541052068118 0.541052068118"/>
      </default>
      <default class="thigh">
        <joint axis="0 -1 0" range="-1.623156204355 1.151917306316"/>
      </default>
      <default class="calf">
        <joint axis="0 -1 0" range="0.575958653158 2.844886680751"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <!-- Collision geoms touch only the floor (scene.xml: contype 1, conaffinity 0). -->
      <default class="collision">
        <geom contype="0" conaffinity="1" group="3"/>
        <default class="foot">
          <!-- Rubber foot; priority 1 makes its friction (not the floor's) the one used. -->
          <geom type="sphere" size="0.006" condim="3" priority="1" friction="1.0 0.005 0.0001"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="body" rgba="0.22 0.23 0.25 1"/>
    <material name="servo" rgba="0.08 0.08 0.09 1"/>
    <material name="leg" rgba="0.82 0.84 0.86 1"/>
    <material name="foot" rgba="0.05 0.05 0.05 1"/>
    <material name="accent" rgba="0.95 0.55 0.1 1"/>
  </asset>

  <worldbody>
    <body name="base" pos="0 0 0.111" childclass="dogzilla">
      <freejoint name="root"/>
      <!-- Yahboom URDF base_link inertial, moved from base_link to this frame. -->
      <inertial pos="-0.013111649 -0.00020554 0.013519184" mass="0.387351848"
        fullinertia="1.90614924e-04 1.05638408e-03 1.18548753e-03 1.61190978e-06 -3.19577698e-06 -1.54888786e-06"/>
      <camera name="track" mode="trackcom" pos="0.3 -0.36 0.14" xyaxes="0.7682 0.6402 0 -0.1833 0.2199 0.9582"/>
      <site name="imu" pos="0 0 0"/>
      <geom name="base_collision" class="collision" type="box" pos="-0.01992 0 0.02461"
        size="0.1045 0.0302 0.04095"/>
      <geom class="visual" type="box" pos="-0.01992 0 0.02461" size="0.1045 0.0302 0.04095"
        material="body"/>
      <!-- Camera (URDF camera_link height) on the front face, so the front is visible. -->
      <geom class="visual" type="box" pos="0.0856 0 0.0451" size="0.001 0.012 0.008" material="accent"/>
      <!-- Battery, Raspberry Pi and boards: 0.875 kg measured minus the URDF links. -->
      <body name="payload">
        <inertial pos="0 0 0" mass="0.269123817" diaginertia="6.5598930e-05 3.4313287e-04 3.6836322e-04"/>
      </body>
      <body name="FL_shoulder" pos="0.075 0.0225 0">
        <inertial pos="-0.0139720019 0.0250894093 0.009273289" mass="0.0196002548"
          fullinertia="5.89203493e-06 3.79042053e-06 6.88837035e-06 -5.67038081e-07 -2.62883769e-07 -1.16491569e-06"/>
        <joint name="FL_shoulder_joint" class="shoulder" axis="-1 0 0"/>
        <geom class="visual" type="box" pos="0 0.0158 0" size="0.011 0.0158 0.009" material="servo"/>
        <body name="FL_thigh" pos="0 0.0316 0">
          <inertial pos="-0.00689428079 -0.000957 -0.0299480399" mass="0.0123429497"
            fullinertia="5.47497408e-06 4.86023563e-06 1.83454594e-06 0 0 0"/>
          <joint name="FL_thigh_joint" class="thigh"/>
          <geom class="visual" type="cylinder" zaxis="0 1 0" size="0.012 0.007" material="servo"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.06" size="0.007" material="leg"/>
          <body name="FL_calf" pos="0 0 -0.06">
            <inertial pos="-0.00772050102 -0.00133200593 -0.0349581103" mass="0.0226878795"
              fullinertia="1.37119984e-05 1.36483004e-05 1.79547522e-06 0 2.43423072e-06 0"/>
            <joint name="FL_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.075" size="0.005" material="leg"/>
            <geom class="visual" type="sphere" pos="0 0 -0.075" size="0.006" material="foot"/>
            <geom name="FL_foot_collision" class="foot" pos="0 0 -0.075"/>
            <site name="FL_foot" pos="0 0 -0.075"/>
          </body>
        </body>
      </body>
      <body name="FR_shoulder" pos="0.075 -0.0225 0">
        <inertial pos="-0.0139720019 -0.0250894093 0.009273289" mass="0.0196002548"
          fullinertia="5.89203493e-06 3.79042053e-06 6.88837035e-06 5.67038081e-07 -2.62883769e-07 1.16491569e-06"/>
        <joint name="FR_shoulder_joint" class="shoulder" axis="1 0 0"/>
        <geom class="visual" type="box" pos="0 -0.0158 0" size="0.011 0.0158 0.009" material="servo"/>
        <body name="FR_thigh" pos="0 -0.0316 0">
          <inertial pos="-0.00689428079 0.000957 -0.0299480399" mass="0.0123429497"
            fullinertia="5.47497408e-06 4.86023563e-06 1.83454594e-06 0 0 0"/>
          <joint name="FR_thigh_joint" class="thigh"/>
          <geom class="visual" type="cylinder" zaxis="0 1 0" size="0.012 0.007" material="servo"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.06" size="0.007" material="leg"/>
          <body name="FR_calf" pos="0 0 -0.06">
            <inertial pos="-0.00772050102 0.00133200593 -0.0349581103" mass="0.0226878795"
              fullinertia="1.37119984e-05 1.36483004e-05 1.79547522e-06 0 2.43423072e-06 0"/>
            <joint name="FR_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.075" size="0.005" material="leg"/>
            <geom class="visual" type="sphere" pos="0 0 -0.075" size="0.006" material="foot"/>
            <geom name="FR_foot_collision" class="foot" pos="0 0 -0.075"/>
            <site name="FR_foot" pos="0 0 -0.075"/>
          </body>
        </body>
      </body>
      <body name="RL_shoulder" pos="-0.075 0.0225 0">
        <inertial pos="-0.0139720019 0.0250894093 0.009273289" mass="0.0196002548"
          fullinertia="5.89203493e-06 3.79042053e-06 6.88837035e-06 -5.67038081e-07 -2.62883769e-07 -1.16491569e-06"/>
        <joint name="RL_shoulder_joint" class="shoulder" axis="-1 0 0"/>
        <geom class="visual" type="box" pos="0 0.0158 0" size="0.011 0.0158 0.009" material="servo"/>
        <body name="RL_thigh" pos="0 0.0316 0">
          <inertial pos="-0.00689428079 -0.000957 -0.0299480399" mass="0.0123429497"
            fullinertia="5.47497408e-06 4.86023563e-06 1.83454594e-06 0 0 0"/>
          <joint name="RL_thigh_joint" class="thigh"/>
          <geom class="visual" type="cylinder" zaxis="0 1 0" size="0.012 0.007" material="servo"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.06" size="0.007" material="leg"/>
          <body name="RL_calf" pos="0 0 -0.06">
            <inertial pos="-0.00772050102 -0.00133200593 -0.0349581103" mass="0.0226878795"
              fullinertia="1.37119984e-05 1.36483004e-05 1.79547522e-06 0 2.43423072e-06 0"/>
            <joint name="RL_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.075" size="0.005" material="leg"/>
            <geom class="visual" type="sphere" pos="0 0 -0.075" size="0.006" material="foot"/>
            <geom name="RL_foot_collision" class="foot" pos="0 0 -0.075"/>
            <site name="RL_foot" pos="0 0 -0.075"/>
          </body>
        </body>
      </body>
      <body name="RR_shoulder" pos="-0.075 -0.0225 0">
        <inertial pos="-0.0139720019 -0.0250894093 0.009273289" mass="0.0196002548"
          fullinertia="5.89203493e-06 3.79042053e-06 6.88837035e-06 5.67038081e-07 -2.62883769e-07 1.16491569e-06"/>
        <joint name="RR_shoulder_joint" class="shoulder" axis="1 0 0"/>
        <geom class="visual" type="box" pos="0 -0.0158 0" size="0.011 0.0158 0.009" material="servo"/>
        <body name="RR_thigh" pos="0 -0.0316 0">
          <inertial pos="-0.00689428079 0.000957 -0.0299480399" mass="0.0123429497"
            fullinertia="5.47497408e-06 4.86023563e-06 1.83454594e-06 0 0 0"/>
          <joint name="RR_thigh_joint" class="thigh"/>
          <geom class="visual" type="cylinder" zaxis="0 1 0" size="0.012 0.007" material="servo"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.06" size="0.007" material="leg"/>
          <body name="RR_calf" pos="0 0 -0.06">
            <inertial pos="-0.00772050102 0.00133200593 -0.0349581103" mass="0.0226878795"
              fullinertia="1.37119984e-05 1.36483004e-05 1.79547522e-06 0 2.43423072e-06 0"/>
            <joint name="RR_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.075" size="0.005" material="leg"/>
            <geom class="visual" type="sphere" pos="0 0 -0.075" size="0.006" material="foot"/>
            <geom name="RR_foot_collision" class="foot" pos="0 0 -0.075"/>
            <site name="RR_foot" pos="0 0 -0.075"/>
          </body>
        </body>
      </body>

    </body>
  </worldbody>

  <!-- Actuator index = 3 * leg.index + joint (LEGS order FL, FR, RL, RR; shoulder, thigh,
       calf), so a (N, 4, 3) joint trajectory reshaped to (N, 12) is a ctrl array. -->
  <actuator>
    <position name="FL_shoulder" joint="FL_shoulder_joint" class="shoulder"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="thigh"/>
    <position name="FL_calf" joint="FL_calf_joint" class="calf"/>
    <position name="FR_shoulder" joint="FR_shoulder_joint" class="shoulder"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="thigh"/>
    <position name="FR_calf" joint="FR_calf_joint" class="calf"/>
    <position name="RL_shoulder" joint="RL_shoulder_joint" class="shoulder"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="thigh"/>
    <position name="RL_calf" joint="RL_calf_joint" class="calf"/>
    <position name="RR_shoulder" joint="RR_shoulder_joint" class="shoulder"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="thigh"/>
    <position name="RR_calf" joint="RR_calf_joint" class="calf"/>
  </actuator>

  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <!-- Ground truth for evaluation only (world frame); the real robot has no such sensor. -->
    <framelinvel name="base_linvel" objtype="site" objname="imu"/>
    <jointpos name="FL_shoulder_pos" joint="FL_shoulder_joint"/>
    <jointpos name="FL_thigh_pos" joint="FL_thigh_joint"/>
    <jointpos name="FL_calf_pos" joint="FL_calf_joint"/>
    <jointpos name="FR_shoulder_pos" joint="FR_shoulder_joint"/>
    <jointpos name="FR_thigh_pos" joint="FR_thigh_joint"/>
    <jointpos name="FR_calf_pos" joint="FR_calf_joint"/>
    <jointpos name="RL_shoulder_pos" joint="RL_shoulder_joint"/>
    <jointpos name="RL_thigh_pos" joint="RL_thigh_joint"/>
    <jointpos name="RL_calf_pos" joint="RL_calf_joint"/>
    <jointpos name="RR_shoulder_pos" joint="RR_shoulder_joint"/>
    <jointpos name="RR_thigh_pos" joint="RR_thigh_joint"/>
    <jointpos name="RR_calf_pos" joint="RR_calf_joint"/>
    <jointvel name="FL_shoulder_vel" joint="FL_shoulder_joint"/>
    <jointvel name="FL_thigh_vel" joint="FL_thigh_joint"/>
    <jointvel name="FL_calf_vel" joint="FL_calf_joint"/>
    <jointvel name="FR_shoulder_vel" joint="FR_shoulder_joint"/>
    <jointvel name="FR_thigh_vel" joint="FR_thigh_joint"/>
    <jointvel name="FR_calf_vel" joint="FR_calf_joint"/>
    <jointvel name="RL_shoulder_vel" joint="RL_shoulder_joint"/>
    <jointvel name="RL_thigh_vel" joint="RL_thigh_joint"/>
    <jointvel name="RL_calf_vel" joint="RL_calf_joint"/>
    <jointvel name="RR_shoulder_vel" joint="RR_shoulder_joint"/>
    <jointvel name="RR_thigh_vel" joint="RR_thigh_joint"/>
    <jointvel name="RR_calf_vel" joint="RR_calf_joint"/>
    <contact name="FL_contact" geom1="FL_foot_collision" data="found" num="1"/>
    <contact name="FR_contact" geom1="FR_foot_collision" data="found" num="1"/>
    <contact name="RL_contact" geom1="RL_foot_collision" data="found" num="1"/>
    <contact name="RR_contact" geom1="RR_foot_collision" data="found" num="1"/>
  </sensor>

  <keyframe>
    <!-- Standing: every foot 105 mm below its thigh joint (leg frame x = y = 0, z = 105 mm),
         base 105 mm + foot radius 6 mm above the floor so the feet just touch it. -->
    <key name="home"
      qpos="0 0 0.111 1 0 0 0
            0 -0.775193373310 1.369438406005
            0 -0.775193373310 1.369438406005
            0 -0.775193373310 1.369438406005
            0 -0.775193373310 1.369438406005"
      ctrl="0 -0.775193373310 1.369438406005
            0 -0.775193373310 1.369438406005
            0 -0.775193373310 1.369438406005
            0 -0.775193373310 1.369438406005"/>
  </keyframe>
</mujoco>
