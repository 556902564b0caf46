<?xml version="1.0"?>
<robot name="mavp_mobile_manipulator">
  <link name="base_link">
    <inertial>
      <mass value="40" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.185" rpy="0 0 0" />
      <geometry>
        <box size="0.56 0.46 0.25" />
      </geometry>
      <material name="base_link_c2">
        <color rgba="0.25 0.27 0.3 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="0.2 0.2 0.06" rpy="1.570796327 0 0" />
      <geometry>
        <cylinder radius="0.06" length="0.05" />
      </geometry>
      <material name="base_link_c3">
        <color rgba="0.05 0.05 0.05 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="0.2 -0.2 0.06" rpy="1.570796327 0 0" />
      <geometry>
        <cylinder radius="0.06" length="0.05" />
      </geometry>
      <material name="base_link_c4">
        <color rgba="0.05 0.05 0.05 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="-0.2 0.2 0.06" rpy="1.570796327 0 0" />
      <geometry>
        <cylinder radius="0.06" length="0.05" />
      </geometry>
      <material name="base_link_c5">
        <color rgba="0.05 0.05 0.05 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="-0.2 -0.2 0.06" rpy="1.570796327 0 0" />
      <geometry>
        <cylinder radius="0.06" length="0.05" />
      </geometry>
      <material name="base_link_c6">
        <color rgba="0.05 0.05 0.05 1" />
      </material>
    </visual>
  </link>
  <link name="torso_lift_link">
    <inertial>
      <mass value="5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.25" rpy="0 0 0" />
      <geometry>
        <box size="0.16 0.16 0.5" />
      </geometry>
      <material name="torso_lift_link_c2">
        <color rgba="0.3 0.3 0.33 1" />
      </material>
    </visual>
  </link>
  <joint name="torso_lift" type="prismatic">
    <parent link="base_link" />
    <child link="torso_lift_link" />
    <origin xyz="-0.05 0 0.31" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="0" upper="0.3" effort="100" velocity="2" />
  </joint>
  <link name="torso_link">
    <inertial>
      <mass value="5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0.04 0 0.56" rpy="0 0 0" />
      <geometry>
        <box size="0.18 0.5 0.1" />
      </geometry>
      <material name="torso_link_c2">
        <color rgba="0.9 0.45 0.1 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="0.06 0 0.73" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.035" length="0.26" />
      </geometry>
      <material name="torso_link_c3">
        <color rgba="0.2 0.2 0.2 1" />
      </material>
    </visual>
  </link>
  <joint name="torso_yaw" type="revolute">
    <parent link="torso_lift_link" />
    <child link="torso_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5" upper="1.5" effort="100" velocity="2" />
  </joint>
  <link name="head_link">
    <inertial>
      <mass value="0.5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.18 0.08" />
      </geometry>
      <material name="head_link_c2">
        <color rgba="0.12 0.12 0.14 1" />
      </material>
    </visual>
  </link>
  <joint name="head_fixed" type="fixed">
    <parent link="torso_link" />
    <child link="head_link" />
    <origin xyz="0.1 0 0.9" rpy="0 0.7330382858 0" />
  </joint>
  <link name="left_link1">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.055" />
      </geometry>
      <material name="left_link1_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
  </link>
  <joint name="left_j1" type="revolute">
    <parent link="torso_link" />
    <child link="left_link1" />
    <origin xyz="0.08 0.21 0.56" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-3" upper="1.6" effort="100" velocity="2" />
  </joint>
  <link name="left_link2">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.07" />
      </geometry>
      <material name="left_link2_c2">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="left_j2" type="revolute">
    <parent link="left_link1" />
    <child link="left_link2" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit lower="-1.6" upper="1.6" effort="100" velocity="2" />
  </joint>
  <link name="left_link3">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.13" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.042" length="0.26" />
      </geometry>
      <material name="left_link3_c2">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="left_j3" type="revolute">
    <parent link="left_link2" />
    <child link="left_link3" />
    <origin xyz="0 0 -0.06" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9" upper="2.9" effort="100" velocity="2" />
  </joint>
  <link name="left_link4">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.048" />
      </geometry>
      <material name="left_link4_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.038" length="0.08" />
      </geometry>
      <material name="left_link4_c3">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="left_j4" type="revolute">
    <parent link="left_link3" />
    <child link="left_link4" />
    <origin xyz="0 0 -0.26" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-2.6" upper="0.1" effort="100" velocity="2" />
  </joint>
  <link name="left_link5">
    <inertial>
      <mass value="0.5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.11" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.036" length="0.22" />
      </geometry>
      <material name="left_link5_c2">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="left_j5" type="revolute">
    <parent link="left_link4" />
    <child link="left_link5" />
    <origin xyz="0 0 -0.08" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9" upper="2.9" effort="100" velocity="2" />
  </joint>
  <link name="left_link6">
    <inertial>
      <mass value="0.5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.038" />
      </geometry>
      <material name="left_link6_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
  </link>
  <joint name="left_j6" type="revolute">
    <parent link="left_link5" />
    <child link="left_link6" />
    <origin xyz="0 0 -0.22" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-2.6" upper="2.6" effort="100" velocity="2" />
  </joint>
  <link name="left_link7">
    <inertial>
      <mass value="0.5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.034" length="0.04" />
      </geometry>
      <material name="left_link7_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="0 0 -0.052" rpy="0 0 0" />
      <geometry>
        <box size="0.06 0.11 0.024" />
      </geometry>
      <material name="left_link7_c3">
        <color rgba="0.2 0.2 0.22 1" />
      </material>
    </visual>
  </link>
  <joint name="left_j7" type="revolute">
    <parent link="left_link6" />
    <child link="left_link7" />
    <origin xyz="0 0 -0.04" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9" upper="2.9" effort="100" velocity="2" />
  </joint>
  <link name="left_finger_a">
    <inertial>
      <mass value="0.05" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0" />
      <geometry>
        <box size="0.024 0.012 0.07" />
      </geometry>
      <material name="left_finger_a_c2">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
  </link>
  <joint name="left_finger_a_joint" type="prismatic">
    <parent link="left_link7" />
    <child link="left_finger_a" />
    <origin xyz="0 0.048 -0.064" rpy="0 0 0" />
    <axis xyz="0 -1 0" />
    <limit lower="0" upper="0.04" effort="100" velocity="2" />
  </joint>
  <link name="left_finger_b">
    <inertial>
      <mass value="0.05" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0" />
      <geometry>
        <box size="0.024 0.012 0.07" />
      </geometry>
      <material name="left_finger_b_c2">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
  </link>
  <joint name="left_finger_b_joint" type="prismatic">
    <parent link="left_link7" />
    <child link="left_finger_b" />
    <origin xyz="0 -0.048 -0.064" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="0" upper="0.04" effort="100" velocity="2" />
  </joint>
  <link name="right_link1">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.055" />
      </geometry>
      <material name="right_link1_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
  </link>
  <joint name="right_j1" type="revolute">
    <parent link="torso_link" />
    <child link="right_link1" />
    <origin xyz="0.08 -0.21 0.56" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-3" upper="1.6" effort="100" velocity="2" />
  </joint>
  <link name="right_link2">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.07" />
      </geometry>
      <material name="right_link2_c2">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="right_j2" type="revolute">
    <parent link="right_link1" />
    <child link="right_link2" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit lower="-1.6" upper="1.6" effort="100" velocity="2" />
  </joint>
  <link name="right_link3">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.13" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.042" length="0.26" />
      </geometry>
      <material name="right_link3_c2">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="right_j3" type="revolute">
    <parent link="right_link2" />
    <child link="right_link3" />
    <origin xyz="0 0 -0.06" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9" upper="2.9" effort="100" velocity="2" />
  </joint>
  <link name="right_link4">
    <inertial>
      <mass value="1" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.048" />
      </geometry>
      <material name="right_link4_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.038" length="0.08" />
      </geometry>
      <material name="right_link4_c3">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="right_j4" type="revolute">
    <parent link="right_link3" />
    <child link="right_link4" />
    <origin xyz="0 0 -0.26" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-2.6" upper="0.1" effort="100" velocity="2" />
  </joint>
  <link name="right_link5">
    <inertial>
      <mass value="0.5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.11" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.036" length="0.22" />
      </geometry>
      <material name="right_link5_c2">
        <color rgba="0.85 0.87 0.9 1" />
      </material>
    </visual>
  </link>
  <joint name="right_j5" type="revolute">
    <parent link="right_link4" />
    <child link="right_link5" />
    <origin xyz="0 0 -0.08" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9" upper="2.9" effort="100" velocity="2" />
  </joint>
  <link name="right_link6">
    <inertial>
      <mass value="0.5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.038" />
      </geometry>
      <material name="right_link6_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
  </link>
  <joint name="right_j6" type="revolute">
    <parent link="right_link5" />
    <child link="right_link6" />
    <origin xyz="0 0 -0.22" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="-2.6" upper="2.6" effort="100" velocity="2" />
  </joint>
  <link name="right_link7">
    <inertial>
      <mass value="0.5" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.034" length="0.04" />
      </geometry>
      <material name="right_link7_c2">
        <color rgba="0.15 0.15 0.17 1" />
      </material>
    </visual>
    <visual>
      <origin xyz="0 0 -0.052" rpy="0 0 0" />
      <geometry>
        <box size="0.06 0.11 0.024" />
      </geometry>
      <material name="right_link7_c3">
        <color rgba="0.2 0.2 0.22 1" />
      </material>
    </visual>
  </link>
  <joint name="right_j7" type="revolute">
    <parent link="right_link6" />
    <child link="right_link7" />
    <origin xyz="0 0 -0.04" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9" upper="2.9" effort="100" velocity="2" />
  </joint>
  <link name="right_finger_a">
    <inertial>
      <mass value="0.05" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0" />
      <geometry>
        <box size="0.024 0.012 0.07" />
      </geometry>
      <material name="right_finger_a_c2">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
  </link>
  <joint name="right_finger_a_joint" type="prismatic">
    <parent link="right_link7" />
    <child link="right_finger_a" />
    <origin xyz="0 0.048 -0.064" rpy="0 0 0" />
    <axis xyz="0 -1 0" />
    <limit lower="0" upper="0.04" effort="100" velocity="2" />
  </joint>
  <link name="right_finger_b">
    <inertial>
      <mass value="0.05" />
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0" />
      <geometry>
        <box size="0.024 0.012 0.07" />
      </geometry>
      <material name="right_finger_b_c2">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
  </link>
  <joint name="right_finger_b_joint" type="prismatic">
    <parent link="right_link7" />
    <child link="right_finger_b" />
    <origin xyz="0 -0.048 -0.064" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit lower="0" upper="0.04" effort="100" velocity="2" />
  </joint>
</robot>
