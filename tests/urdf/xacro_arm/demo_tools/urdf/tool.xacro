<?xml version="1.0"?>
<!-- A payload on a flange, with the ROS-Industrial frames flange -> tool0 and ee_link. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="demo_tool" params="prefix parent z mass">
    <link name="${prefix}flange">
      <inertial>
        <mass value="${mass}"/>
        <origin xyz="0 0 0.02"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
      </inertial>
    </link>
    <joint name="${prefix}forearm-flange" type="fixed">
      <parent link="${parent}"/>
      <child link="${prefix}flange"/>
      <origin xyz="0 0 ${z}"/>
    </joint>
    <link name="${prefix}tool0"/>
    <joint name="${prefix}flange-tool0" type="fixed">
      <parent link="${prefix}flange"/>
      <child link="${prefix}tool0"/>
      <origin xyz="0 0 0.05"/>
    </joint>
    <link name="${prefix}ee_link"/>
    <joint name="${prefix}ee_fixed_joint" type="fixed">
      <parent link="${parent}"/>
      <child link="${prefix}ee_link"/>
      <origin xyz="0 0 ${z}" rpy="0 ${-pi / 2} 0"/>
    </joint>
  </xacro:macro>
</robot>
