<?xml version="1.0"?>
<!--
  scara: a 4-axis SCARA arm for the robopid tutorial (a robot of a different structure from
  NeuroArm). Joints: two revolute joints about the vertical z axis (shoulder, elbow), a
  prismatic quill along z (positive = down, axis 0 0 -1, as SCARA vendors count it) and an
  endless wrist roll about z (continuous).

  ASSUMED DATA: lengths, masses and inertias are plausible values for a 0.65 m-reach, 3 kg
  payload-class SCARA, not a vendor's data. SI units. Inertias about the COM:
  boxes I_x = m (b^2 + c^2) / 12, cylinders I_axial = m r^2 / 2, I_transverse = m (3 r^2 + L^2) / 12,
  rounded to 6 significant digits. The arm link carries a small product of inertia and its
  inertial frame is rotated (rpy) as in a CAD export, so that loaders must rotate tensors.

  At q = 0 both arm links point along +x; with gravity along -z the revolute joints carry no
  gravity torque and the quill carries the weight of the quill and the wrist (about 2.2 kg).
-->
<robot name="scara">
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- Column: cylinder r = 0.08 m, h = 0.40 m, 12 kg (fixed: does not enter the dynamics). -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="0.1792" ixy="0" ixz="0" iyy="0.1792" iyz="0" izz="0.0384"/>
    </inertial>
  </link>

  <!-- Joint 1: shoulder about z, on top of the column. -->
  <joint name="shoulder" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.40" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="80" velocity="6.0"/>
  </joint>

  <!-- Inner arm: box 0.35 x 0.10 x 0.06 m, 4.0 kg, COM mid-length; carries the elbow motor. -->
  <link name="link1">
    <inertial>
      <origin xyz="0.175 0 0.03" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00453333" ixy="0" ixz="0" iyy="0.0420333" iyz="0" izz="0.0441667"/>
    </inertial>
  </link>

  <!-- Elbow motor housing on link 1: cylinder r = 0.05 m, h = 0.08 m, 1.5 kg (fixed, merged). -->
  <joint name="elbow_motor_mount" type="fixed">
    <parent link="link1"/>
    <child link="elbow_motor"/>
    <origin xyz="0.35 0 0.06" rpy="0 0 0"/>
  </joint>
  <link name="elbow_motor">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.00173750" ixy="0" ixz="0" iyy="0.00173750" iyz="0" izz="0.001875"/>
    </inertial>
  </link>

  <!-- Joint 2: elbow about z at the end of link 1 (0.35 m), below the motor. -->
  <joint name="elbow" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.35 0 -0.02" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="40" velocity="6.0"/>
  </joint>

  <!-- Outer arm: 0.30 m, 2.5 kg including the quill drive; COM slightly off the centre line
       (cable duct), inertial frame yawed 0.1 rad as a CAD export would write it. -->
  <link name="link2">
    <inertial>
      <origin xyz="0.14 0.005 -0.01" rpy="0 0 0.1"/>
      <mass value="2.5"/>
      <inertia ixx="0.00210" ixy="0.00012" ixz="0.00003" iyy="0.0212" iyz="-0.00002" izz="0.0220"/>
    </inertial>
  </link>

  <!-- Joint 3: quill (ball-screw spline) at the end of link 2, positive downwards. -->
  <joint name="quill" type="prismatic">
    <parent link="link2"/>
    <child link="quill_link"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0.0" upper="0.20" effort="150" velocity="1.0"/>
  </joint>

  <!-- Quill shaft: cylinder r = 0.01 m, L = 0.30 m, 0.8 kg, centred on the joint. -->
  <link name="quill_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00602" ixy="0" ixz="0" iyy="0.00602" iyz="0" izz="0.00004"/>
    </inertial>
  </link>

  <!-- Joint 4: endless wrist roll about z at the lower end of the quill. -->
  <joint name="wrist_roll" type="continuous">
    <parent link="quill_link"/>
    <child link="wrist"/>
    <origin xyz="0 0 -0.15" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="12.0"/>
  </joint>

  <!-- Wrist flange and a small tool: cylinder r = 0.04 m, h = 0.05 m, 0.9 kg, plus an
       off-axis tool mass of 0.5 kg (so the roll axis is not a principal axis of the body). -->
  <link name="wrist">
    <inertial>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <mass value="0.9"/>
      <inertia ixx="0.000547500" ixy="0" ixz="0" iyy="0.000547500" iyz="0" izz="0.00072"/>
    </inertial>
  </link>
  <joint name="tool_mount" type="fixed">
    <parent link="wrist"/>
    <child link="tool"/>
    <origin xyz="0.03 0 -0.05" rpy="0 0 0"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00017" ixy="0" ixz="0" iyy="0.00017" iyz="0" izz="0.00004"/>
    </inertial>
  </link>

  <!-- Tool centre point, 0.08 m below the tool mount. -->
  <joint name="tcp_joint" type="fixed">
    <parent link="tool"/>
    <child link="tcp"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="tcp"/>
</robot>
