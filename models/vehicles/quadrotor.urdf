<?xml version="1.0"?>
<!-- Visual model of a "+" quadrotor with simple geometry (no meshes, nothing downloaded).
     Dimensions match vehicles/hummingbird.yaml: arm length 0.17 m. Rotor 1 is on +x (red). -->
<robot name="quadrotor">
  <link name="base_link">
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="3.65e-3" ixy="0" ixz="0" iyy="3.68e-3" iyz="0" izz="7.03e-3"/>
    </inertial>
    <visual name="hub">
      <geometry><box size="0.08 0.08 0.04"/></geometry>
      <material name="grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
    <visual name="arm_x">
      <geometry><box size="0.34 0.02 0.015"/></geometry>
      <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual name="arm_y">
      <geometry><box size="0.02 0.34 0.015"/></geometry>
      <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual name="rotor_1">
      <origin xyz="0.17 0 0.02"/>
      <geometry><cylinder radius="0.07" length="0.005"/></geometry>
      <material name="front"><color rgba="0.9 0.2 0.1 0.8"/></material>
    </visual>
    <visual name="rotor_2">
      <origin xyz="0 0.17 0.02"/>
      <geometry><cylinder radius="0.07" length="0.005"/></geometry>
      <material name="rotor"><color rgba="0.2 0.4 0.9 0.8"/></material>
    </visual>
    <visual name="rotor_3">
      <origin xyz="-0.17 0 0.02"/>
      <geometry><cylinder radius="0.07" length="0.005"/></geometry>
      <material name="rotor"><color rgba="0.2 0.4 0.9 0.8"/></material>
    </visual>
    <visual name="rotor_4">
      <origin xyz="0 -0.17 0.02"/>
      <geometry><cylinder radius="0.07" length="0.005"/></geometry>
      <material name="rotor"><color rgba="0.2 0.4 0.9 0.8"/></material>
    </visual>
  </link>
</robot>
