<?xml version="1.0"?>
<robot name="x2w">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.19" rpy="0 0 0" />
      <mass value="35" />
      <inertia ixx="0.779042" ixy="0" ixz="0" iyy="0.779042" iyz="0" izz="1.27575" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.19" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.27" length="0.22" />
      </geometry>
      <material name="base_link_color">
        <color rgba="0.85 0.85 0.88 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.19" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.27" length="0.22" />
      </geometry>
    </collision>
  </link>
  <link name="wheel_0_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="1.2" />
      <inertia ixx="0.00216" ixy="0" ixz="5.863e-20" iyy="0.0012025" iyz="0" izz="0.0012025" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5708 0" />
      <geometry>
        <cylinder radius="0.06" length="0.035" />
      </geometry>
      <material name="wheel_0_link_color">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5708 0" />
      <geometry>
        <cylinder radius="0.06" length="0.035" />
      </geometry>
    </collision>
  </link>
  <link name="wheel_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="1.2" />
      <inertia ixx="0.00216" ixy="0" ixz="5.863e-20" iyy="0.0012025" iyz="0" izz="0.0012025" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5708 0" />
      <geometry>
        <cylinder radius="0.06" length="0.035" />
      </geometry>
      <material name="wheel_1_link_color">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5708 0" />
      <geometry>
        <cylinder radius="0.06" length="0.035" />
      </geometry>
    </collision>
  </link>
  <link name="wheel_2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="1.2" />
      <inertia ixx="0.00216" ixy="0" ixz="5.863e-20" iyy="0.0012025" iyz="0" izz="0.0012025" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5708 0" />
      <geometry>
        <cylinder radius="0.06" length="0.035" />
      </geometry>
      <material name="wheel_2_link_color">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5708 0" />
      <geometry>
        <cylinder radius="0.06" length="0.035" />
      </geometry>
    </collision>
  </link>
  <link name="waist_yaw_link">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0" />
      <mass value="3" />
      <inertia ixx="0.011425" ixy="0" ixz="0" iyy="0.011425" iyz="0" izz="0.0216" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.025" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.12" length="0.05" />
      </geometry>
      <material name="waist_yaw_link_color">
        <color rgba="0.7 0.7 0.7 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.025" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.12" length="0.05" />
      </geometry>
    </collision>
  </link>
  <link name="lower_torso">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0" />
      <mass value="8" />
      <inertia ixx="0.151733" ixy="0" ixz="0" iyy="0.128267" iyz="0" izz="0.0666667" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0" />
      <geometry>
        <box size="0.18 0.26 0.4" />
      </geometry>
      <material name="lower_torso_color">
        <color rgba="0.85 0.85 0.88 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.2" rpy="0 0 0" />
      <geometry>
        <box size="0.18 0.26 0.4" />
      </geometry>
    </collision>
  </link>
  <link name="upper_torso_pitch_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="1" />
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.05" />
      </geometry>
      <material name="upper_torso_pitch_link_color">
        <color rgba="0.7 0.7 0.7 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.05" />
      </geometry>
    </collision>
  </link>
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.23" rpy="0 0 0" />
      <mass value="12" />
      <inertia ixx="0.116" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.0808" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.23" rpy="0 0 0" />
      <geometry>
        <box size="0.18 0.22 0.26" />
      </geometry>
      <material name="torso_color">
        <color rgba="0.85 0.85 0.88 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.23" rpy="0 0 0" />
      <geometry>
        <box size="0.18 0.22 0.26" />
      </geometry>
    </collision>
  </link>
  <link name="head_yaw_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0" />
      <mass value="0.5" />
      <inertia ixx="0.000379167" ixy="0" ixz="0" iyy="0.000379167" iyz="0" izz="0.000225" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.03" length="0.08" />
      </geometry>
      <material name="head_yaw_link_color">
        <color rgba="0.7 0.7 0.7 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.03" length="0.08" />
      </geometry>
    </collision>
  </link>
  <link name="head">
    <inertial>
      <origin xyz="0.02 0 0.06" rpy="0 0 0" />
      <mass value="2" />
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008" />
    </inertial>
    <visual>
      <origin xyz="0.02 0 0.06" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.1" />
      </geometry>
      <material name="head_color">
        <color rgba="0.2 0.2 0.25 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0.02 0 0.06" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.1" />
      </geometry>
    </collision>
  </link>
  <link name="head_camera" />
  <link name="left_shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="left_shoulder_pitch_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="left_shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="left_shoulder_roll_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="left_shoulder_yaw_link">
    <inertial>
      <origin xyz="0 0 -0.18" rpy="0 0 0" />
      <mass value="2" />
      <inertia ixx="0.0064125" ixy="0" ixz="0" iyy="0.0064125" iyz="0" izz="0.002025" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.18" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.18" />
      </geometry>
      <material name="left_shoulder_yaw_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.18" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.18" />
      </geometry>
    </collision>
  </link>
  <link name="left_elbow_link">
    <inertial>
      <origin xyz="0 0 -0.054" rpy="0 0 0" />
      <mass value="1.2" />
      <inertia ixx="0.0009424" ixy="0" ixz="0" iyy="0.0009424" iyz="0" izz="0.00096" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.054" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.068" />
      </geometry>
      <material name="left_elbow_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.054" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.068" />
      </geometry>
    </collision>
  </link>
  <link name="left_wrist_roll_link">
    <inertial>
      <origin xyz="0 0 -0.081" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.00123727" ixy="0" ixz="0" iyy="0.00123727" iyz="0" izz="0.00049" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.081" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.035" length="0.122" />
      </geometry>
      <material name="left_wrist_roll_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.081" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.035" length="0.122" />
      </geometry>
    </collision>
  </link>
  <link name="left_wrist_pitch_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="left_wrist_pitch_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="left_wrist_yaw_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="left_wrist_yaw_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="left_hand">
    <inertial>
      <origin xyz="0 0 -0.055" rpy="0 0 0" />
      <mass value="0.6" />
      <inertia ixx="0.000905" ixy="0" ixz="0" iyy="0.00053" iyz="0" izz="0.000625" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.055" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.1 0.09" />
      </geometry>
      <material name="left_hand_color">
        <color rgba="0.15 0.15 0.15 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.055" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.1 0.09" />
      </geometry>
    </collision>
  </link>
  <link name="left_finger">
    <inertial>
      <origin xyz="0 0 -0.035" rpy="0 0 0" />
      <mass value="0.05" />
      <inertia ixx="2.10167e-05" ixy="0" ixz="0" iyy="2.20833e-05" iyz="0" izz="2.26667e-06" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.035" rpy="0 0 0" />
      <geometry>
        <box size="0.02 0.012 0.07" />
      </geometry>
      <material name="left_finger_color">
        <color rgba="0.8 0.5 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.035" rpy="0 0 0" />
      <geometry>
        <box size="0.02 0.012 0.07" />
      </geometry>
    </collision>
  </link>
  <link name="left_wrist_camera" />
  <link name="left_tcp" />
  <link name="right_shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="right_shoulder_pitch_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="right_shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="right_shoulder_roll_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="right_shoulder_yaw_link">
    <inertial>
      <origin xyz="0 0 -0.18" rpy="0 0 0" />
      <mass value="2" />
      <inertia ixx="0.0064125" ixy="0" ixz="0" iyy="0.0064125" iyz="0" izz="0.002025" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.18" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.18" />
      </geometry>
      <material name="right_shoulder_yaw_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.18" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.18" />
      </geometry>
    </collision>
  </link>
  <link name="right_elbow_link">
    <inertial>
      <origin xyz="0 0 -0.054" rpy="0 0 0" />
      <mass value="1.2" />
      <inertia ixx="0.0009424" ixy="0" ixz="0" iyy="0.0009424" iyz="0" izz="0.00096" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.054" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.068" />
      </geometry>
      <material name="right_elbow_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.054" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.068" />
      </geometry>
    </collision>
  </link>
  <link name="right_wrist_roll_link">
    <inertial>
      <origin xyz="0 0 -0.081" rpy="0 0 0" />
      <mass value="0.8" />
      <inertia ixx="0.00123727" ixy="0" ixz="0" iyy="0.00123727" iyz="0" izz="0.00049" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.081" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.035" length="0.122" />
      </geometry>
      <material name="right_wrist_roll_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.081" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.035" length="0.122" />
      </geometry>
    </collision>
  </link>
  <link name="right_wrist_pitch_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="right_wrist_pitch_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="right_wrist_yaw_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000108" ixy="0" ixz="0" iyy="0.000108" iyz="0" izz="0.000108" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
      <material name="right_wrist_yaw_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <sphere radius="0.03" />
      </geometry>
    </collision>
  </link>
  <link name="right_hand">
    <inertial>
      <origin xyz="0 0 -0.055" rpy="0 0 0" />
      <mass value="0.6" />
      <inertia ixx="0.000905" ixy="0" ixz="0" iyy="0.00053" iyz="0" izz="0.000625" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.055" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.1 0.09" />
      </geometry>
      <material name="right_hand_color">
        <color rgba="0.15 0.15 0.15 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.055" rpy="0 0 0" />
      <geometry>
        <box size="0.05 0.1 0.09" />
      </geometry>
    </collision>
  </link>
  <link name="right_finger">
    <inertial>
      <origin xyz="0 0 -0.035" rpy="0 0 0" />
      <mass value="0.05" />
      <inertia ixx="2.10167e-05" ixy="0" ixz="0" iyy="2.20833e-05" iyz="0" izz="2.26667e-06" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.035" rpy="0 0 0" />
      <geometry>
        <box size="0.02 0.012 0.07" />
      </geometry>
      <material name="right_finger_color">
        <color rgba="0.8 0.5 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.035" rpy="0 0 0" />
      <geometry>
        <box size="0.02 0.012 0.07" />
      </geometry>
    </collision>
  </link>
  <link name="right_wrist_camera" />
  <link name="right_tcp" />
  <joint name="wheel_0" type="continuous">
    <parent link="base_link" />
    <child link="wheel_0_link" />
    <origin xyz="1.34711e-17 0.22 0.06" rpy="0 0 1.5708" />
    <axis xyz="1 0 0" />
    <limit velocity="25" effort="20" />
  </joint>
  <joint name="wheel_1" type="continuous">
    <parent link="base_link" />
    <child link="wheel_1_link" />
    <origin xyz="-0.190526 -0.11 0.06" rpy="0 0 3.66519" />
    <axis xyz="1 0 0" />
    <limit velocity="25" effort="20" />
  </joint>
  <joint name="wheel_2" type="continuous">
    <parent link="base_link" />
    <child link="wheel_2_link" />
    <origin xyz="0.190526 -0.11 0.06" rpy="0 0 5.75959" />
    <axis xyz="1 0 0" />
    <limit velocity="25" effort="20" />
  </joint>
  <joint name="waist_yaw" type="revolute">
    <parent link="base_link" />
    <child link="waist_yaw_link" />
    <origin xyz="0 0 0.3" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="1.5" effort="150" lower="-2.6" upper="2.6" />
  </joint>
  <joint name="waist_pitch_lower" type="revolute">
    <parent link="waist_yaw_link" />
    <child link="lower_torso" />
    <origin xyz="0 0 0.05" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="1.5" effort="200" lower="-0.3" upper="1.4" />
  </joint>
  <joint name="waist_pitch_upper" type="revolute">
    <parent link="lower_torso" />
    <child link="upper_torso_pitch_link" />
    <origin xyz="0 0 0.4" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="1.5" effort="150" lower="-1.5" upper="1.2" />
  </joint>
  <joint name="waist_roll" type="revolute">
    <parent link="upper_torso_pitch_link" />
    <child link="torso" />
    <origin xyz="0 0 0.05" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="1.5" effort="100" lower="-0.5" upper="0.5" />
  </joint>
  <joint name="head_yaw" type="revolute">
    <parent link="torso" />
    <child link="head_yaw_link" />
    <origin xyz="0 0 0.42" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="3" effort="10" lower="-1.6" upper="1.6" />
  </joint>
  <joint name="head_pitch" type="revolute">
    <parent link="head_yaw_link" />
    <child link="head" />
    <origin xyz="0 0 0.08" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="3" effort="10" lower="-0.5" upper="1.2" />
  </joint>
  <joint name="head_camera_fixed" type="fixed">
    <parent link="head" />
    <child link="head_camera" />
    <origin xyz="0.11 0 0.06" rpy="-1.5708 0 -1.5708" />
  </joint>
  <joint name="left_shoulder_pitch" type="revolute">
    <parent link="torso" />
    <child link="left_shoulder_pitch_link" />
    <origin xyz="0 0.23 0.35" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="3" effort="60" lower="-3.1" upper="1" />
  </joint>
  <joint name="left_shoulder_roll" type="revolute">
    <parent link="left_shoulder_pitch_link" />
    <child link="left_shoulder_roll_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="3" effort="60" lower="-0.35" upper="2.8" />
  </joint>
  <joint name="left_shoulder_yaw" type="revolute">
    <parent link="left_shoulder_roll_link" />
    <child link="left_shoulder_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="3.5" effort="30" lower="-2.8" upper="2.8" />
  </joint>
  <joint name="left_elbow" type="revolute">
    <parent link="left_shoulder_yaw_link" />
    <child link="left_elbow_link" />
    <origin xyz="0 0 -0.3" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="3.5" effort="40" lower="-2.6" upper="0.05" />
  </joint>
  <joint name="left_wrist_roll" type="revolute">
    <parent link="left_elbow_link" />
    <child link="left_wrist_roll_link" />
    <origin xyz="0 0 -0.108" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="4" effort="12" lower="-2.9" upper="2.9" />
  </joint>
  <joint name="left_wrist_pitch" type="revolute">
    <parent link="left_wrist_roll_link" />
    <child link="left_wrist_pitch_link" />
    <origin xyz="0 0 -0.162" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="4" effort="12" lower="-1.6" upper="1.6" />
  </joint>
  <joint name="left_wrist_yaw" type="revolute">
    <parent link="left_wrist_pitch_link" />
    <child link="left_wrist_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="4" effort="12" lower="-1" upper="1" />
  </joint>
  <joint name="left_hand_fixed" type="fixed">
    <parent link="left_wrist_yaw_link" />
    <child link="left_hand" />
    <origin xyz="0 0 0" rpy="0 0 0" />
  </joint>
  <joint name="left_gripper" type="prismatic">
    <parent link="left_hand" />
    <child link="left_finger" />
    <origin xyz="0 0 -0.1" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="0.2" effort="60" lower="0" upper="0.045" />
  </joint>
  <joint name="left_wrist_camera_fixed" type="fixed">
    <parent link="left_hand" />
    <child link="left_wrist_camera" />
    <origin xyz="0.086 0 0.05965" rpy="3.14159 0 -1.5708" />
  </joint>
  <joint name="left_tcp_fixed" type="fixed">
    <parent link="left_hand" />
    <child link="left_tcp" />
    <origin xyz="0 0 -0.16" rpy="3.14159 0 -1.5708" />
  </joint>
  <joint name="right_shoulder_pitch" type="revolute">
    <parent link="torso" />
    <child link="right_shoulder_pitch_link" />
    <origin xyz="0 -0.23 0.35" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="3" effort="60" lower="-3.1" upper="1" />
  </joint>
  <joint name="right_shoulder_roll" type="revolute">
    <parent link="right_shoulder_pitch_link" />
    <child link="right_shoulder_roll_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="3" effort="60" lower="-2.8" upper="0.35" />
  </joint>
  <joint name="right_shoulder_yaw" type="revolute">
    <parent link="right_shoulder_roll_link" />
    <child link="right_shoulder_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="3.5" effort="30" lower="-2.8" upper="2.8" />
  </joint>
  <joint name="right_elbow" type="revolute">
    <parent link="right_shoulder_yaw_link" />
    <child link="right_elbow_link" />
    <origin xyz="0 0 -0.3" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="3.5" effort="40" lower="-2.6" upper="0.05" />
  </joint>
  <joint name="right_wrist_roll" type="revolute">
    <parent link="right_elbow_link" />
    <child link="right_wrist_roll_link" />
    <origin xyz="0 0 -0.108" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="4" effort="12" lower="-2.9" upper="2.9" />
  </joint>
  <joint name="right_wrist_pitch" type="revolute">
    <parent link="right_wrist_roll_link" />
    <child link="right_wrist_pitch_link" />
    <origin xyz="0 0 -0.162" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="4" effort="12" lower="-1.6" upper="1.6" />
  </joint>
  <joint name="right_wrist_yaw" type="revolute">
    <parent link="right_wrist_pitch_link" />
    <child link="right_wrist_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="4" effort="12" lower="-1" upper="1" />
  </joint>
  <joint name="right_hand_fixed" type="fixed">
    <parent link="right_wrist_yaw_link" />
    <child link="right_hand" />
    <origin xyz="0 0 0" rpy="0 0 0" />
  </joint>
  <joint name="right_gripper" type="prismatic">
    <parent link="right_hand" />
    <child link="right_finger" />
    <origin xyz="0 0 -0.1" rpy="0 0 0" />
    <axis xyz="0 -1 0" />
    <limit velocity="0.2" effort="60" lower="0" upper="0.045" />
  </joint>
  <joint name="right_wrist_camera_fixed" type="fixed">
    <parent link="right_hand" />
    <child link="right_wrist_camera" />
    <origin xyz="0.086 0 0.05965" rpy="3.14159 0 -1.5708" />
  </joint>
  <joint name="right_tcp_fixed" type="fixed">
    <parent link="right_hand" />
    <child link="right_tcp" />
    <origin xyz="0 0 -0.16" rpy="3.14159 0 -1.5708" />
  </joint>
</robot>
