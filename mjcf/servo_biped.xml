<!-- The servo biped: a 20-DoF humanoid of the ROBOTIS OP3 class (one XM430-W350 per joint), the
     MuJoCo twin of hardware/robots/servo_biped.toml. Z-up, x forward, y left.

     Joints: named and ordered exactly as in servo_biped.toml (head_pan, head_tilt, left arm, right
     arm, left leg, right leg); joint ranges are the TOML's min / max [rad]. Sign conventions (the
     TOML's joint space, so that its bent-knee stance hip pitch -+0.597, knee +-1.131, ankle pitch
     +-0.534 for left / right puts both soles flat under the hips):
       * pitch joints are mirrored: left hip pitch, knee and shoulder pitch turn about +y (positive =
         limb backward / knee flexion), left ankle pitch and elbow about -y (positive = toes up /
         elbow flexion); the right side's axes are the left's negated (right knee flexion negative).
       * roll joints turn about +x on both sides (positive = limb towards +y: left abduction, right
         adduction); hip yaw and head pan about +z; head tilt about +y (positive = nod down).
     Link lengths (OP3-like, m): hip yaw axes at y +-0.035, 0.0285 below the torso origin; hip roll /
     pitch (intersecting) 0.0385 below that; thigh 0.110; shank 0.110; ankle pitch / roll
     (intersecting) to sole 0.0305; foot 0.120 x 0.070. Shoulders at y +-0.082, z 0.110; upper arm
     0.110; forearm 0.130. Straight legs put the torso origin 0.3175 m above the sole; the
     bent-knee stance (keyframe "stand") 0.283 m (fall test in controllers/biped.py: below 0.21 m).
     Masses (kg; XM430-W350 = 0.082 kg each, 20 of them): torso 0.90 (frame, battery, computer),
     neck 0.08, head 0.15, per arm 0.08 + 0.17 + 0.06, per leg: hip yaw link 0.03, hip roll/pitch
     block 0.17, thigh 0.12, shank 0.07, ankle block 0.17, foot 0.08. Total 3.03 kg.
     Servos: one <position> actuator per joint, named like its joint, in the TOML's order; kp,
     torque limit and the joint damping / armature / frictionloss come from mjcf/servo_gains.py
     (P gain 800 -> kp 18.876 N m/rad, +-4.1 N m stall torque at 12 V; see its docstring).
     Sensors: foot touch (sole sites), torso IMU (gyro, accelerometer, framequat).
     Collisions: geoms collide with the floor only (contype 1, conaffinity 0; floor conaffinity 1). -->
<mujoco model="synergait_servo_biped">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual><global offwidth="640" offheight="480"/></visual>

  <default>
    <joint type="hinge" damping="1.084" armature="0.045" frictionloss="0.03" limited="true"/>
    <geom contype="1" conaffinity="0" condim="3" friction="1 0.05 0.01" rgba="0.3 0.3 0.32 1"/>
    <site rgba="0.2 0.8 0.2 0.3" group="4"/>
    <default class="servo">
      <geom type="box" size="0.014 0.017 0.0235" rgba="0.15 0.15 0.15 1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="4 4" texuniform="true"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1" friction="1 0.05 0.01"/>

    <body name="torso" pos="0 0 0.284">
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0.03" size="0.008"/>
      <geom name="torso" type="box" size="0.045 0.07 0.065" pos="-0.01 0 0.065" mass="0.9" rgba="0.85 0.85 0.88 1"/>

      <body name="neck" pos="0 0 0.135">
        <joint name="head_pan" axis="0 0 1" range="-1.8 1.8"/>
        <geom name="neck" class="servo" pos="0 0 0.012" mass="0.08"/>
        <body name="head" pos="0 0 0.03">
          <joint name="head_tilt" axis="0 1 0" range="-1.0 0.8"/>
          <geom name="head" type="box" size="0.045 0.06 0.045" pos="0.01 0 0.04" mass="0.15" rgba="0.85 0.85 0.88 1"/>
        </body>
      </body>

      <body name="l_shoulder_link" pos="0 0.082 0.11">
        <joint name="l_shoulder_pitch" axis="0 1 0" range="-2.6 2.6"/>
        <geom name="l_shoulder_link" class="servo" pos="0 0.015 0" mass="0.08"/>
        <body name="l_upper_arm" pos="0 0.03 0">
          <joint name="l_shoulder_roll" axis="1 0 0" range="-0.3 1.6"/>
          <geom name="l_upper_arm" type="capsule" size="0.018" fromto="0 0 0 0 0 -0.11" mass="0.17"/>
          <body name="l_forearm" pos="0 0 -0.11">
            <joint name="l_elbow" axis="0 -1 0" range="-1.8 1.8"/>
            <geom name="l_forearm" type="capsule" size="0.015" fromto="0 0 0 0 0 -0.13" mass="0.06"/>
          </body>
        </body>
      </body>

      <body name="r_shoulder_link" pos="0 -0.082 0.11">
        <joint name="r_shoulder_pitch" axis="0 -1 0" range="-2.6 2.6"/>
        <geom name="r_shoulder_link" class="servo" pos="0 -0.015 0" mass="0.08"/>
        <body name="r_upper_arm" pos="0 -0.03 0">
          <joint name="r_shoulder_roll" axis="1 0 0" range="-1.6 0.3"/>
          <geom name="r_upper_arm" type="capsule" size="0.018" fromto="0 0 0 0 0 -0.11" mass="0.17"/>
          <body name="r_forearm" pos="0 0 -0.11">
            <joint name="r_elbow" axis="0 1 0" range="-1.8 1.8"/>
            <geom name="r_forearm" type="capsule" size="0.015" fromto="0 0 0 0 0 -0.13" mass="0.06"/>
          </body>
        </body>
      </body>

      <body name="l_hip_yaw_link" pos="0 0.035 -0.0285">
        <joint name="l_hip_yaw" axis="0 0 1" range="-0.8 0.8"/>
        <geom name="l_hip_yaw_link" type="box" size="0.02 0.02 0.008" pos="0 0 -0.01" mass="0.03"/>
        <body name="l_hip_roll_link" pos="0 0 -0.0385">
          <joint name="l_hip_roll" axis="1 0 0" range="-0.5 0.6"/>
          <geom name="l_hip_roll_link" class="servo" size="0.024 0.017 0.024" mass="0.17"/>
          <body name="l_thigh" pos="0 0 0">
            <joint name="l_hip_pitch" axis="0 1 0" range="-1.6 0.8"/>
            <geom name="l_thigh" type="capsule" size="0.02" fromto="0 0 -0.015 0 0 -0.095" mass="0.12"/>
            <body name="l_shin" pos="0 0 -0.11">
              <joint name="l_knee" axis="0 1 0" range="-0.05 2.3"/>
              <geom name="l_shin" type="capsule" size="0.018" fromto="0 0 -0.015 0 0 -0.095" mass="0.07"/>
              <body name="l_ankle_link" pos="0 0 -0.11">
                <joint name="l_ankle_pitch" axis="0 -1 0" range="-0.9 1.3"/>
                <geom name="l_ankle_link" class="servo" size="0.024 0.017 0.018" pos="0 0 0.004" mass="0.17"/>
                <body name="l_foot" pos="0 0 0">
                  <joint name="l_ankle_roll" axis="1 0 0" range="-0.6 0.6"/>
                  <geom name="l_foot" type="box" size="0.06 0.035 0.006" pos="0.005 0.005 -0.0245" mass="0.08" rgba="0.85 0.85 0.88 1"/>
                  <site name="l_sole" type="box" size="0.061 0.036 0.008" pos="0.005 0.005 -0.0245"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <body name="r_hip_yaw_link" pos="0 -0.035 -0.0285">
        <joint name="r_hip_yaw" axis="0 0 1" range="-0.8 0.8"/>
        <geom name="r_hip_yaw_link" type="box" size="0.02 0.02 0.008" pos="0 0 -0.01" mass="0.03"/>
        <body name="r_hip_roll_link" pos="0 0 -0.0385">
          <joint name="r_hip_roll" axis="1 0 0" range="-0.6 0.5"/>
          <geom name="r_hip_roll_link" class="servo" size="0.024 0.017 0.024" mass="0.17"/>
          <body name="r_thigh" pos="0 0 0">
            <joint name="r_hip_pitch" axis="0 -1 0" range="-0.8 1.6"/>
            <geom name="r_thigh" type="capsule" size="0.02" fromto="0 0 -0.015 0 0 -0.095" mass="0.12"/>
            <body name="r_shin" pos="0 0 -0.11">
              <joint name="r_knee" axis="0 -1 0" range="-2.3 0.05"/>
              <geom name="r_shin" type="capsule" size="0.018" fromto="0 0 -0.015 0 0 -0.095" mass="0.07"/>
              <body name="r_ankle_link" pos="0 0 -0.11">
                <joint name="r_ankle_pitch" axis="0 1 0" range="-1.3 0.9"/>
                <geom name="r_ankle_link" class="servo" size="0.024 0.017 0.018" pos="0 0 0.004" mass="0.17"/>
                <body name="r_foot" pos="0 0 0">
                  <joint name="r_ankle_roll" axis="1 0 0" range="-0.6 0.6"/>
                  <geom name="r_foot" type="box" size="0.06 0.035 0.006" pos="0.005 -0.005 -0.0245" mass="0.08" rgba="0.85 0.85 0.88 1"/>
                  <site name="r_sole" type="box" size="0.061 0.036 0.008" pos="0.005 -0.005 -0.0245"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="head_pan" joint="head_pan" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="head_tilt" joint="head_tilt" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_shoulder_pitch" joint="l_shoulder_pitch" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_shoulder_roll" joint="l_shoulder_roll" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_elbow" joint="l_elbow" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_shoulder_pitch" joint="r_shoulder_pitch" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_shoulder_roll" joint="r_shoulder_roll" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_elbow" joint="r_elbow" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_hip_yaw" joint="l_hip_yaw" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_hip_roll" joint="l_hip_roll" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_hip_pitch" joint="l_hip_pitch" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_knee" joint="l_knee" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_ankle_pitch" joint="l_ankle_pitch" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="l_ankle_roll" joint="l_ankle_roll" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_hip_yaw" joint="r_hip_yaw" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_hip_roll" joint="r_hip_roll" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_hip_pitch" joint="r_hip_pitch" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_knee" joint="r_knee" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_ankle_pitch" joint="r_ankle_pitch" kp="18.876" forcerange="-4.1 4.1"/>
    <position name="r_ankle_roll" joint="r_ankle_roll" kp="18.876" forcerange="-4.1 4.1"/>
  </actuator>

  <!-- The bent-knee stance (menagerie OP3: hip pitch -+0.597, knee +-1.131, ankle pitch +-0.534;
       arms: shoulder roll +-0.2, elbow +-0.4), soles on the floor; ctrl holds it. -->
  <keyframe>
    <key name="stand" qpos="0 0 0.2832 1 0 0 0 0 0 0 0.2 0.4 0 -0.2 -0.4 0 0 -0.597 1.131 0.534 0 0 0 0.597 -1.131 -0.534 0" ctrl="0 0 0 0.2 0.4 0 -0.2 -0.4 0 0 -0.597 1.131 0.534 0 0 0 0.597 -1.131 -0.534 0"/>
  </keyframe>

  <sensor>
    <touch name="l_foot_touch" site="l_sole"/>
    <touch name="r_foot_touch" site="r_sole"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
