<?xml version="1.0"?>
<!-- A 3-joint test arm for varigain's prismatic joints: a column turning about z, a carriage
     sliding up it, and an arm turning about an axis off the coordinate axes, with a slide at its
     end. Made-up but physical data (SI units): masses in kg, lengths in m, inertias in kg m^2
     about each link's centre of mass, each tensor meeting the triangle inequality. -->
<robot name="slider3">
  <link name="base"/>
  <link name="column">
    <inertial>
      <origin xyz="0.01 -0.02 0.3" rpy="0.1 0 0.2"/>
      <mass value="6.0"/>
      <inertia ixx="0.20" ixy="0.004" ixz="-0.003" iyy="0.21" iyz="0.002" izz="0.03"/>
    </inertial>
  </link>
  <link name="carriage">
    <inertial>
      <origin xyz="0.05 0.01 0.0" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.010" ixy="0.001" ixz="0.0" iyy="0.012" iyz="-0.001" izz="0.011"/>
    </inertial>
  </link>
  <link name="arm">
    <inertial>
      <origin xyz="0.15 0.0 0.02" rpy="0 0.3 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.004" ixy="0.0" ixz="0.0005" iyy="0.016" iyz="0.0" izz="0.015"/>
    </inertial>
  </link>
  <link name="ram">
    <inertial>
      <origin xyz="0.0 0.0 -0.05" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0008" ixy="0.0" ixz="0.0" iyy="0.0008" iyz="0.0" izz="0.0002"/>
    </inertial>
  </link>
  <link name="tool"/>
  <joint name="turn" type="revolute">
    <parent link="base"/>
    <child link="column"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="120" velocity="2.0"/>
  </joint>
  <joint name="lift" type="prismatic">
    <parent link="column"/>
    <child link="carriage"/>
    <origin xyz="0.08 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.5" effort="300" velocity="0.5"/>
  </joint>
  <joint name="swing" type="revolute">
    <parent link="carriage"/>
    <child link="arm"/>
    <origin xyz="0.1 0 0.05" rpy="0.2 0 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-2.5" upper="2.5" effort="60" velocity="2.5"/>
  </joint>
  <joint name="reach" type="prismatic">
    <parent link="arm"/>
    <child link="ram"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0.2"/>
    <limit lower="-0.1" upper="0.2" effort="80" velocity="0.4"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="ram"/>
    <child link="tool"/>
    <origin xyz="0.0 0.02 -0.1" rpy="0 0 0"/>
  </joint>
</robot>
