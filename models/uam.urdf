<?xml version="1.0"?>
<!--
  uam.urdf - the unmanned aerial manipulator (UAM) of uam_drake:
  an AscTec-Pelican-like quadrotor (link base_link, frame B) carrying the
  light-weight 6-DoF arm of the paper (Table I, docs/equations.md §8) with a
  camera on its end effector. Load it as package://uam_drake/uam.urdf with a
  Parser configured by uam_drake.model.ConfigureParser. Nothing is
  welded: MultibodyPlant gives base_link a free (quaternion) floating joint.

  FRAMES (Drake conventions, docs/design.md §5)
    B  base_link : x forward, y left, z up; origin = quadrotor CoM.
    0  arm_base  : arm base, 10 mm below B along -z_B (rotation: see below).
    i  arm_link_i: the MODIFIED (Craig) DH frame i of Table I, joint i
                   (arm_joint_i) rotates about z_i. Tool frame t = frame 6.
    C  camera_link: camera OPTICAL frame, 20 mm from the tool frame along
                   z_6 with no rotation (T^t_c = Trans_z(0.020) as in the
                   paper): z_C out of the lens, x_C right, y_C down in the
                   image. This is exactly the sensor body frame that
                   Drake's RgbdSensor expects (its frames B = C = D by
                   default: look along +z, +y down in the image), so attach
                   the RgbdSensor to camera_link with X_PB = identity.
    rotor_k      : propeller frames, z_k = thrust direction (= +z_B).

  ARM KINEMATICS. Row i of Table I is (alpha_{i-1}, a_{i-1}, theta_i, d_i):
        i   theta_i        d_i     alpha_{i-1}   a_{i-1}
        1   q1             0       0             0
        2   q2 - pi/2      0       -pi/2         0
        3   q3 - pi/2      0       -pi/2         0
        4   q4             0       0             0.065
        5   q5 + pi/2      0.065   0             0.065
        6   q6             0       pi/2          0
    T^{i-1}_i = Rot_x(alpha_{i-1}) Trans_x(a_{i-1}) Rot_z(theta_i) Trans_z(d_i).
    Every arm_joint_i origin is Rot_x(alpha_{i-1}) Trans_x(a_{i-1})
    Rot_z(offset_i) Trans_z(d_i) (Trans_z(d_i) commutes with the joint's
    Rot_z), so the URDF joint angle IS the paper's q_i; the theta offsets
    -pi/2, -pi/2, +pi/2 of joints 2, 3, 5 live in those origins:
        joint 2, 3: Rot_x(-pi/2) Rot_z(-pi/2)  = rpy (-pi/2, -pi/2, 0)
        joint 4   : Trans_x(0.065)
        joint 5   : Trans_x(0.065) Rot_z(pi/2) Trans_z(0.065)
                    = xyz (0.065, 0, 0.065), rpy (0, 0, pi/2)
        joint 6   : Rot_x(pi/2) = rpy (pi/2, 0, 0)
    (Read as standard DH, joints 1 and 2 would be coaxial and the arm
    Jacobian rank 5 everywhere; the modified reading has rank 6.)

  JOINT LIMITS, this project's choice (the paper names none and no
  datasheet is behind them), on the paper's q (= URDF angle), degrees:
        q1 +-67.5, q2 0..135, q3 0..115, q4 +-85, q5 +-30, q6 +-110.
    Against the DH offsets: q = 0 is the fully stretched arm, and it lies ON
    the lower limits of joints 2 and 3 (theta_2 in [-90, 45] deg,
    theta_3 in [-90, 25] deg, theta_5 in [60, 120] deg). The mid-range pose
    q* = (0, 67.5, 57.5, 0, 0, 0) deg (the joint-limit task's target,
    Eq. 45, docs/equations.md §7.4) is a folded arm.

  ARM BASE ORIENTATION - A CHOICE (docs/equations.md §8). The paper gives
    only "10 mm below the body frame along z"; the obvious reading is
    R_B0 = identity. With identity, q = 0 puts the camera at
    (0.065, 0.150, -0.010) m in B looking along +y_B (sideways), and at the
    mid-range pose q* the optical axis is (0.78, 0.54, +0.32) in B: forward,
    left and UP, the camera 2 cm below B and 8 cm to the side - not the
    required "mid-range pose points the camera forward and down", and the
    arm would sweep the rotor discs. (Reading the paper's body frame as
    z-down with an identity mount is R_B0 = Rot_x(pi); that gives a
    forward-right-slightly-down axis (0.78, -0.54, -0.32) but the camera still
    at body height inside the front rotor's disc, so it was rejected too.)
    Chosen: the arm hangs under the body with
        x_0 = -z_B (down),  y_0 = +x_B (forward),  z_0 = -y_B (right),
        R_B0 = [[0,1,0],[0,0,-1],[-1,0,0]] = Rot_y(pi/2) Rot_x(pi/2),
        i.e. rpy (pi/2, pi/2, 0);  p_B0 = (0, 0, -0.010).
    Joint 1 is then a shoulder pitch about -y_B and joint 2 (at q1 = 0) a
    roll about +x_B. Consequences (tested in tests/test_models.py):
      q = 0 : camera at (0.150, 0, -0.075) m in B, optical axis +x_B
              (arm stretched straight forward, camera looking ahead);
      q*    : camera at (0.081, 0.012, -0.152) m, optical axis
              (0.537, -0.323, -0.779): forward and down (51 deg below the
              horizon); the arm's CoG is 3 cm ahead of the vertical
              through B (5.5 cm at q = 0).
    Over uniformly sampled joint configurations the camera is more than
    3 cm below B 75 % of the time (57 % with identity). The residual
    sideways component of the axis at q* comes from the asymmetric range of
    q2 (mid 67.5, not 90 deg).
    R_B0 is the only free choice here: the DH chain, the 10 mm and 20 mm
    offsets and T^t_c are the paper's. Controllers take the kinematics from
    this model's MultibodyPlant, so they follow automatically.

  MASSES AND INERTIAS
    Quadrotor (AscTec Pelican, from the public RotorS model
    ethz-asl/rotors_simulator rotors_description/urdf/pelican.xacro):
      body mass 1.0 kg, inertia Ixx = Iyy = 0.01, Izz = 0.02 kg m^2 about
      the CoM, arm length 0.21 m (rotor centre to body centre), rotors
      0.05 m above B ("rotor_offset_top"), rotor mass 0.01 kg, radius
      0.128 m (10 in propellers: 0.127 m used here), + configuration.
      (Note: the often-quoted Ixx 0.0347563 / Iyy 0.0458929 /
      Izz 0.0977 kg m^2 are RotorS' 1.5 kg hexacopter "firefly", not the
      Pelican.) AscTec's Pelican: ~1.0 kg empty, 1.65 kg max take-off,
      0.65 kg payload. Totals here: quadrotor 1.04 kg + arm 0.200 kg =
      1.24 kg. RotorS' Pelican motor model for the Propellers:
      thrust = 9.9865e-6 w^2 N (w <= 838 rad/s, 7.0 N per rotor), yaw
      moment = 0.016 m x thrust; hover at 1.24 kg needs 43 % of max thrust.
    Arm: 200 g including batteries (paper, Sec. V-B), spread over the links
    (m_1..m_6 = 40, 35, 40, 45, 20, 20 g), each link a uniform solid box
    (servo cube or 20 x 20 mm bar), inertia about its own CoM and axes:
      box a x b x c, mass m:  Ixx = m (b^2 + c^2) / 12, etc.;
      cube of side a:         I = m a^2 / 6.
      link 1: cube 30 mm at O_1 (servo of joint 2):  I = 6.0e-6
      link 2: cube 28 mm at O_2 (servo of joint 3):  I = 4.5733e-6
      link 3: bar 65 x 20 x 20 mm from O_3 along x_3 to joint 4:
              Ixx = 2.6667e-6, Iyy = Izz = 1.5417e-5
      link 4: bar 91.92 x 20 x 20 mm from O_4 to O_5 = (0.065, 0, 0.065) in
              frame 4 (box axis along (1,0,1)/sqrt2, i.e. rpy (0,-pi/4,0)):
              I_axis = 3.0e-6, I_transverse = 3.3188e-5
      link 5: cube 25 mm at O_5 (wrist servo of joint 6): I = 2.0833e-6
      link 6: tool flange + camera body 25 x 25 x 18 mm, z_6 in [0, 0.018]:
              Ixx = Iyy = 1.5817e-6, Izz = 2.0833e-6
    Actuators: one SimpleTransmission per arm joint (6 actuators). Small
    geared hobby servos: drake:gear_ratio 200, drake:rotor_inertia
    2.0e-8 kg m^2, so MultibodyPlant adds a reflected inertia of
    200^2 x 2e-8 = 8e-4 kg m^2 to each joint. That dominates the tiny link
    inertias (1e-6..3e-5 kg m^2), as it does on real servos, and keeps the
    1 kHz joint servo loop well conditioned. Effort limits 1.5 N m
    (joints 1-3) / 0.5 N m (joints 4-6), velocity limits 2 rad/s.
    No drake:controller_gains here: the station chooses how the joints are
    servoed.

  ROTORS (+ configuration, as RotorS' Pelican), spin seen from above:
      rotor_0 front (+0.21, 0, 0.05) CW     rotor_1 left  (0, +0.21, 0.05) CCW
      rotor_2 back  (-0.21, 0, 0.05) CW     rotor_3 right (0, -0.21, 0.05) CCW
    A CW rotor (spin vector -z) pushes the body with a +z reaction (yaw)
    torque, a CCW rotor with -z. For drake Propeller on body rotor_k with
    X_BP = identity: thrust_ratio = k_f, moment_ratio = +0.016 k_f for
    rotors 0 and 2 and -0.016 k_f for rotors 1 and 3 (per unit command).

  GEOMETRY. Visual/collision: a 14 x 14 x 6 cm body box (z_B in
    [0.005, 0.065], above the arm base), two cross bars to
    the rotors (visual only), four rotor discs, and four landing legs at
    (+-0.15, +-0.15) with feet 0.21 m below B (an addition: the arm reaches
    0.17 m below B, so the legs keep it off the ground; they stand outside
    the arm's 0.18 m reach). Arm links carry their boxes. All UAM bodies are
    in one collision filter group, so the UAM never collides with itself.
-->
<robot name="uam" xmlns:drake="http://drake.mit.edu">

  <material name="body_gray"><color rgba="0.30 0.30 0.32 1"/></material>
  <material name="frame_black"><color rgba="0.10 0.10 0.10 1"/></material>
  <material name="rotor_red"><color rgba="0.80 0.15 0.15 0.6"/></material>
  <material name="rotor_blue"><color rgba="0.15 0.25 0.80 0.6"/></material>
  <material name="arm_silver"><color rgba="0.70 0.70 0.72 1"/></material>
  <material name="servo_blue"><color rgba="0.10 0.20 0.50 1"/></material>
  <material name="camera_black"><color rgba="0.05 0.05 0.05 1"/></material>

  <!-- ================================================================ -->
  <!-- Quadrotor body, frame B.                                          -->
  <!-- ================================================================ -->
  <link name="base_link">
    <inertial>
      <!-- RotorS pelican.xacro: mass 1.0 kg, diag(0.01, 0.01, 0.02). -->
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/>
    </inertial>
    <visual name="body">
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry><box size="0.14 0.14 0.06"/></geometry>
      <material name="body_gray"/>
    </visual>
    <visual name="bar_x">
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><box size="0.42 0.016 0.012"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="bar_y">
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><box size="0.016 0.42 0.012"/></geometry>
      <material name="frame_black"/>
    </visual>
    <collision name="body">
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry><box size="0.14 0.14 0.06"/></geometry>
    </collision>
    <!-- Landing legs: rods from z = +0.005 (under the body box) down to
         z = -0.20, feet (spheres of radius 0.01) touching the ground at
         z = -0.21. -->
    <visual name="leg_fl">
      <origin xyz="0.15 0.15 -0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.006" length="0.205"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="leg_fr">
      <origin xyz="0.15 -0.15 -0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.006" length="0.205"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="leg_bl">
      <origin xyz="-0.15 0.15 -0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.006" length="0.205"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="leg_br">
      <origin xyz="-0.15 -0.15 -0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.006" length="0.205"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="leg_strut_x">
      <!-- Cross struts joining the leg tops to the body (visual only). -->
      <origin xyz="0 0 0.009" rpy="0 0 0.7853981633974483"/>
      <geometry><box size="0.424 0.01 0.008"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="leg_strut_y">
      <origin xyz="0 0 0.009" rpy="0 0 -0.7853981633974483"/>
      <geometry><box size="0.424 0.01 0.008"/></geometry>
      <material name="frame_black"/>
    </visual>
    <collision name="foot_fl">
      <origin xyz="0.15 0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
    <collision name="foot_fr">
      <origin xyz="0.15 -0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
    <collision name="foot_bl">
      <origin xyz="-0.15 0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
    <collision name="foot_br">
      <origin xyz="-0.15 -0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
    <visual name="foot_fl">
      <origin xyz="0.15 0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="foot_fr">
      <origin xyz="0.15 -0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="foot_bl">
      <origin xyz="-0.15 0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
      <material name="frame_black"/>
    </visual>
    <visual name="foot_br">
      <origin xyz="-0.15 -0.15 -0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
      <material name="frame_black"/>
    </visual>
  </link>

  <!-- ================================================================ -->
  <!-- Rotors: + configuration, frames at the arm tips, z = thrust.      -->
  <!-- Each rotor link: 0.01 kg (RotorS mass_rotor) as a thin disc of    -->
  <!-- radius r = 0.127 m: Ixx = Iyy = m r^2 / 4, Izz = m r^2 / 2.       -->
  <!-- ================================================================ -->
  <link name="rotor_0">
    <!-- Front, spins CW seen from above. -->
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="4.03225e-05" ixy="0" ixz="0" iyy="4.03225e-05" iyz="0" izz="8.0645e-05"/>
    </inertial>
    <visual name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
      <material name="rotor_red"/>
    </visual>
    <collision name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
    </collision>
  </link>
  <joint name="rotor_0_mount" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_0"/>
    <origin xyz="0.21 0 0.05" rpy="0 0 0"/>
  </joint>

  <link name="rotor_1">
    <!-- Left, spins CCW seen from above. -->
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="4.03225e-05" ixy="0" ixz="0" iyy="4.03225e-05" iyz="0" izz="8.0645e-05"/>
    </inertial>
    <visual name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
      <material name="rotor_blue"/>
    </visual>
    <collision name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
    </collision>
  </link>
  <joint name="rotor_1_mount" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_1"/>
    <origin xyz="0 0.21 0.05" rpy="0 0 0"/>
  </joint>

  <link name="rotor_2">
    <!-- Back, spins CW seen from above. -->
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="4.03225e-05" ixy="0" ixz="0" iyy="4.03225e-05" iyz="0" izz="8.0645e-05"/>
    </inertial>
    <visual name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
      <material name="rotor_blue"/>
    </visual>
    <collision name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
    </collision>
  </link>
  <joint name="rotor_2_mount" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_2"/>
    <origin xyz="-0.21 0 0.05" rpy="0 0 0"/>
  </joint>

  <link name="rotor_3">
    <!-- Right, spins CCW seen from above. -->
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="4.03225e-05" ixy="0" ixz="0" iyy="4.03225e-05" iyz="0" izz="8.0645e-05"/>
    </inertial>
    <visual name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
      <material name="rotor_blue"/>
    </visual>
    <collision name="disc">
      <geometry><cylinder radius="0.127" length="0.004"/></geometry>
    </collision>
  </link>
  <joint name="rotor_3_mount" type="fixed">
    <parent link="base_link"/>
    <child link="rotor_3"/>
    <origin xyz="0 -0.21 0.05" rpy="0 0 0"/>
  </joint>

  <!-- ================================================================ -->
  <!-- Arm base, frame 0: 10 mm below B; x_0 = -z_B, y_0 = +x_B,          -->
  <!-- z_0 = -y_B (see the header for why).                               -->
  <!-- ================================================================ -->
  <link name="arm_base"/>
  <joint name="arm_base_mount" type="fixed">
    <parent link="base_link"/>
    <child link="arm_base"/>
    <origin xyz="0 0 -0.01" rpy="1.5707963267948966 1.5707963267948966 0"/>
  </joint>

  <!-- ================================================================ -->
  <!-- Arm links (frame i = modified-DH frame i) and joints.              -->
  <!-- ================================================================ -->
  <link name="arm_link_1">
    <!-- Servo of joint 2: cube 30 mm, 0.040 kg, I = m a^2 / 6. -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.040"/>
      <inertia ixx="6.0e-06" ixy="0" ixz="0" iyy="6.0e-06" iyz="0" izz="6.0e-06"/>
    </inertial>
    <visual name="servo">
      <geometry><box size="0.03 0.03 0.03"/></geometry>
      <material name="servo_blue"/>
    </visual>
    <collision name="servo">
      <geometry><box size="0.03 0.03 0.03"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_1" type="revolute">
    <!-- alpha_0 = 0, a_0 = 0, theta_1 = q1, d_1 = 0. -->
    <parent link="arm_base"/>
    <child link="arm_link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-67.5 deg -->
    <limit lower="-1.1780972450961724" upper="1.1780972450961724" effort="1.5" velocity="2.0"/>
  </joint>

  <link name="arm_link_2">
    <!-- Servo of joint 3: cube 28 mm, 0.035 kg, I = m a^2 / 6. -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.035"/>
      <inertia ixx="4.5733e-06" ixy="0" ixz="0" iyy="4.5733e-06" iyz="0" izz="4.5733e-06"/>
    </inertial>
    <visual name="servo">
      <geometry><box size="0.028 0.028 0.028"/></geometry>
      <material name="servo_blue"/>
    </visual>
    <collision name="servo">
      <geometry><box size="0.028 0.028 0.028"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_2" type="revolute">
    <!-- alpha_1 = -pi/2, a_1 = 0, theta_2 = q2 - pi/2, d_2 = 0:
         origin Rot_x(-pi/2) Rot_z(-pi/2) = rpy (-pi/2, -pi/2, 0). -->
    <parent link="arm_link_1"/>
    <child link="arm_link_2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <!-- 0 .. 135 deg -->
    <limit lower="0" upper="2.356194490192345" effort="1.5" velocity="2.0"/>
  </joint>

  <link name="arm_link_3">
    <!-- Bar 65 x 20 x 20 mm along x_3, 0.040 kg, CoM (0.0325, 0, 0):
         Ixx = m (0.02^2 + 0.02^2) / 12, Iyy = Izz = m (0.065^2 + 0.02^2) / 12. -->
    <inertial>
      <origin xyz="0.0325 0 0" rpy="0 0 0"/>
      <mass value="0.040"/>
      <inertia ixx="2.6667e-06" ixy="0" ixz="0" iyy="1.5417e-05" iyz="0" izz="1.5417e-05"/>
    </inertial>
    <visual name="bar">
      <origin xyz="0.0325 0 0" rpy="0 0 0"/>
      <geometry><box size="0.065 0.02 0.02"/></geometry>
      <material name="arm_silver"/>
    </visual>
    <collision name="bar">
      <origin xyz="0.0325 0 0" rpy="0 0 0"/>
      <geometry><box size="0.065 0.02 0.02"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_3" type="revolute">
    <!-- alpha_2 = -pi/2, a_2 = 0, theta_3 = q3 - pi/2, d_3 = 0. -->
    <parent link="arm_link_2"/>
    <child link="arm_link_3"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <!-- 0 .. 115 deg -->
    <limit lower="0" upper="2.007128639793479" effort="1.5" velocity="2.0"/>
  </joint>

  <link name="arm_link_4">
    <!-- Bar from O_4 to O_5 = (0.065, 0, 0.065): length L = 0.065 sqrt(2)
         = 0.09192 m, section 20 x 20 mm, 0.045 kg, CoM (0.0325, 0, 0.0325),
         principal axes = the bar's (rpy (0, -pi/4, 0) puts its x along
         (1, 0, 1)/sqrt(2)): I_axis = m (0.02^2 + 0.02^2) / 12,
         I_transverse = m (L^2 + 0.02^2) / 12. -->
    <inertial>
      <origin xyz="0.0325 0 0.0325" rpy="0 -0.7853981633974483 0"/>
      <mass value="0.045"/>
      <inertia ixx="3.0e-06" ixy="0" ixz="0" iyy="3.31875e-05" iyz="0" izz="3.31875e-05"/>
    </inertial>
    <visual name="bar">
      <origin xyz="0.0325 0 0.0325" rpy="0 -0.7853981633974483 0"/>
      <geometry><box size="0.09192388155425119 0.02 0.02"/></geometry>
      <material name="arm_silver"/>
    </visual>
    <collision name="bar">
      <origin xyz="0.0325 0 0.0325" rpy="0 -0.7853981633974483 0"/>
      <geometry><box size="0.09192388155425119 0.02 0.02"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_4" type="revolute">
    <!-- alpha_3 = 0, a_3 = 0.065, theta_4 = q4, d_4 = 0. -->
    <parent link="arm_link_3"/>
    <child link="arm_link_4"/>
    <origin xyz="0.065 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-85 deg -->
    <limit lower="-1.4835298641951802" upper="1.4835298641951802" effort="0.5" velocity="2.0"/>
  </joint>

  <link name="arm_link_5">
    <!-- Wrist servo of joint 6: cube 25 mm, 0.020 kg, I = m a^2 / 6. -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.020"/>
      <inertia ixx="2.0833e-06" ixy="0" ixz="0" iyy="2.0833e-06" iyz="0" izz="2.0833e-06"/>
    </inertial>
    <visual name="servo">
      <geometry><box size="0.025 0.025 0.025"/></geometry>
      <material name="servo_blue"/>
    </visual>
    <collision name="servo">
      <geometry><box size="0.025 0.025 0.025"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_5" type="revolute">
    <!-- alpha_4 = 0, a_4 = 0.065, theta_5 = q5 + pi/2, d_5 = 0.065:
         origin Trans_x(0.065) Rot_z(pi/2) Trans_z(0.065). -->
    <parent link="arm_link_4"/>
    <child link="arm_link_5"/>
    <origin xyz="0.065 0 0.065" rpy="0 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <!-- +-30 deg -->
    <limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="0.5" velocity="2.0"/>
  </joint>

  <link name="arm_link_6">
    <!-- Tool frame t. Flange + camera body 25 x 25 x 18 mm on z_6 in
         [0, 0.018] (it ends 2 mm behind the lens), 0.020 kg:
         Ixx = Iyy = m (0.025^2 + 0.018^2) / 12, Izz = m (2 x 0.025^2) / 12. -->
    <inertial>
      <origin xyz="0 0 0.009" rpy="0 0 0"/>
      <mass value="0.020"/>
      <inertia ixx="1.5817e-06" ixy="0" ixz="0" iyy="1.5817e-06" iyz="0" izz="2.0833e-06"/>
    </inertial>
    <visual name="camera_body">
      <origin xyz="0 0 0.009" rpy="0 0 0"/>
      <geometry><box size="0.025 0.025 0.018"/></geometry>
      <material name="camera_black"/>
    </visual>
    <collision name="camera_body">
      <origin xyz="0 0 0.009" rpy="0 0 0"/>
      <geometry><box size="0.025 0.025 0.018"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_6" type="revolute">
    <!-- alpha_5 = pi/2, a_5 = 0, theta_6 = q6, d_6 = 0: origin Rot_x(pi/2). -->
    <parent link="arm_link_5"/>
    <child link="arm_link_6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-110 deg -->
    <limit lower="-1.9198621771937625" upper="1.9198621771937625" effort="0.5" velocity="2.0"/>
  </joint>

  <!-- Camera optical frame C: T^t_c = Trans_z(0.020), no rotation. -->
  <link name="camera_link"/>
  <joint name="camera_mount" type="fixed">
    <parent link="arm_link_6"/>
    <child link="camera_link"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
  </joint>

  <!-- ================================================================ -->
  <!-- One actuator per arm joint (Drake: SimpleTransmission ->           -->
  <!-- JointActuator; effort limit from the joint's <limit effort>).     -->
  <!-- Reflected inertia = rotor_inertia x gear_ratio^2 = 8e-4 kg m^2.   -->
  <!-- ================================================================ -->
  <transmission name="arm_transmission_1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_joint_1"/>
    <actuator name="arm_actuator_1">
      <drake:rotor_inertia value="2.0e-08"/>
      <drake:gear_ratio value="200.0"/>
    </actuator>
  </transmission>
  <transmission name="arm_transmission_2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_joint_2"/>
    <actuator name="arm_actuator_2">
      <drake:rotor_inertia value="2.0e-08"/>
      <drake:gear_ratio value="200.0"/>
    </actuator>
  </transmission>
  <transmission name="arm_transmission_3">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_joint_3"/>
    <actuator name="arm_actuator_3">
      <drake:rotor_inertia value="2.0e-08"/>
      <drake:gear_ratio value="200.0"/>
    </actuator>
  </transmission>
  <transmission name="arm_transmission_4">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_joint_4"/>
    <actuator name="arm_actuator_4">
      <drake:rotor_inertia value="2.0e-08"/>
      <drake:gear_ratio value="200.0"/>
    </actuator>
  </transmission>
  <transmission name="arm_transmission_5">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_joint_5"/>
    <actuator name="arm_actuator_5">
      <drake:rotor_inertia value="2.0e-08"/>
      <drake:gear_ratio value="200.0"/>
    </actuator>
  </transmission>
  <transmission name="arm_transmission_6">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_joint_6"/>
    <actuator name="arm_actuator_6">
      <drake:rotor_inertia value="2.0e-08"/>
      <drake:gear_ratio value="200.0"/>
    </actuator>
  </transmission>

  <!-- The UAM never collides with itself (the arm may sweep the legs'
       struts or the body box in extreme poses; joint limits are what the
       real arm relies on). Contact with the world is unaffected. -->
  <drake:collision_filter_group name="uam_self">
    <drake:member link="base_link"/>
    <drake:member link="rotor_0"/>
    <drake:member link="rotor_1"/>
    <drake:member link="rotor_2"/>
    <drake:member link="rotor_3"/>
    <drake:member link="arm_base"/>
    <drake:member link="arm_link_1"/>
    <drake:member link="arm_link_2"/>
    <drake:member link="arm_link_3"/>
    <drake:member link="arm_link_4"/>
    <drake:member link="arm_link_5"/>
    <drake:member link="arm_link_6"/>
    <drake:member link="camera_link"/>
    <drake:ignored_collision_filter_group name="uam_self"/>
  </drake:collision_filter_group>
</robot>
