<?xml version="1.0"?>
<!--
  Petoi Bittle, written for tinydt from shared/bittle-facts.md (no public model file copied).
  Frame: x forward, y left, z up; SI units. The base_link origin is the centre of the four hip
  (shoulder) axes, at hip height. Primitive shapes only, so Foxglove can draw it.
  Masses: body 0.185 kg (frame, board, 4 shoulder servos, battery), thigh 0.006 kg, shank with its
  knee servo 0.016 kg: 0.273 kg in all, as weighed. Inertias are those of the uniform boxes drawn
  (m/12 (b^2 + c^2)), checked by a unit test in dt-sim.
  Joints in OpenCat order (indices 8..15): shoulders LF, RF, RB, LB, then knees LF, RF, RB, LB.
  Every joint turns positively about the body +y axis: at 0 the thigh hangs straight down and the
  shank points straight forward; thigh > 0 swings the foot backward; knee > 0 turns the shank tip
  down. "balance" is all eight at +30 deg, which puts the hips 0.087 m above the floor.
  Limits are the collision-free ranges measured on hardware; effort and velocity are the P1S servo
  (0.29 N m stall, about 4.2 rad/s trackable).
-->
<robot name="bittle">
  <material name="body_grey"><color rgba="0.35 0.36 0.40 1"/></material>
  <material name="leg_blue"><color rgba="0.20 0.45 0.80 1"/></material>
  <material name="servo_black"><color rgba="0.10 0.10 0.10 1"/></material>
  <material name="toe_orange"><color rgba="0.95 0.55 0.15 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.012" rpy="0 0 0"/>
      <mass value="0.185"/>
      <inertia ixx="1.3063e-04" ixy="0" ixz="0" iyy="2.5989e-04" iyz="0" izz="3.6804e-04"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.012" rpy="0 0 0"/>
      <geometry><box size="0.127 0.088 0.027"/></geometry>
      <material name="body_grey"/>
    </visual>
    <visual>
      <origin xyz="0.074 0 0.030" rpy="0 0 0"/>
      <geometry><box size="0.025 0.040 0.030"/></geometry>
      <material name="body_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.012" rpy="0 0 0"/>
      <geometry><box size="0.127 0.088 0.027"/></geometry>
    </collision>
  </link>

  <!-- left front leg -->
  <link name="lf_thigh">
    <inertial>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <mass value="0.006"/>
      <inertia ixx="1.0760e-06" ixy="0" ixz="0" iyy="1.1080e-06" iyz="0" izz="6.8000e-08"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
    </collision>
  </link>
  <link name="lf_shank">
    <inertial>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <mass value="0.016"/>
      <inertia ixx="2.1867e-07" ixy="0" ixz="0" iyy="2.4853e-06" iyz="0" izz="2.4373e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.007" length="0.012"/></geometry>
      <material name="servo_black"/>
    </visual>
    <visual>
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
      <material name="toe_orange"/>
    </visual>
    <collision>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
    </collision>
    <collision name="toe">
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
    </collision>
  </link>

  <!-- right front leg -->
  <link name="rf_thigh">
    <inertial>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <mass value="0.006"/>
      <inertia ixx="1.0760e-06" ixy="0" ixz="0" iyy="1.1080e-06" iyz="0" izz="6.8000e-08"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
    </collision>
  </link>
  <link name="rf_shank">
    <inertial>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <mass value="0.016"/>
      <inertia ixx="2.1867e-07" ixy="0" ixz="0" iyy="2.4853e-06" iyz="0" izz="2.4373e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.007" length="0.012"/></geometry>
      <material name="servo_black"/>
    </visual>
    <visual>
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
      <material name="toe_orange"/>
    </visual>
    <collision>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
    </collision>
    <collision name="toe">
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
    </collision>
  </link>

  <!-- right back leg -->
  <link name="rb_thigh">
    <inertial>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <mass value="0.006"/>
      <inertia ixx="1.0760e-06" ixy="0" ixz="0" iyy="1.1080e-06" iyz="0" izz="6.8000e-08"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
    </collision>
  </link>
  <link name="rb_shank">
    <inertial>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <mass value="0.016"/>
      <inertia ixx="2.1867e-07" ixy="0" ixz="0" iyy="2.4853e-06" iyz="0" izz="2.4373e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.007" length="0.012"/></geometry>
      <material name="servo_black"/>
    </visual>
    <visual>
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
      <material name="toe_orange"/>
    </visual>
    <collision>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
    </collision>
    <collision name="toe">
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
    </collision>
  </link>

  <!-- left back leg -->
  <link name="lb_thigh">
    <inertial>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <mass value="0.006"/>
      <inertia ixx="1.0760e-06" ixy="0" ixz="0" iyy="1.1080e-06" iyz="0" izz="6.8000e-08"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.023" rpy="0 0 0"/>
      <geometry><box size="0.010 0.006 0.046"/></geometry>
    </collision>
  </link>
  <link name="lb_shank">
    <inertial>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <mass value="0.016"/>
      <inertia ixx="2.1867e-07" ixy="0" ixz="0" iyy="2.4853e-06" iyz="0" izz="2.4373e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
      <material name="leg_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.007" length="0.012"/></geometry>
      <material name="servo_black"/>
    </visual>
    <visual>
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
      <material name="toe_orange"/>
    </visual>
    <collision>
      <origin xyz="0.019 0 0" rpy="0 0 0"/>
      <geometry><box size="0.042 0.008 0.010"/></geometry>
    </collision>
    <collision name="toe">
      <origin xyz="0.0484 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.005"/></geometry>
    </collision>
  </link>

  <joint name="lf_shoulder_joint" type="revolute">
    <parent link="base_link"/>
    <child link="lf_thigh"/>
    <origin xyz="0.0525 0.0485 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1817" upper="1.2217" effort="0.29" velocity="4.2"/>
  </joint>

  <joint name="rf_shoulder_joint" type="revolute">
    <parent link="base_link"/>
    <child link="rf_thigh"/>
    <origin xyz="0.0525 -0.0485 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1817" upper="1.2217" effort="0.29" velocity="4.2"/>
  </joint>

  <joint name="rb_shoulder_joint" type="revolute">
    <parent link="base_link"/>
    <child link="rb_thigh"/>
    <origin xyz="-0.0525 -0.0485 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.6109" upper="2.1817" effort="0.29" velocity="4.2"/>
  </joint>

  <joint name="lb_shoulder_joint" type="revolute">
    <parent link="base_link"/>
    <child link="lb_thigh"/>
    <origin xyz="-0.0525 0.0485 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.6109" upper="2.1817" effort="0.29" velocity="4.2"/>
  </joint>

  <joint name="lf_knee_joint" type="revolute">
    <parent link="lf_thigh"/>
    <child link="lf_shank"/>
    <origin xyz="0 0 -0.046" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0472" upper="2.1817" effort="0.29" velocity="4.2"/>
  </joint>

  <joint name="rf_knee_joint" type="revolute">
    <parent link="rf_thigh"/>
    <child link="rf_shank"/>
    <origin xyz="0 0 -0.046" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0472" upper="2.1817" effort="0.29" velocity="4.2"/>
  </joint>

  <joint name="rb_knee_joint" type="revolute">
    <parent link="rb_thigh"/>
    <child link="rb_shank"/>
    <origin xyz="0 0 -0.046" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7854" upper="2.1817" effort="0.29" velocity="4.2"/>
  </joint>

  <joint name="lb_knee_joint" type="revolute">
    <parent link="lb_thigh"/>
    <child link="lb_shank"/>
    <origin xyz="0 0 -0.046" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7854" upper="2.1817" effort="0.29" velocity="4.2"/>
  </joint>
</robot>
