<?xml version="1.0"?>
<!--
  neuroarm3: NeuroArm laboratory arm (Laboratory of Applied Mechanics, Faculty of Mechanical
  Engineering, Belgrade) reduced to its three positioning joints, as in Section IV of the
  paper: base yaw, shoulder pitch, elbow pitch. The wrist joints 4-6 (and the gripper, joint 7)
  are held at q4 = q5 = q6 = q7 = 0, so the wrist links are declared here with *fixed* joints
  and the loader merges them into the forearm body. The file is otherwise identical to
  neuroarm6.urdf (same links, masses, inertias), so neuroarm3 == neuroarm6 with the wrist
  locked at zero.

  ASSUMED DATA. The paper (Mandic et al., "Robust PID Control for Robot Manipulators with
  Parametric Uncertainties") gives no link data. Every length, mass and inertia below is a
  plausible value for a small laboratory arm, chosen by robopid so that the paper's Section IV
  results hold qualitatively (lambda = 0.5 stays stable for +10..30 % link masses, with the
  overshoot of joints 2 and 3 growing with the deviation); see docs/robots.md for the tables
  and the reasoning. The gripper is lumped into the flange link.

  Conventions: SI units. At q = 0 every link frame is parallel to the base frame (the paper's
  reference configuration) and the whole arm points straight up (+z): upper arm, forearm and
  wrist along +z, a stretched (singular) configuration; q0 = (0, pi/4, 0) tilts it 45 deg
  forward. Positive q2 (shoulder) and q3 (elbow) tilt the arm forward (rotation about +y).
  The upper arm and the forearm each carry a counterweight behind their proximal joint
  (statically counterbalanced arm). Each counterweight is merged by hand into its link's single
  <inertial> (no extra fixed child links, so the loader's tool-point rule still finds tool0).
  Inertias: uniform solid cylinders (I_axial = m r^2/2, I_transverse = m (3 r^2 + L^2)/12)
  or boxes (I_x = m (b^2 + c^2)/12, ...), about the COM; elementary parts rounded to 6
  significant digits, the two merged inertials (upper_arm, forearm) to 9.
  The wrist centre W lies 0.25 m beyond the elbow axis; the tool point tool0 0.08 m beyond W.
-->
<robot name="neuroarm3">
  <!-- Massless world frame: the robot is bolted to the table with a fixed joint. -->
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- Fixed stand: solid cylinder r = 0.08 m, h = 0.10 m, 2.0 kg (does not enter the dynamics). -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00486667" ixy="0" ixz="0" iyy="0.00486667" iyz="0" izz="0.0064"/>
    </inertial>
  </link>

  <!-- Joint 1: base yaw about z, on top of the stand. -->
  <joint name="base_yaw" type="revolute">
    <parent link="base_link"/>
    <child link="turret"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="20" velocity="3.0"/>
  </joint>

  <!-- Turret with the shoulder motor: solid cylinder r = 0.05 m, h = 0.10 m, 0.8 kg. -->
  <link name="turret">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00116667" ixy="0" ixz="0" iyy="0.00116667" iyz="0" izz="0.001"/>
    </inertial>
  </link>

  <!-- Joint 2: shoulder pitch about y, 0.10 m above joint 1 (shoulder height 0.20 m). -->
  <joint name="shoulder_pitch" type="revolute">
    <parent link="turret"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7453" upper="1.7453" effort="30" velocity="3.0"/>
  </joint>

  <!-- Upper arm = two parts merged by hand into one inertial (link frame = shoulder axis):
         (a) tube with the elbow motor: solid cylinder along z, r = 0.03 m, L = 0.28 m,
             1.2 kg, COM (0, 0, 0.14), I_C = diag(0.00811, 0.00811, 0.00054);
         (b) shoulder counterweight behind (below) the shoulder axis: solid cylinder along z,
             r = 0.04 m, L = 0.05 m, 1.6 kg, COM (0, 0, -0.30),
             I_C = diag(0.000973333, 0.000973333, 0.00128).
       m = 2.8 kg; COM z = (1.2 * 0.14 - 1.6 * 0.30) / 2.8 = -0.312 / 2.8 = -0.111428571;
       Ixx = Iyy = 0.00811 + 0.000973333 + (1.2 * 1.6 / 2.8) * 0.44^2 = 0.141837619;
       Izz = 0.00054 + 0.00128 = 0.00182 (both COMs on the z axis). -->
  <link name="upper_arm">
    <inertial>
      <origin xyz="0 0 -0.111428571" rpy="0 0 0"/>
      <mass value="2.8"/>
      <inertia ixx="0.141837619" ixy="0" ixz="0" iyy="0.141837619" iyz="0" izz="0.00182"/>
    </inertial>
  </link>

  <!-- Joint 3: elbow pitch about y at the end of the upper arm tube. -->
  <joint name="elbow_pitch" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 0 0.28" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="15" velocity="3.0"/>
  </joint>

  <!-- Forearm = two parts merged by hand into one inertial (link frame = elbow axis):
         (a) tube: solid cylinder along z, r = 0.025 m, L = 0.20 m, 0.6 kg, COM (0, 0, 0.10),
             I_C = diag(0.00209375, 0.00209375, 0.0001875);
         (b) elbow counterweight behind (below) the elbow axis (e.g. the wrist motors with
             their drive transmission): solid cylinder along z, r = 0.03 m, L = 0.04 m,
             0.3 kg, COM (0, 0, -0.25), I_C = diag(0.0001075, 0.0001075, 0.000135).
       m = 0.9 kg; COM z = (0.6 * 0.10 - 0.3 * 0.25) / 0.9 = -0.015 / 0.9 = -0.016666667;
       Ixx = Iyy = 0.00209375 + 0.0001075 + (0.6 * 0.3 / 0.9) * 0.35^2 = 0.02670125;
       Izz = 0.0001875 + 0.000135 = 0.0003225. -->
  <link name="forearm">
    <inertial>
      <origin xyz="0 0 -0.016666667" rpy="0 0 0"/>
      <mass value="0.9"/>
      <inertia ixx="0.02670125" ixy="0" ixz="0" iyy="0.02670125" iyz="0" izz="0.0003225"/>
    </inertial>
  </link>

  <!-- Wrist roll (joint 4 of the real arm), held at zero: fixed. axis/limit kept for reference. -->
  <joint name="wrist_roll" type="fixed">
    <parent link="forearm"/>
    <child link="wrist_roll_link"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="5" velocity="5.0"/>
  </joint>

  <!-- Wrist roll housing: solid cylinder along z, r = 0.02 m, L = 0.05 m, 0.15 kg. -->
  <link name="wrist_roll_link">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00004625" ixy="0" ixz="0" iyy="0.00004625" iyz="0" izz="0.00003"/>
    </inertial>
  </link>

  <!-- Wrist pitch (joint 5), held at zero: fixed. It sits in the wrist centre W. -->
  <joint name="wrist_pitch" type="fixed">
    <parent link="wrist_roll_link"/>
    <child link="wrist_pitch_link"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="5" velocity="5.0"/>
  </joint>

  <!-- Wrist pitch block: box 0.04 (x) x 0.04 (y) x 0.03 (z) m, 0.12 kg, COM 0.015 m beyond W. -->
  <link name="wrist_pitch_link">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.12"/>
      <inertia ixx="0.000025" ixy="0" ixz="0" iyy="0.000025" iyz="0" izz="0.000032"/>
    </inertial>
  </link>

  <!-- Tool roll (joint 6), held at zero: fixed. -->
  <joint name="tool_roll" type="fixed">
    <parent link="wrist_pitch_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="5" velocity="5.0"/>
  </joint>

  <!-- Flange with the (unmodelled, closed) gripper lumped in: box 0.03 (x) x 0.06 (y) x 0.05 (z) m,
       0.2 kg, COM 0.025 m beyond the tool roll joint. -->
  <link name="flange">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.000101667" ixy="0" ixz="0" iyy="0.0000566667" iyz="0" izz="0.000075"/>
    </inertial>
  </link>

  <!-- Tool point between the gripper fingers, 0.08 m beyond W. Massless frame link. -->
  <joint name="tool0_joint" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
