<?xml version="1.0"?>
<!-- The controller's estimate (Table I): L1^ = 1.1 m, L2^ = 0.9 m, m1^ = 9.5 kg, m2^ = 7.5 kg.
     The paper's two-link arm (Table I): point masses at the distal end of each link, no link
     inertia. The arm moves in the vertical x-z plane, both joint axes are (0, -1, 0) and each
     link frame's x axis runs along the link, so that x = L1 cos q1 + L2 cos(q1+q2) and
     z = L1 sin q1 + L2 sin(q1+q2) (taskspace_fsmc/paper/notes.md). Gravity is -z with g = 9.8 (robot.json). -->
<robot name="two_link_estimated">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="2000" velocity="20"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="1.1 0 0" rpy="0 0 0"/>
      <mass value="9.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="2000" velocity="20"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.9 0 0" rpy="0 0 0"/>
      <mass value="7.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.9 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
