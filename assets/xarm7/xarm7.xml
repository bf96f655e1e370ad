<!--
  UFACTORY xArm 7 with its parallel gripper, built from MuJoCo primitives.

  Link offsets and joint limits follow the real kinematic chain (every arm joint
  rotates about its body's z axis). Geometry is capsules, cylinders and boxes sized
  to those offsets; no meshes. Visual geoms (class "visual") never collide;
  collision geoms (class "collision", hidden group 3) give contacts with the scene but
  not with each other, so the arm cannot lock itself.

  Control: like the Fetch-style original, the arm joints carry no motors. The mocap
  body "ee_target" is welded to link7 so that the TCP site follows it with the gripper
  pointing down; the links move under physics (gravity compensated, damped joints).
  The fingers are a real parallel jaw on two slide joints, held by one position
  actuator ("gripper": 0 closed, 0.0415 fully open per finger, 0.085 m opening).
-->
<mujoco model="xarm7">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="xarm7">
      <!-- Arm joint limits stiffer and harder than the TCP weld (solreflimit/solimplimit):
           with MuJoCo's softer defaults the weld dragged the elbow 80 degrees past its stop. -->
      <joint axis="0 0 1" armature="0.1" frictionloss="0" solreflimit="0.004 1" solimplimit="0.99 0.999 0.001"/>
      <site group="4" rgba="1 0 0 1" size="0.005"/>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" material="xarm_white"/>
        <default class="visual_dark">
          <geom material="xarm_grey"/>
        </default>
      </default>
      <!-- contype 2 / conaffinity 1: touches scene objects (contype 1), never itself -->
      <default class="collision">
        <geom type="capsule" contype="2" conaffinity="1" group="3" density="0" condim="3" friction="1 0.005 0.0001"/>
      </default>
      <default class="finger">
        <!-- MuJoCo's default limit softness: a closed jaw rests on its limit -->
        <joint type="slide" axis="0 1 0" range="0 0.0415" damping="5" armature="0.01" solreflimit="0.02 1"
               solimplimit="0.9 0.95 0.001"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="xarm_white" rgba="0.92 0.92 0.93 1" specular="0.3" shininess="0.4"/>
    <material name="xarm_grey" rgba="0.55 0.57 0.6 1" specular="0.3" shininess="0.4"/>
    <material name="xarm_black" rgba="0.15 0.15 0.17 1" specular="0.2"/>
  </asset>

  <worldbody>
    <body name="link0" pos="1.09 0.30 0.72" childclass="xarm7">
      <geom class="visual" type="cylinder" size="0.07 0.06" pos="0 0 0.06"/>
      <geom class="visual_dark" type="cylinder" size="0.072 0.006" pos="0 0 0.006"/>
      <geom class="collision" type="cylinder" size="0.07 0.06" pos="0 0 0.06"/>
      <body name="link1" gravcomp="1" pos="0 0 0.267">
        <inertial pos="0 0 -0.06" mass="0.9" diaginertia="0.006 0.006 0.003"/>
        <joint name="joint1" range="-6.283 6.283" damping="10"/>
        <geom class="visual" fromto="0 0 -0.15 0 0 -0.02" size="0.058"/>
        <geom class="visual_dark" type="cylinder" fromto="0 0.055 0 0 -0.055 0" size="0.06"/>
        <geom class="collision" fromto="0 0 -0.15 0 0 -0.02" size="0.058"/>
        <body name="link2" gravcomp="1" quat="0.7071068 -0.7071068 0 0">
          <inertial pos="0 -0.14 0.02" mass="0.9" diaginertia="0.008 0.002 0.008"/>
          <joint name="joint2" range="-2.059 2.0944" damping="10"/>
          <geom class="visual" fromto="0 -0.04 0 0 -0.25 0" size="0.052"/>
          <geom class="collision" fromto="0 -0.04 0 0 -0.25 0" size="0.052"/>
          <body name="link3" gravcomp="1" pos="0 -0.293 0" quat="0.7071068 0.7071068 0 0">
            <inertial pos="0.03 0.02 -0.02" mass="0.6" diaginertia="0.002 0.002 0.002"/>
            <joint name="joint3" range="-6.283 6.283" damping="5"/>
            <geom class="visual_dark" type="cylinder" fromto="0 0 -0.05 0 0 0.05" size="0.052"/>
            <geom class="visual" fromto="0 0 0 0.0525 0 0" size="0.05"/>
            <geom class="collision" fromto="0 0 -0.04 0.0525 0 0" size="0.05"/>
            <body name="link4" gravcomp="1" pos="0.0525 0 0" quat="0.7071068 0.7071068 0 0">
              <inertial pos="0.04 -0.16 0" mass="0.7" diaginertia="0.006 0.001 0.006"/>
              <joint name="joint4" range="-0.19198 3.927" damping="5"/>
              <geom class="visual_dark" type="cylinder" fromto="0 0 -0.05 0 0 0.05" size="0.05"/>
              <geom class="visual" fromto="0 0 0 0.0775 -0.3425 0" size="0.045"/>
              <geom class="collision" fromto="0 0 0 0.0775 -0.3425 0" size="0.045"/>
              <body name="link5" gravcomp="1" pos="0.0775 -0.3425 0" quat="0.7071068 0.7071068 0 0">
                <inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>
                <joint name="joint5" range="-6.283 6.283" damping="5"/>
                <geom class="visual_dark" type="cylinder" fromto="0 0 -0.045 0 0 0.02" size="0.045"/>
                <body name="link6" gravcomp="1" quat="0.7071068 0.7071068 0 0">
                  <inertial pos="0.04 0.04 0" mass="0.4" diaginertia="0.001 0.001 0.001"/>
                  <joint name="joint6" range="-1.69297 3.14159" damping="2"/>
                  <geom class="visual" type="cylinder" fromto="0 0 -0.045 0 0 0.045" size="0.045"/>
                  <geom class="visual" fromto="0 0 0 0.076 0.097 0" size="0.042"/>
                  <geom class="collision" fromto="0 0 0 0.076 0.097 0" size="0.045"/>
                  <body name="link7" gravcomp="1" pos="0.076 0.097 0" quat="0.7071068 -0.7071068 0 0">
                    <inertial pos="0 0 0.02" mass="0.2" diaginertia="0.0003 0.0003 0.0003"/>
                    <joint name="joint7" range="-6.283 6.283" damping="2"/>
                    <geom class="visual_dark" type="cylinder" fromto="0 0 -0.04 0 0 0.01" size="0.042"/>
                    <!-- gripper: flange, palm housing, two fingers -->
                    <body name="gripper" gravcomp="1">
                      <inertial pos="0 0 0.06" mass="0.5" diaginertia="0.0006 0.0006 0.0004"/>
                      <geom name="gripper_flange" class="visual" type="cylinder" fromto="0 0 0.01 0 0 0.03" size="0.038"/>
                      <geom name="gripper_palm" class="visual_dark" type="box" pos="0 0 0.065" size="0.03 0.058 0.035"/>
                      <geom class="collision" type="box" pos="0 0 0.065" size="0.03 0.058 0.035"/>
                      <camera name="first_person" pos="0.07 0 0.02" xyaxes="0 1 0 1 0 0" fovy="60"/>
                      <site name="tcp" pos="0 0 0.16"/>
                      <body name="left_finger" gravcomp="1" pos="0 0.001 0">
                        <joint name="left_finger" class="finger"/>
                        <geom name="left_finger" class="visual_dark" type="box" material="xarm_black" pos="0 0.008 0.13" size="0.012 0.008 0.035"/>
                        <geom class="collision" type="box" pos="0 0.008 0.13" size="0.012 0.008 0.035"/>
                        <inertial pos="0 0.008 0.13" mass="0.05" diaginertia="2e-5 2e-5 1e-5"/>
                      </body>
                      <body name="right_finger" gravcomp="1" pos="0 -0.001 0">
                        <joint name="right_finger" class="finger" axis="0 -1 0"/>
                        <geom name="right_finger" class="visual_dark" type="box" material="xarm_black" pos="0 -0.008 0.13" size="0.012 0.008 0.035"/>
                        <geom class="collision" type="box" pos="0 -0.008 0.13" size="0.012 0.008 0.035"/>
                        <inertial pos="0 -0.008 0.13" mass="0.05" diaginertia="2e-5 2e-5 1e-5"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- Cartesian command for the TCP (see the header comment) -->
    <body name="ee_target" mocap="true" pos="1.256 0.3 0.61"/>
  </worldbody>

  <equality>
    <!-- link7 sits 0.16 m above the TCP, its z axis pointing down (quat: 180 deg about x).
         Stiff and hard (solref/solimp): the TCP lags a moving command by about 5 mm and
         settles on it within a mm; MuJoCo's default softness lagged 2 cm. -->
    <weld name="ee_weld" body1="ee_target" body2="link7" relpose="0 0 0.16 0 1 0 0" solref="0.01 1" solimp="0.99 0.999 0.001"/>
    <joint name="finger_mirror" joint1="right_finger" joint2="left_finger" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <position name="gripper" joint="left_finger" kp="200" ctrlrange="0 0.0415"/>
  </actuator>

  <contact>
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <keyframe>
    <!-- TCP at (1.256, 0.3, 0.61), gripper pointing down and closed -->
    <key name="home" qpos="0 0.6128 0 0.0371 0 -0.5758 0 0 0" mpos="1.256 0.3 0.61" ctrl="0"/>
  </keyframe>
</mujoco>
