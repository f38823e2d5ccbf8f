<?xml version="1.0"?>
<!-- demo_arm_description/urdf/demo_arm.urdf.xacro expanded BY HAND with its defaults
     (prefix "", payload_kg 0.5): the reference the xacro expansion is tested against.
     Cylinder inertias: ixx = iyy = m (3 r² + L²) / 12, izz = m r² / 2, worked out by hand. -->
<robot name="demo_arm">
  <link name="base_link"/>
  <link name="base"/>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>

  <!-- m 2.0, r 0.05, L 0.12 -->
  <link name="shoulder_link">
    <inertial>
      <mass value="2.0"/>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <inertia ixx="0.00365" ixy="0" ixz="0" iyy="0.00365" iyz="0" izz="0.0025"/>
    </inertial>
  </link>
  <!-- m 1.5, r 0.04, L 0.30 -->
  <link name="upper_arm_link">
    <inertial>
      <mass value="1.5"/>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <inertia ixx="0.01185" ixy="0" ixz="0" iyy="0.01185" iyz="0" izz="0.0012"/>
    </inertial>
  </link>
  <!-- m 1.0, r 0.03, L 0.24 (0.8 x 0.30) -->
  <link name="forearm_link">
    <inertial>
      <mass value="1.0"/>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <inertia ixx="0.005025" ixy="0" ixz="0" iyy="0.005025" iyz="0" izz="0.00045"/>
    </inertial>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="40.0" velocity="3.141592653589793"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.06 0.12" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="40.0" velocity="3.14"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 -0.04 0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="20.0" velocity="3.14"/>
  </joint>

  <link name="flange">
    <inertial>
      <mass value="0.5"/>
      <origin xyz="0 0 0.02"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="forearm-flange" type="fixed">
    <parent link="forearm_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.24"/>
  </joint>
  <link name="tool0"/>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.05"/>
  </joint>
  <link name="ee_link"/>
  <joint name="ee_fixed_joint" type="fixed">
    <parent link="forearm_link"/>
    <child link="ee_link"/>
    <origin xyz="0 0 0.24" rpy="0 -1.5707963267948966 0"/>
  </joint>
</robot>
