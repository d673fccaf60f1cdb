<?xml version="1.0"?>
<!--
  COMAU SMART3-S2, restricted to vertical planar motion (robot axes 2, 3 and 5, called joints 1-3).

  Dynamics: the identified model of Calanca, Capisani, Ferrara, Magnani, "MIMO Closed Loop
  Identification of an Industrial Robot", IEEE TCST 19(5), 2011, pp. 1214-1224, as six base
  parameters (gamma1 ... gamma6 = 0.2973, 10.066, 87.9151, 57.0347, 9.2148, 0.3163) with link
  lengths l1 = 0.65 m, l2 = 0.6576 m, l3 = 0.34 m (l3 includes the tool).

  Only the base parameters are identified. The masses and inertias below are one admissible
  realization of them (any other that reproduces the gammas is the same robot):
    m3 = 2 kg,  lc3 = gamma6 / m3 = 0.15815 m,  I3 = gamma1 - m3 lc3^2
    m2 = 22 kg, lc2 = (gamma5 - m3 l2) / m2,     I2 = gamma2 - gamma1 - m2 lc2^2 - m3 l2^2
    m1 = 20 kg, centre of mass d1 = ((m2 + m3) l1 - gamma4 / g0) / m1 above joint 1 (on the far
                side of the joint: gamma4 lumps the axis-2 gravity balancer), I1 = 2 kg m^2
    the rest of gamma3 is joint-1 rotor inertia: `armature` in smart3s2.toml.
  The identified model has no rotor inertia on joints 2 and 3 of its own (B13 and B33 share the
  constant gamma1), so their armature is zero.

  Orientation: joint axes along -y, links along -z at q = 0, the arm hangs from a ceiling mount
  (base at z = 2 m). So g(q) = +gamma sin(.) and q = 0 is the stable equilibrium, as in the
  identified model; gravity is Pinocchio's default (0, 0, -9.81).

  Friction (<dynamics>): viscous (damping, N m s/rad) and Coulomb (friction, N m), joint side,
  from the same identification. Effort limits (<limit effort>): link-side peak torques, gear ratio x
  motor torque constant x peak current of a COMAU Smart S2 controller configuration for axes 2, 3,
  5 (used only as optional saturation). Position and velocity limits are not given by the sources:
  the values below are wide placeholders that no controller reads.
-->
<robot name="smart3s2">
  <material name="comau_orange"><color rgba="0.93 0.45 0.05 1"/></material>
  <material name="dark_grey"><color rgba="0.2 0.2 0.22 1"/></material>
  <material name="steel"><color rgba="0.6 0.62 0.65 1"/></material>

  <link name="world"/>
  <joint name="ceiling_mount" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 2.0" rpy="0 0 0"/>
  </joint>
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.1"/></geometry>
      <material name="steel"/>
    </visual>
    <visual>
      <origin xyz="0 0.09 0.05" rpy="0 0 0"/>
      <geometry><box size="0.2 0.06 0.2"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="1424" velocity="10"/>
    <dynamics damping="190.4790" friction="66.3430"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.489303261977574" rpy="0 0 0"/>
      <mass value="20.0"/>
      <inertia ixx="2.0" ixy="0" ixz="0" iyy="2.0" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.325" rpy="0 0 0"/>
      <geometry><box size="0.12 0.1 0.65"/></geometry>
      <material name="comau_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.1" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.09" length="0.14"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.1" length="0.16"/></geometry>
      <material name="dark_grey"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 -0.65" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="413" velocity="10"/>
    <dynamics damping="20.9745" friction="14.7050"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 -0.359072727272727" rpy="0 0 0"/>
      <mass value="22.0"/>
      <inertia ixx="6.06729356363636" ixy="0" ixz="0" iyy="6.06729356363636" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.3288" rpy="0 0 0"/>
      <geometry><box size="0.1 0.08 0.6576"/></geometry>
      <material name="comau_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.08" length="0.14"/></geometry>
      <material name="dark_grey"/>
    </visual>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 -0.6576" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="39" velocity="10"/>
    <dynamics damping="4.6565" friction="8.2911"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 -0.15815" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.247277155" ixy="0" ixz="0" iyy="0.247277155" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.15" rpy="0 0 0"/>
      <geometry><box size="0.07 0.06 0.3"/></geometry>
      <material name="comau_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder radius="0.055" length="0.1"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.32" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.04"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0 0 -0.34" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
