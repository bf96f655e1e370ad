<!--
  The table-top workspace shared by every xArm scene: floor, pedestal, table, lights,
  the fixed third-person camera, and render settings. Included by scene_*.xml after
  xarm7.xml.

  Rendering: shadows and multisampling make a software-rendered 84x84 frame about
  25-50x slower for little visible gain at that size (see bench/bench_xarm.py).
-->
<mujoco model="xarm7_workspace">
  <option timestep="0.002" integrator="implicitfast"/>

  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="640"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.25 0.25 0.25" specular="0.05 0.05 0.05"/>
    <map znear="0.01"/>
  </visual>

  <default>
    <!-- scene objects: contype 1 touches the arm (conaffinity 1) and each other. Contacts
         are as stiff as the TCP weld, so a blocked arm does not push through a wall. -->
    <default class="scene">
      <geom contype="1" conaffinity="3" condim="3" friction="1 0.005 0.0001" solref="0.005 1" solimp="0.99 0.999 0.001"/>
    </default>
    <default class="scene_visual">
      <geom contype="0" conaffinity="0" group="2"/>
    </default>
  </default>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.75 0.8 0.88" rgb2="0.35 0.4 0.48" width="64" height="64"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.42 0.44 0.46" rgb2="0.36 0.38 0.4" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="6 6"/>
    <material name="table" rgba="0.72 0.6 0.45 1" specular="0.1"/>
    <material name="table_leg" rgba="0.35 0.3 0.25 1"/>
    <material name="pedestal" rgba="0.3 0.32 0.35 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="1.6 0.3 2.6" dir="0 0 -1" directional="true" diffuse="0.45 0.45 0.45" castshadow="false"/>
    <light name="fill" pos="2.4 -0.6 1.8" dir="-0.6 0.5 -0.6" directional="true" diffuse="0.2 0.2 0.22" castshadow="false"/>
    <!-- Solid: a cube pushed off the table comes to rest here instead of falling forever. -->
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" class="scene"/>
    <geom name="pedestal" type="box" pos="1.07 0.3 0.36" size="0.1 0.12 0.36" material="pedestal" class="scene"/>
    <body name="table" pos="1.555 0.3 0.53625">
      <geom name="table_top" type="box" size="0.3 0.6 0.04375" material="table" class="scene"/>
      <geom type="box" pos="0.26 0.56 -0.27" size="0.025 0.025 0.23" material="table_leg" class="scene_visual"/>
      <geom type="box" pos="-0.26 0.56 -0.27" size="0.025 0.025 0.23" material="table_leg" class="scene_visual"/>
      <geom type="box" pos="0.26 -0.56 -0.27" size="0.025 0.025 0.23" material="table_leg" class="scene_visual"/>
      <geom type="box" pos="-0.26 -0.56 -0.27" size="0.025 0.025 0.23" material="table_leg" class="scene_visual"/>
    </body>
    <!-- on the far side of the table, looking back at the robot (fovy 50 as the original;
         0.15 m further back so the whole workspace, TCP heights up to 1 m included, is in view) -->
    <camera name="third_person" pos="2.25 0.3 1.45" xyaxes="0 1 0 -0.656 0 0.755" fovy="50"/>
  </worldbody>
</mujoco>
