<!-- PegInBox: lower the peg held by the gripper into the open box. Graph nodes: peg, box,
     each in the third-person and the side camera's image. -->
<mujoco model="xarm7_peg_in_box">
  <include file="xarm7.xml"/>
  <include file="workspace.xml"/>

  <asset>
    <material name="peg" rgba="0.95 0.5 0.1 1" specular="0.2"/>
    <material name="box" rgba="0.25 0.5 0.35 1" specular="0.1"/>
  </asset>

  <worldbody>
    <!-- second view of the graph, from above the robot's right, looking down across the table
         (+y, 56 degrees down: steep enough to see the peg inside the box over its wall):
         the third-person camera cannot tell a peg in the box from one higher up and
         nearer to it on the same ray; here that is a move up and sideways. -->
    <camera name="side" pos="1.5 -0.25 1.45" xyaxes="1 0 0 0 0.8336 0.5524" fovy="50"/>
    <!-- open box, 0.26 x 0.30 x 0.16 m outside, 1 cm walls; its origin is the centre of
         its inside floor (the goal). Placed by the env at reset (mocap: static). -->
    <body name="box" mocap="true" pos="1.605 0.3 0.59">
      <geom name="box_floor" type="box" pos="0 0 -0.005" size="0.13 0.15 0.005" material="box" class="scene"/>
      <geom name="box_wall_near" type="box" pos="-0.125 0 0.075" size="0.005 0.15 0.075" material="box" class="scene"/>
      <geom name="box_wall_far" type="box" pos="0.125 0 0.075" size="0.005 0.15 0.075" material="box" class="scene"/>
      <geom name="box_wall_left" type="box" pos="0 -0.145 0.075" size="0.12 0.005 0.075" material="box" class="scene"/>
      <geom name="box_wall_right" type="box" pos="0 0.145 0.075" size="0.12 0.005 0.075" material="box" class="scene"/>
    </body>
    <!-- the peg is held by the gripper: a weld (below) keeps it between the fingers -->
    <body name="peg" pos="1.256 0.3 0.84">
      <freejoint name="peg"/>
      <geom name="peg" type="cylinder" size="0.03 0.035" mass="0.05" material="peg" class="scene"/>
    </body>
  </worldbody>

  <equality>
    <!-- peg centre 0.17 m along the gripper axis: its top 3 cm between the fingertips -->
    <weld name="peg_in_hand" body1="gripper" body2="peg" relpose="0 0 0.17 1 0 0 0" solref="0.01 1"/>
  </equality>

  <contact>
    <exclude body1="peg" body2="left_finger"/>
    <exclude body1="peg" body2="right_finger"/>
    <exclude body1="peg" body2="gripper"/>
  </contact>
</mujoco>
