<?xml version="1.0"?>
<robot name="dualarm">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.4" rpy="0 0 0" />
      <mass value="40" />
      <inertia ixx="2.66667" ixy="0" ixz="0" iyy="2.66667" iyz="0" izz="1.06667" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.4" rpy="0 0 0" />
      <geometry>
        <box size="0.4 0.4 0.8" />
      </geometry>
      <material name="base_link_color">
        <color rgba="0.5 0.5 0.55 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.4" rpy="0 0 0" />
      <geometry>
        <box size="0.4 0.4 0.8" />
      </geometry>
    </collision>
  </link>
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.175" rpy="0 0 0" />
      <mass value="10" />
      <inertia ixx="0.177083" ixy="0" ixz="0" iyy="0.135417" iyz="0" izz="0.108333" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.175" rpy="0 0 0" />
      <geometry>
        <box size="0.2 0.3 0.35" />
      </geometry>
      <material name="torso_color">
        <color rgba="0.5 0.5 0.55 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.175" rpy="0 0 0" />
      <geometry>
        <box size="0.2 0.3 0.35" />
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
      <origin xyz="0 0 -0.19" rpy="0 0 0" />
      <mass value="2" />
      <inertia ixx="0.00767917" ixy="0" ixz="0" iyy="0.00767917" iyz="0" izz="0.002025" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.19" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.2" />
      </geometry>
      <material name="left_shoulder_yaw_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.19" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.2" />
      </geometry>
    </collision>
  </link>
  <link name="left_elbow_link">
    <inertial>
      <origin xyz="0 0 -0.15" rpy="0 0 0" />
      <mass value="1.2" />
      <inertia ixx="0.00724" ixy="0" ixz="0" iyy="0.00724" iyz="0" izz="0.00096" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.15" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.26" />
      </geometry>
      <material name="left_elbow_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.15" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.26" />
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
      <origin xyz="0 0 -0.19" rpy="0 0 0" />
      <mass value="2" />
      <inertia ixx="0.00767917" ixy="0" ixz="0" iyy="0.00767917" iyz="0" izz="0.002025" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.19" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.2" />
      </geometry>
      <material name="right_shoulder_yaw_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.19" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.2" />
      </geometry>
    </collision>
  </link>
  <link name="right_elbow_link">
    <inertial>
      <origin xyz="0 0 -0.15" rpy="0 0 0" />
      <mass value="1.2" />
      <inertia ixx="0.00724" ixy="0" ixz="0" iyy="0.00724" iyz="0" izz="0.00096" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.15" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.26" />
      </geometry>
      <material name="right_elbow_link_color">
        <color rgba="0.3 0.3 0.35 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.15" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.26" />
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
  <joint name="torso_fixed" type="fixed">
    <parent link="base_link" />
    <child link="torso" />
    <origin xyz="0 0 0.8" rpy="0 0 0" />
  </joint>
  <joint name="head_camera_fixed" type="fixed">
    <parent link="torso" />
    <child link="head_camera" />
    <origin xyz="0.12 0 0.45" rpy="-2.1708 0 -1.5708" />
  </joint>
  <joint name="left_shoulder_pitch" type="revolute">
    <parent link="torso" />
    <child link="left_shoulder_pitch_link" />
    <origin xyz="0 0.22 0.32" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="2.5" effort="80" lower="-3.1" upper="1" />
  </joint>
  <joint name="left_shoulder_roll" type="revolute">
    <parent link="left_shoulder_pitch_link" />
    <child link="left_shoulder_roll_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="2.5" effort="80" lower="-0.35" upper="2.8" />
  </joint>
  <joint name="left_shoulder_yaw" type="revolute">
    <parent link="left_shoulder_roll_link" />
    <child link="left_shoulder_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="3" effort="40" lower="-2.8" upper="2.8" />
  </joint>
  <joint name="left_elbow" type="revolute">
    <parent link="left_shoulder_yaw_link" />
    <child link="left_elbow_link" />
    <origin xyz="0 0 -0.32" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="3" effort="40" lower="-2.6" upper="0.05" />
  </joint>
  <joint name="left_wrist_pitch" type="revolute">
    <parent link="left_elbow_link" />
    <child link="left_wrist_pitch_link" />
    <origin xyz="0 0 -0.3" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="4" effort="12" lower="-1.8" upper="1.8" />
  </joint>
  <joint name="left_wrist_yaw" type="revolute">
    <parent link="left_wrist_pitch_link" />
    <child link="left_wrist_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="4" effort="12" lower="-1.2" upper="1.2" />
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
    <origin xyz="0 -0.22 0.32" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="2.5" effort="80" lower="-3.1" upper="1" />
  </joint>
  <joint name="right_shoulder_roll" type="revolute">
    <parent link="right_shoulder_pitch_link" />
    <child link="right_shoulder_roll_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="2.5" effort="80" lower="-2.8" upper="0.35" />
  </joint>
  <joint name="right_shoulder_yaw" type="revolute">
    <parent link="right_shoulder_roll_link" />
    <child link="right_shoulder_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit velocity="3" effort="40" lower="-2.8" upper="2.8" />
  </joint>
  <joint name="right_elbow" type="revolute">
    <parent link="right_shoulder_yaw_link" />
    <child link="right_elbow_link" />
    <origin xyz="0 0 -0.32" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="3" effort="40" lower="-2.6" upper="0.05" />
  </joint>
  <joint name="right_wrist_pitch" type="revolute">
    <parent link="right_elbow_link" />
    <child link="right_wrist_pitch_link" />
    <origin xyz="0 0 -0.3" rpy="0 0 0" />
    <axis xyz="0 1 0" />
    <limit velocity="4" effort="12" lower="-1.8" upper="1.8" />
  </joint>
  <joint name="right_wrist_yaw" type="revolute">
    <parent link="right_wrist_pitch_link" />
    <child link="right_wrist_yaw_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="1 0 0" />
    <limit velocity="4" effort="12" lower="-1.2" upper="1.2" />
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
