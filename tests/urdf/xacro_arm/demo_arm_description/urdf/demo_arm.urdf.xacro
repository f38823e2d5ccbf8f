<?xml version="1.0"?>
<!-- A small arm written the way vendors write theirs: args, properties, math, macros, and
     includes: relative to this folder, from its own package ($(find demo_arm_description), found
     from the package.xml above), and from another package ($(find demo_tools), found only through
     package_dirs / -\-package-dir). Meshes point to package:// files that do not exist: the
     dynamics never needs them. -->
<robot name="demo_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="prefix" default=""/>
  <xacro:arg name="payload_kg" default="0.5"/>
  <xacro:property name="prefix" value="$(arg prefix)"/>
  <xacro:property name="upper_arm_length" value="0.30"/>
  <xacro:property name="forearm_length" value="${upper_arm_length * 0.8}"/>

  <xacro:include filename="$(find demo_arm_description)/urdf/limits.xacro"/>
  <xacro:include filename="link_macros.xacro"/>
  <xacro:include filename="$(find demo_tools)/urdf/tool.xacro"/>

  <link name="${prefix}base_link"/>
  <link name="${prefix}base"/>
  <joint name="${prefix}base_link-base_fixed_joint" type="fixed">
    <parent link="${prefix}base_link"/>
    <child link="${prefix}base"/>
    <origin xyz="0 0 0" rpy="0 0 ${pi}"/>
  </joint>

  <xacro:cylinder_link name="${prefix}shoulder_link" mass="2.0" radius="0.05" length="0.12"/>
  <xacro:cylinder_link name="${prefix}upper_arm_link" mass="1.5" radius="0.04" length="${upper_arm_length}"/>
  <xacro:cylinder_link name="${prefix}forearm_link" mass="1.0" radius="0.03" length="${forearm_length}"/>

  <xacro:revolute_joint name="${prefix}shoulder_pan_joint" parent="${prefix}base_link"
                        child="${prefix}shoulder_link" z="0.1" axis="0 0 1" limit="${pi}"/>
  <joint name="${prefix}shoulder_lift_joint" type="revolute">
    <parent link="${prefix}shoulder_link"/>
    <child link="${prefix}upper_arm_link"/>
    <origin xyz="0 0.06 0.12" rpy="0 ${pi / 2} 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="${-pi}" upper="${pi}" effort="${effort}" velocity="3.14"/>
  </joint>
  <joint name="${prefix}elbow_joint" type="revolute">
    <parent link="${prefix}upper_arm_link"/>
    <child link="${prefix}forearm_link"/>
    <origin xyz="0 -0.04 ${upper_arm_length}" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="${-pi}" upper="${pi}" effort="${effort / 2}" velocity="3.14"/>
  </joint>

  <xacro:demo_tool prefix="${prefix}" parent="${prefix}forearm_link" z="${forearm_length}"
                   mass="$(arg payload_kg)"/>
</robot>
