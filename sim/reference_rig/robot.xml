<!--
  robodress reference rig: a fixed servo torso with two 6-DOF Dynamixel arms.
  Left hand: a one-servo garment clamp (pad 12 cm wide). Right hand: a paddle hand with a fingertip site.
  Conventions robodress reads (see README.md in this folder and the project README):
    - joint user="velocity_limit acceleration_limit"  [rad/s] [rad/s^2], from the servo (README)
    - <custom><text name="servo:JOINT" data="MODEL"/> names the Dynamixel model of each joint
    - geoms of class "collision" (capsules) are what the cloth touches
    - geoms of class "sphere" are the collision spheres of the IK and the planner (and robot-robot
      contact in simulation)
    - sites of class "effector" are end effectors; a site "<effector>_tip" gives its centre-to-tip axis
    - <custom><text name="gripper:JOINT" data="EFFECTOR"/> marks a gripper joint (not used by the IK)
    - <custom><numeric name="control_rate_hz"/> is the control rate
-->
<mujoco model="robodress_reference_rig">
  <compiler angle="radian" autolimits="true"/>
  <size nuser_jnt="2"/>

  <custom>
    <numeric name="control_rate_hz" data="50"/>
    <text name="servo:l_shoulder_pitch" data="XM540-W270"/>
    <text name="servo:l_shoulder_roll" data="XM540-W270"/>
    <text name="servo:l_shoulder_yaw" data="XM430-W350"/>
    <text name="servo:l_elbow" data="XM430-W350"/>
    <text name="servo:l_wrist_pitch" data="XM430-W350"/>
    <text name="servo:l_wrist_roll" data="XM430-W350"/>
    <text name="servo:l_clamp" data="XL430-W250"/>
    <text name="servo:r_shoulder_pitch" data="XM540-W270"/>
    <text name="servo:r_shoulder_roll" data="XM540-W270"/>
    <text name="servo:r_shoulder_yaw" data="XM430-W350"/>
    <text name="servo:r_elbow" data="XM430-W350"/>
    <text name="servo:r_wrist_pitch" data="XM430-W350"/>
    <text name="servo:r_wrist_roll" data="XM430-W350"/>
    <!-- A gripper joint and the effector it opens and closes. -->
    <text name="gripper:l_clamp" data="l_clamp"/>
  </custom>

  <default>
    <default class="rig">
      <joint type="hinge" damping="1.5" armature="0.03" frictionloss="0.05"/>
      <!-- Velocity limits are half the servo's no-load speed at 12 V (README). -->
      <default class="xm540">
        <joint user="1.57 6.0"/>
        <position kp="60" kv="3" forcerange="-10.6 10.6"/>
      </default>
      <default class="xm430">
        <joint user="2.41 10.0" armature="0.015"/>
        <position kp="25" kv="1" forcerange="-4.1 4.1"/>
      </default>
      <default class="xl430">
        <joint user="2.98 15.0" armature="0.005" damping="0.3"/>
        <position kp="5" kv="0.1" forcerange="-1.5 1.5"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" mass="0" material="servo_dark"/>
      </default>
      <!-- What the cloth touches: the cloth's flex has contype 4 conaffinity 0. -->
      <default class="collision">
        <geom contype="0" conaffinity="4" group="1" mass="0" friction="0.5 0.005 0.0001"
              rgba="0.4 0.6 0.8 0.3"/>
      </default>
      <!-- IK and planning spheres; in simulation they also keep the robot out of itself. -->
      <default class="sphere">
        <geom type="sphere" contype="2" conaffinity="2" group="3" mass="0" rgba="0.9 0.3 0.3 0.25"/>
      </default>
      <default class="effector">
        <site group="4" size="0.01" rgba="1 0.8 0 1"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="servo_dark" rgba="0.15 0.15 0.17 1"/>
    <material name="frame_grey" rgba="0.7 0.72 0.75 1"/>
    <material name="pad" rgba="0.85 0.45 0.2 1"/>
  </asset>

  <worldbody>
    <body name="torso" childclass="rig">
      <geom class="visual" type="cylinder" fromto="0 0 0 0 0 0.82" size="0.03" material="frame_grey"/>
      <geom class="visual" type="box" pos="0 0 1.03" size="0.08 0.12 0.17" material="frame_grey"/>
      <geom class="visual" type="sphere" pos="0 0 1.42" size="0.085" material="frame_grey"/>
      <geom class="collision" type="capsule" fromto="0 -0.05 0.92 0 -0.05 1.14" size="0.085"/>
      <geom class="collision" type="capsule" fromto="0 0.05 0.92 0 0.05 1.14" size="0.085"/>
      <geom class="collision" type="sphere" pos="0 0 1.42" size="0.09"/>
      <geom class="sphere" pos="0 -0.05 0.92" size="0.085"/>
      <geom class="sphere" pos="0 -0.05 1.03" size="0.085"/>
      <geom class="sphere" pos="0 -0.05 1.14" size="0.085"/>
      <geom class="sphere" pos="0 0.05 0.92" size="0.085"/>
      <geom class="sphere" pos="0 0.05 1.03" size="0.085"/>
      <geom class="sphere" pos="0 0.05 1.14" size="0.085"/>
      <geom class="sphere" pos="0 0 1.30" size="0.04"/>
      <geom class="sphere" pos="0 0 1.42" size="0.09"/>

      <!-- Left arm (+y). Shoulder pitch and roll sit in a link without spheres, so the
           torso and the upper arm are not adjacent bodies and their spheres are checked. -->
      <body name="l_shoulder" pos="0 0.18 1.25">
        <inertial pos="0 0 0" mass="0.17" diaginertia="0.0002 0.0002 0.0002"/>
        <joint name="l_shoulder_pitch" class="xm540" axis="0 -1 0" range="-0.8 2.8"/>
        <joint name="l_shoulder_roll" class="xm540" axis="1 0 0" range="-0.6 1.6"/>
        <geom class="visual" type="box" size="0.03 0.03 0.03"/>
        <body name="l_upper_arm">
          <inertial pos="0 0 -0.11" mass="0.35" diaginertia="0.0025 0.0025 0.0004"/>
          <joint name="l_shoulder_yaw" class="xm430" axis="0 0 1" range="-1.5 1.5"/>
          <geom class="visual" type="capsule" fromto="0 0 -0.02 0 0 -0.23" size="0.035"/>
          <geom class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.23" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.03" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.10" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.17" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.23" size="0.045"/>
          <body name="l_forearm" pos="0 0 -0.25">
            <inertial pos="0 0 -0.1" mass="0.25" diaginertia="0.0015 0.0015 0.0002"/>
            <joint name="l_elbow" class="xm430" axis="0 -1 0" range="0 2.4"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.2" size="0.03"/>
            <geom class="collision" type="capsule" fromto="0 0 -0.02 0 0 -0.20" size="0.04"/>
            <geom class="sphere" pos="0 0 -0.04" size="0.04"/>
            <geom class="sphere" pos="0 0 -0.10" size="0.04"/>
            <geom class="sphere" pos="0 0 -0.16" size="0.04"/>
            <body name="l_hand" pos="0 0 -0.22">
              <inertial pos="0 0 -0.05" mass="0.2" diaginertia="0.0004 0.0004 0.0002"/>
              <joint name="l_wrist_pitch" class="xm430" axis="0 -1 0" range="-1.6 1.6"/>
              <joint name="l_wrist_roll" class="xm430" axis="0 0 1" range="-2.6 2.6"/>
              <geom class="visual" type="box" pos="0 0 -0.03" size="0.025 0.02 0.03"/>
              <geom class="visual" type="box" pos="0 0 -0.075" size="0.012 0.06 0.015" material="pad"/>
              <geom class="collision" type="capsule" fromto="0 0 -0.01 0 0 -0.06" size="0.035"/>
              <geom class="collision" type="capsule" fromto="0 -0.05 -0.075 0 0.05 -0.075" size="0.018"/>
              <geom class="sphere" pos="0 0 -0.03" size="0.035"/>
              <geom class="sphere" pos="0 -0.04 -0.075" size="0.025"/>
              <geom class="sphere" pos="0 0.04 -0.075" size="0.025"/>
              <site name="l_clamp" class="effector" pos="0 0 -0.085"/>
              <site name="l_clamp_tip" class="effector" pos="0 0 -0.11"/>
              <body name="l_clamp_jaw" pos="0.015 0 -0.05">
                <inertial pos="0 0 -0.03" mass="0.05" diaginertia="0.00003 0.00003 0.00002"/>
                <joint name="l_clamp" class="xl430" axis="0 1 0" range="0 0.6"/>
                <geom class="visual" type="box" pos="0.005 0 -0.03" size="0.004 0.055 0.02" material="pad"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Right arm (-y): mirrored, roll axis flipped so positive roll abducts. -->
      <body name="r_shoulder" pos="0 -0.18 1.25">
        <inertial pos="0 0 0" mass="0.17" diaginertia="0.0002 0.0002 0.0002"/>
        <joint name="r_shoulder_pitch" class="xm540" axis="0 -1 0" range="-0.8 2.8"/>
        <joint name="r_shoulder_roll" class="xm540" axis="-1 0 0" range="-0.6 1.6"/>
        <geom class="visual" type="box" size="0.03 0.03 0.03"/>
        <body name="r_upper_arm">
          <inertial pos="0 0 -0.11" mass="0.35" diaginertia="0.0025 0.0025 0.0004"/>
          <joint name="r_shoulder_yaw" class="xm430" axis="0 0 -1" range="-1.5 1.5"/>
          <geom class="visual" type="capsule" fromto="0 0 -0.02 0 0 -0.23" size="0.035"/>
          <geom class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.23" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.03" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.10" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.17" size="0.045"/>
          <geom class="sphere" pos="0 0 -0.23" size="0.045"/>
          <body name="r_forearm" pos="0 0 -0.25">
            <inertial pos="0 0 -0.1" mass="0.25" diaginertia="0.0015 0.0015 0.0002"/>
            <joint name="r_elbow" class="xm430" axis="0 -1 0" range="0 2.4"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.2" size="0.03"/>
            <geom class="collision" type="capsule" fromto="0 0 -0.02 0 0 -0.20" size="0.04"/>
            <geom class="sphere" pos="0 0 -0.04" size="0.04"/>
            <geom class="sphere" pos="0 0 -0.10" size="0.04"/>
            <geom class="sphere" pos="0 0 -0.16" size="0.04"/>
            <body name="r_hand" pos="0 0 -0.22">
              <inertial pos="0 0 -0.05" mass="0.15" diaginertia="0.0003 0.0003 0.0001"/>
              <joint name="r_wrist_pitch" class="xm430" axis="0 -1 0" range="-1.6 1.6"/>
              <joint name="r_wrist_roll" class="xm430" axis="0 0 -1" range="-2.6 2.6"/>
              <geom class="visual" type="box" pos="0 0 -0.06" size="0.015 0.033 0.05"/>
              <geom class="collision" type="capsule" fromto="0 0 -0.02 0 0 -0.09" size="0.035"/>
              <geom class="sphere" pos="0 0 -0.025" size="0.035"/>
              <geom class="sphere" pos="0 0 -0.075" size="0.035"/>
              <site name="r_hand" class="effector" pos="0 0 -0.06"/>
              <site name="r_hand_tip" class="effector" pos="0 0 -0.125"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="l_shoulder_pitch" joint="l_shoulder_pitch" class="xm540" ctrlrange="-0.8 2.8"/>
    <position name="l_shoulder_roll" joint="l_shoulder_roll" class="xm540" ctrlrange="-0.6 1.6"/>
    <position name="l_shoulder_yaw" joint="l_shoulder_yaw" class="xm430" ctrlrange="-1.5 1.5"/>
    <position name="l_elbow" joint="l_elbow" class="xm430" ctrlrange="0 2.4"/>
    <position name="l_wrist_pitch" joint="l_wrist_pitch" class="xm430" ctrlrange="-1.6 1.6"/>
    <position name="l_wrist_roll" joint="l_wrist_roll" class="xm430" ctrlrange="-2.6 2.6"/>
    <position name="l_clamp" joint="l_clamp" class="xl430" ctrlrange="0 0.6"/>
    <position name="r_shoulder_pitch" joint="r_shoulder_pitch" class="xm540" ctrlrange="-0.8 2.8"/>
    <position name="r_shoulder_roll" joint="r_shoulder_roll" class="xm540" ctrlrange="-0.6 1.6"/>
    <position name="r_shoulder_yaw" joint="r_shoulder_yaw" class="xm430" ctrlrange="-1.5 1.5"/>
    <position name="r_elbow" joint="r_elbow" class="xm430" ctrlrange="0 2.4"/>
    <position name="r_wrist_pitch" joint="r_wrist_pitch" class="xm430" ctrlrange="-1.6 1.6"/>
    <position name="r_wrist_roll" joint="r_wrist_roll" class="xm430" ctrlrange="-2.6 2.6"/>
  </actuator>

  <keyframe>
    <key name="home"
         qpos="0.5 0.2 0 1.2 0 0 0  0.5 0.2 0 1.2 0 0"
         ctrl="0.5 0.2 0 1.2 0 0 0  0.5 0.2 0 1.2 0 0"/>
  </keyframe>
</mujoco>
