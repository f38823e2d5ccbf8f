<?xml version="1.0" ?>
<!-- Vendor-shaped 6-DOF arm (UR-like layout): world link on a fixed joint, package:// meshes
     that do not exist, materials, transmissions, gazebo tags, rotated joint frames (rpy),
     inertial origins with rpy, a continuous joint, a fixed flange -> tool0 path and a massless
     base_link_inertia-style frame. Test data only; numbers are made up. -->
<robot name="vendor_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="world"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0 0 0.3"/>
  </joint>
  <link name="base_link">
    <visual>
      <geometry><mesh filename="package://vendor_description/meshes/base.dae"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <geometry><mesh filename="package://vendor_description/meshes/base.stl"/></geometry>
    </collision>
  </link>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00443" iyz="0" izz="0.0072"/>
    </inertial>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1519" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="56" velocity="3.14"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="shoulder_link">
    <visual><geometry><mesh filename="package://vendor_description/meshes/shoulder.dae"/></geometry></visual>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00809" ixy="0" ixz="0" iyy="0.00809" iyz="0" izz="0.00615"/>
    </inertial>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="56" velocity="3.14"/>
  </joint>
  <link name="upper_arm_link">
    <visual><geometry><mesh filename="package://vendor_description/meshes/upperarm.dae"/></geometry></visual>
    <inertial>
      <origin xyz="-0.1218 0 0.12" rpy="0 1.5707963 0"/>
      <mass value="3.42"/>
      <inertia ixx="0.0217" ixy="0.001" ixz="-0.0005" iyy="0.0217" iyz="0.0002" izz="0.00961"/>
    </inertial>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.24365 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="28" velocity="3.14"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.1066 0 0.027" rpy="0.1 1.5707963 -0.2"/>
      <mass value="1.26"/>
      <inertia ixx="0.00654" ixy="0" ixz="0" iyy="0.00654" iyz="0" izz="0.00354"/>
    </inertial>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.21325 0 0.11235" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="12" velocity="6.28"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.002085" ixy="0" ixz="0" iyy="0.002085" iyz="0" izz="0.00225"/>
    </inertial>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.08535 0" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="12" velocity="6.28"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.002085" ixy="0" ixz="0" iyy="0.002085" iyz="0" izz="0.00225"/>
    </inertial>
  </link>
  <joint name="wrist_3_joint" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0819 0" rpy="1.570796326589793 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="12" velocity="6.28"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <mass value="0.35"/>
      <inertia ixx="0.000136" ixy="0" ixz="0" iyy="0.000136" iyz="0" izz="0.000179"/>
    </inertial>
  </link>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963 -1.5707963"/>
  </joint>
  <link name="flange"/>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0.02 0 0" rpy="1.5707963 0 1.5707963"/>
  </joint>
  <link name="tool0"/>
  <transmission name="shoulder_pan_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_pan_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_pan_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <gazebo reference="shoulder_link"><selfCollide>true</selfCollide></gazebo>
  <gazebo>
    <plugin name="ros_control" filename="libgazebo_ros_control.so"><robotNamespace>/</robotNamespace></plugin>
  </gazebo>
</robot>
