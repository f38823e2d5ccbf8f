<?xml version="1.0"?>
<!-- Vendor-shaped arm with a parallel gripper: two prismatic finger joints make the moving
     joints branch, so tip= must pick a chain. Also: a fixed camera side branch with mass on
     the forearm, an ee_link frame, a prismatic linear-axis first joint. Test data only. -->
<robot name="gripper_arm">
  <link name="base_link">
    <inertial>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
    <visual><geometry><mesh filename="package://gripper_arm/meshes/base.stl" scale="0.001 0.001 0.001"/></geometry></visual>
  </link>
  <joint name="rail" type="prismatic">
    <parent link="base_link"/>
    <child link="carriage"/>
    <origin xyz="0 0 0.05" rpy="0 0 0.4"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="200" velocity="0.5"/>
  </joint>
  <link name="carriage">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.008"/>
    </inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="carriage"/>
    <child link="arm"/>
    <origin xyz="0 0 0.04" rpy="0.2 -0.1 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="30" velocity="2"/>
  </joint>
  <link name="arm">
    <inertial>
      <origin xyz="0.1 0 0.01" rpy="0 0.3 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0004" ixy="0.00001" ixz="0" iyy="0.0035" iyz="0" izz="0.0036"/>
    </inertial>
  </link>
  <joint name="camera_mount" type="fixed">
    <parent link="arm"/>
    <child link="camera_link"/>
    <origin xyz="0.05 0 0.04" rpy="0 0.5 0"/>
  </joint>
  <link name="camera_link">
    <inertial>
      <origin xyz="0.01 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.00002" ixy="0" ixz="0" iyy="0.00003" iyz="0" izz="0.00003"/>
    </inertial>
  </link>
  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera_link"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.5708 0 -1.5708"/>
  </joint>
  <link name="camera_optical_frame"/>
  <joint name="wrist" type="revolute">
    <parent link="arm"/>
    <child link="hand"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="5" velocity="3"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0.03 0 0" rpy="0.1 0.2 0.3"/>
      <mass value="0.4"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/>
    </inertial>
  </link>
  <joint name="hand_to_ee" type="fixed">
    <parent link="hand"/>
    <child link="ee_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee_link"/>
  <joint name="left_finger_joint" type="prismatic">
    <parent link="hand"/>
    <child link="left_finger"/>
    <origin xyz="0.06 0.01 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
  </joint>
  <link name="left_finger">
    <inertial>
      <origin xyz="0.02 0.005 0" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.000002" ixy="0" ixz="0" iyy="0.000003" iyz="0" izz="0.000004"/>
    </inertial>
  </link>
  <joint name="right_finger_joint" type="prismatic">
    <parent link="hand"/>
    <child link="right_finger"/>
    <origin xyz="0.06 -0.01 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
  </joint>
  <link name="right_finger">
    <inertial>
      <origin xyz="0.02 -0.005 0" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.000002" ixy="0" ixz="0" iyy="0.000003" iyz="0" izz="0.000004"/>
    </inertial>
  </link>
  <transmission name="rail_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="rail"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="rail_motor"><mechanicalReduction>50</mechanicalReduction></actuator>
  </transmission>
  <gazebo reference="left_finger"><mu1>1.0</mu1></gazebo>
</robot>
