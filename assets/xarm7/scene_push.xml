<!-- Push: push the cube onto the red goal disc. Graph nodes: gripper, cube, goal. -->
<mujoco model="xarm7_push">
  <include file="xarm7.xml"/>
  <include file="workspace.xml"/>

  <asset>
    <material name="goal" rgba="0.85 0.1 0.1 1" specular="0.1"/>
    <material name="cube" rgba="0.15 0.35 0.85 1" specular="0.2"/>
  </asset>

  <worldbody>
    <body name="goal" mocap="true" pos="1.605 0.3 0.58">
      <geom name="goal" type="cylinder" size="0.0475 0.001" pos="0 0 0.001" material="goal" class="scene_visual"/>
    </body>
    <!-- 7 cm cube, 0.2 kg. Its contact parameters take priority over the table's and the
         fingers': friction 0.5 (with 1, a push above 3.5 cm, the fingertips' height, tips
         the cube over) and softer, overdamped contacts (the scene's stiff ones bounced a
         struck cube off at up to twice the gripper's speed). A cube pushed at full speed
         slides up to ~20 cm when let go. -->
    <body name="cube" pos="1.355 0.3 0.615">
      <freejoint name="cube"/>
      <geom name="cube" type="box" size="0.035 0.035 0.035" mass="0.2" priority="1" friction="0.5 0.005 0.0001" solref="0.01 3" material="cube" class="scene"/>
    </body>
  </worldbody>
</mujoco>
