<?xml version="1.0"?>
<!--
  planar2: a planar two-link arm in the vertical x-z plane for the robopid tutorial (the
  textbook double pendulum with motors). Both joints turn about +y; at q = 0 both links point
  along +x (horizontal), so gravity (-z) loads both joints fully; positive q turns a link
  downwards (rotation about +y takes +x towards -z).

  ASSUMED DATA: uniform slender aluminium tubes, SI units. Link 1: L = 0.40 m, 2.0 kg;
  link 2: L = 0.30 m, 1.0 kg; I_transverse = m L^2 / 12 (+ m r^2 / 4 with r = 0.02 m),
  I_axial = m r^2 / 2 about the COM. The elbow motor (0.5 kg point-like housing) sits on link 1
  at the elbow and is merged into link 1 by the loader.
-->
<robot name="planar2">
  <link name="base_link"/>

  <joint name="shoulder" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="40" velocity="5.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.20 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0268667" iyz="0" izz="0.0268667"/>
    </inertial>
  </link>

  <joint name="elbow_motor_mount" type="fixed">
    <parent link="link1"/>
    <child link="elbow_motor"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
  </joint>
  <link name="elbow_motor">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" effort="20" velocity="5.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0076" iyz="0" izz="0.0076"/>
    </inertial>
  </link>

  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
