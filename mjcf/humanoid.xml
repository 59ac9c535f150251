<!-- The shipped clips' skeleton (DeepMimic humanoid, 45 kg; see synergait/data/mocap/PROVENANCE.md)
     as a MuJoCo model. Z-up, x forward, y left. Each spherical joint of the clips is three hinges
     in the body, in the order y, x, z (pitch, roll, yaw), named <joint>_y, <joint>_x, <joint>_z
     (synergait.learning.mocap.HINGES); knees and elbows are one hinge with axis (0, -1, 0).
     Actuators: one position servo per hinge (named like the hinge, in HINGES order), then one
     torque motor per hinge (named <hinge>_motor, same order). Gains and force limits are set from
     the table in mjcf/gains.py when the model is loaded through synergait.mjcf.scene; the values
     written here are that table's values too (tests/test_mjcf_humanoid.py checks both). -->
<mujoco model="synergait_humanoid">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <size nconmax="-1"/>
  <visual><global offwidth="640" offheight="480"/></visual>

  <default>
    <joint type="hinge" damping="1" armature="0.02" limited="true"/>
    <geom contype="1" conaffinity="0" condim="3" friction="1 0.05 0.01" rgba="0.75 0.6 0.45 1"/>
    <site rgba="0.2 0.8 0.2 0.3" group="4"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1" friction="1 0.05 0.01"/>

    <body name="pelvis" pos="0 0 0.88">
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <geom name="pelvis" type="sphere" size="0.09" pos="0 0 0.07" mass="6"/>

      <body name="chest" pos="0 0 0.236">
        <joint name="chest_y" axis="0 1 0" range="-1.2 1.2"/>
        <joint name="chest_x" axis="1 0 0" range="-1.2 1.2"/>
        <joint name="chest_z" axis="0 0 1" range="-1.2 1.2"/>
        <geom name="chest" type="sphere" size="0.11" pos="0 0 0.12" mass="14"/>

        <body name="head" pos="0 0 0.224">
          <joint name="neck_y" axis="0 1 0" range="-1.5 1.5"/>
          <joint name="neck_x" axis="1 0 0" range="-1.5 1.5"/>
          <joint name="neck_z" axis="0 0 1" range="-1.6 1.6"/>
          <geom name="head" type="sphere" size="0.10" pos="0 0 0.175" mass="2"/>
        </body>

        <body name="right_upper_arm" pos="-0.024 -0.183 0.244">
          <joint name="right_shoulder_y" axis="0 1 0" range="-3.14 3.14"/>
          <joint name="right_shoulder_x" axis="1 0 0" range="-3.14 1.0"/>
          <joint name="right_shoulder_z" axis="0 0 1" range="-3.14 3.14"/>
          <geom name="right_upper_arm" type="capsule" size="0.045 0.09" pos="0 0 -0.14" mass="1.5"/>
          <body name="right_forearm" pos="0 0 -0.274">
            <joint name="right_elbow" axis="0 -1 0" range="-0.1 2.8"/>
            <geom name="right_forearm" type="capsule" size="0.04 0.0675" pos="0 0 -0.12" mass="1"/>
            <geom name="right_hand" type="sphere" size="0.04" pos="0 0 -0.259" mass="0.5"/>
          </body>
        </body>

        <body name="left_upper_arm" pos="-0.024 0.183 0.244">
          <joint name="left_shoulder_y" axis="0 1 0" range="-3.14 3.14"/>
          <joint name="left_shoulder_x" axis="1 0 0" range="-1.0 3.14"/>
          <joint name="left_shoulder_z" axis="0 0 1" range="-3.14 3.14"/>
          <geom name="left_upper_arm" type="capsule" size="0.045 0.09" pos="0 0 -0.14" mass="1.5"/>
          <body name="left_forearm" pos="0 0 -0.274">
            <joint name="left_elbow" axis="0 -1 0" range="-0.1 2.8"/>
            <geom name="left_forearm" type="capsule" size="0.04 0.0675" pos="0 0 -0.12" mass="1"/>
            <geom name="left_hand" type="sphere" size="0.04" pos="0 0 -0.259" mass="0.5"/>
          </body>
        </body>
      </body>

      <body name="right_thigh" pos="0 -0.085 0">
        <joint name="right_hip_y" axis="0 1 0" range="-2.5 1.0"/>
        <joint name="right_hip_x" axis="1 0 0" range="-1.2 1.2"/>
        <joint name="right_hip_z" axis="0 0 1" range="-1.2 1.2"/>
        <geom name="right_thigh" type="capsule" size="0.055 0.15" pos="0 0 -0.21" mass="4.5"/>
        <body name="right_shin" pos="0 0 -0.421">
          <joint name="right_knee" axis="0 -1 0" range="-2.7 0.1"/>
          <geom name="right_shin" type="capsule" size="0.05 0.155" pos="0 0 -0.20" mass="3"/>
          <body name="right_foot" pos="0 0 -0.410">
            <joint name="right_ankle_y" axis="0 1 0" range="-1.2 1.2"/>
            <joint name="right_ankle_x" axis="1 0 0" range="-0.8 0.8"/>
            <joint name="right_ankle_z" axis="0 0 1" range="-0.8 0.8"/>
            <geom name="right_foot" type="box" size="0.0885 0.045 0.0275" pos="0.045 0 -0.0225" mass="1"/>
            <site name="right_foot_touch" type="box" size="0.09 0.047 0.03" pos="0.045 0 -0.0225"/>
            <site name="right_ankle" pos="0 0 0" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="left_thigh" pos="0 0.085 0">
        <joint name="left_hip_y" axis="0 1 0" range="-2.5 1.0"/>
        <joint name="left_hip_x" axis="1 0 0" range="-1.2 1.2"/>
        <joint name="left_hip_z" axis="0 0 1" range="-1.2 1.2"/>
        <geom name="left_thigh" type="capsule" size="0.055 0.15" pos="0 0 -0.21" mass="4.5"/>
        <body name="left_shin" pos="0 0 -0.421">
          <joint name="left_knee" axis="0 -1 0" range="-2.7 0.1"/>
          <geom name="left_shin" type="capsule" size="0.05 0.155" pos="0 0 -0.20" mass="3"/>
          <body name="left_foot" pos="0 0 -0.410">
            <joint name="left_ankle_y" axis="0 1 0" range="-1.2 1.2"/>
            <joint name="left_ankle_x" axis="1 0 0" range="-0.8 0.8"/>
            <joint name="left_ankle_z" axis="0 0 1" range="-0.8 0.8"/>
            <geom name="left_foot" type="box" size="0.0885 0.045 0.0275" pos="0.045 0 -0.0225" mass="1"/>
            <site name="left_foot_touch" type="box" size="0.09 0.047 0.03" pos="0.045 0 -0.0225"/>
            <site name="left_ankle" pos="0 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="chest_y" joint="chest_y" kp="1000" kv="100" forcerange="-400 400"/>
    <position name="chest_x" joint="chest_x" kp="1000" kv="100" forcerange="-400 400"/>
    <position name="chest_z" joint="chest_z" kp="1000" kv="100" forcerange="-400 400"/>
    <position name="neck_y" joint="neck_y" kp="100" kv="10" forcerange="-50 50"/>
    <position name="neck_x" joint="neck_x" kp="100" kv="10" forcerange="-50 50"/>
    <position name="neck_z" joint="neck_z" kp="100" kv="10" forcerange="-50 50"/>
    <position name="right_hip_y" joint="right_hip_y" kp="500" kv="50" forcerange="-400 400"/>
    <position name="right_hip_x" joint="right_hip_x" kp="500" kv="50" forcerange="-400 400"/>
    <position name="right_hip_z" joint="right_hip_z" kp="500" kv="50" forcerange="-400 400"/>
    <position name="right_knee" joint="right_knee" kp="500" kv="50" forcerange="-400 400"/>
    <position name="right_ankle_y" joint="right_ankle_y" kp="400" kv="40" forcerange="-200 200"/>
    <position name="right_ankle_x" joint="right_ankle_x" kp="400" kv="40" forcerange="-200 200"/>
    <position name="right_ankle_z" joint="right_ankle_z" kp="400" kv="40" forcerange="-200 200"/>
    <position name="right_shoulder_y" joint="right_shoulder_y" kp="400" kv="40" forcerange="-100 100"/>
    <position name="right_shoulder_x" joint="right_shoulder_x" kp="400" kv="40" forcerange="-100 100"/>
    <position name="right_shoulder_z" joint="right_shoulder_z" kp="400" kv="40" forcerange="-100 100"/>
    <position name="right_elbow" joint="right_elbow" kp="300" kv="30" forcerange="-60 60"/>
    <position name="left_hip_y" joint="left_hip_y" kp="500" kv="50" forcerange="-400 400"/>
    <position name="left_hip_x" joint="left_hip_x" kp="500" kv="50" forcerange="-400 400"/>
    <position name="left_hip_z" joint="left_hip_z" kp="500" kv="50" forcerange="-400 400"/>
    <position name="left_knee" joint="left_knee" kp="500" kv="50" forcerange="-400 400"/>
    <position name="left_ankle_y" joint="left_ankle_y" kp="400" kv="40" forcerange="-200 200"/>
    <position name="left_ankle_x" joint="left_ankle_x" kp="400" kv="40" forcerange="-200 200"/>
    <position name="left_ankle_z" joint="left_ankle_z" kp="400" kv="40" forcerange="-200 200"/>
    <position name="left_shoulder_y" joint="left_shoulder_y" kp="400" kv="40" forcerange="-100 100"/>
    <position name="left_shoulder_x" joint="left_shoulder_x" kp="400" kv="40" forcerange="-100 100"/>
    <position name="left_shoulder_z" joint="left_shoulder_z" kp="400" kv="40" forcerange="-100 100"/>
    <position name="left_elbow" joint="left_elbow" kp="300" kv="30" forcerange="-60 60"/>
    <motor name="chest_y_motor" joint="chest_y" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="chest_x_motor" joint="chest_x" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="chest_z_motor" joint="chest_z" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="neck_y_motor" joint="neck_y" gear="1" ctrlrange="-50 50" forcerange="-50 50"/>
    <motor name="neck_x_motor" joint="neck_x" gear="1" ctrlrange="-50 50" forcerange="-50 50"/>
    <motor name="neck_z_motor" joint="neck_z" gear="1" ctrlrange="-50 50" forcerange="-50 50"/>
    <motor name="right_hip_y_motor" joint="right_hip_y" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="right_hip_x_motor" joint="right_hip_x" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="right_hip_z_motor" joint="right_hip_z" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="right_knee_motor" joint="right_knee" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="right_ankle_y_motor" joint="right_ankle_y" gear="1" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="right_ankle_x_motor" joint="right_ankle_x" gear="1" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="right_ankle_z_motor" joint="right_ankle_z" gear="1" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="right_shoulder_y_motor" joint="right_shoulder_y" gear="1" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="right_shoulder_x_motor" joint="right_shoulder_x" gear="1" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="right_shoulder_z_motor" joint="right_shoulder_z" gear="1" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="right_elbow_motor" joint="right_elbow" gear="1" ctrlrange="-60 60" forcerange="-60 60"/>
    <motor name="left_hip_y_motor" joint="left_hip_y" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="left_hip_x_motor" joint="left_hip_x" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="left_hip_z_motor" joint="left_hip_z" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="left_knee_motor" joint="left_knee" gear="1" ctrlrange="-400 400" forcerange="-400 400"/>
    <motor name="left_ankle_y_motor" joint="left_ankle_y" gear="1" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="left_ankle_x_motor" joint="left_ankle_x" gear="1" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="left_ankle_z_motor" joint="left_ankle_z" gear="1" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="left_shoulder_y_motor" joint="left_shoulder_y" gear="1" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="left_shoulder_x_motor" joint="left_shoulder_x" gear="1" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="left_shoulder_z_motor" joint="left_shoulder_z" gear="1" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="left_elbow_motor" joint="left_elbow" gear="1" ctrlrange="-60 60" forcerange="-60 60"/>
  </actuator>

  <sensor>
    <touch name="right_foot_touch" site="right_foot_touch"/>
    <touch name="left_foot_touch" site="left_foot_touch"/>
    <force name="right_foot_force" site="right_ankle"/>
    <force name="left_foot_force" site="left_ankle"/>
    <gyro name="pelvis_gyro" site="imu"/>
    <accelerometer name="pelvis_accel" site="imu"/>
    <framequat name="pelvis_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
