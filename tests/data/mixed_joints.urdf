<?xml version="1.0"?>
<!--
  A test arm with every joint type ism_robot takes: continuous, prismatic and revolute joints,
  aligned with their frames and not. Not a real robot: round numbers of the right order for a
  5 kg-payload-class arm on a vertical lift.

    turret     continuous  about z              (the base turns without end stops)
    lift       prismatic   along z, +-0.5 m     (carries the arm against gravity)
    shoulder   revolute    about y, +-2.6 rad
    telescope  prismatic   along x, +-0.45 m    (about the middle of its stroke)
    wrist      continuous  about (0.6, 0, 0.8)  (a tilted axis: an unaligned continuous joint)

  Friction (<dynamics>): viscous (damping: N m s/rad, or N s/m for a prismatic joint) and
  Coulomb (friction: N m, or N), joint side. Effort limits: link-side peak torque or force.
  Gear ratios and rotor inertia are in mixed_joints.toml.
-->
<robot name="mixed_joints">
  <link name="world"/>
  <joint name="base_mount" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="base_link"/>

  <joint name="turret" type="continuous">
    <parent link="base_link"/>
    <child link="turret_link"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="300" velocity="3"/>
    <dynamics damping="20" friction="5"/>
  </joint>
  <link name="turret_link">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="8"/>
      <inertia ixx="0.15" ixy="0" ixz="0" iyy="0.15" iyz="0" izz="0.08"/>
    </inertial>
  </link>

  <joint name="lift" type="prismatic">
    <parent link="turret_link"/>
    <child link="carriage"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5" upper="0.5" effort="800" velocity="0.5"/>
    <dynamics damping="200" friction="30"/>
  </joint>
  <link name="carriage">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.03"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="carriage"/>
    <child link="upper_arm"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="200" velocity="2"/>
    <dynamics damping="10" friction="3"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.06"/>
    </inertial>
  </link>

  <joint name="telescope" type="prismatic">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.45" upper="0.45" effort="300" velocity="0.5"/>
    <dynamics damping="80" friction="10"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
  </link>

  <joint name="wrist" type="continuous">
    <parent link="forearm"/>
    <child link="hand"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0.6 0 0.8"/>
    <limit effort="30" velocity="4"/>
    <dynamics damping="1" friction="0.5"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.002"/>
    </inertial>
  </link>

  <joint name="tool_mount" type="fixed">
    <parent link="hand"/>
    <child link="tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
