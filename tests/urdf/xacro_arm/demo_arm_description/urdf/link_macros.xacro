<?xml version="1.0"?>
<!-- Macros of the demo arm: a link modelled as a solid cylinder along its own z axis. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="cylinder_link" params="name mass radius length">
    <link name="${name}">
      <visual>
        <geometry><mesh filename="package://demo_arm_description/meshes/${name}.stl"/></geometry>
      </visual>
      <inertial>
        <mass value="${mass}"/>
        <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
        <inertia ixx="${mass * (3 * radius**2 + length**2) / 12}" ixy="0" ixz="0"
                 iyy="${mass * (3 * radius**2 + length**2) / 12}" iyz="0"
                 izz="${mass * radius**2 / 2}"/>
      </inertial>
    </link>
  </xacro:macro>

  <xacro:macro name="revolute_joint" params="name parent child z axis limit">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="0 0 ${z}" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <limit lower="${-limit}" upper="${limit}" effort="${effort}" velocity="${radians(180)}"/>
    </joint>
  </xacro:macro>
</robot>
