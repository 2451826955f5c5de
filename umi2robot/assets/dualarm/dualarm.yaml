# DualArm: a fixed-base dual-arm robot with 6-DoF arms, written to prove that nothing in the
# toolkit hard-codes X2W. 14 controllable joints, no wheels, no head joints.
name: dualarm
urdf: dualarm.urdf
base: {type: fixed}
joints:
  - left_shoulder_pitch
  - left_shoulder_roll
  - left_shoulder_yaw
  - left_elbow
  - left_wrist_pitch
  - left_wrist_yaw
  - right_shoulder_pitch
  - right_shoulder_roll
  - right_shoulder_yaw
  - right_elbow
  - right_wrist_pitch
  - right_wrist_yaw
  - left_gripper
  - right_gripper
groups:
  left_arm: [left_shoulder_pitch, left_shoulder_roll, left_shoulder_yaw, left_elbow, left_wrist_pitch, left_wrist_yaw]
  right_arm: [right_shoulder_pitch, right_shoulder_roll, right_shoulder_yaw, right_elbow, right_wrist_pitch, right_wrist_yaw]
  grippers: [left_gripper, right_gripper]
tcp_frames: {left: left_tcp, right: right_tcp}
cameras: {head: head_camera, left_wrist: left_wrist_camera, right_wrist: right_wrist_camera}
grippers:
  left: {joint: left_gripper, aperture_range: [0.0, 0.09]}
  right: {joint: right_gripper, aperture_range: [0.0, 0.09]}
umi_tcp_to_robot_tcp: [0, 0, 0, 0, 0, 0, 1]
home:
  left_shoulder_pitch: -0.5
  left_shoulder_roll: 0.2
  left_elbow: -1.2
  left_wrist_pitch: 0.6
  right_shoulder_pitch: -0.5
  right_shoulder_roll: -0.2
  right_elbow: -1.2
  right_wrist_pitch: 0.6
collision_pairs:
  - [left_hand, torso]
  - [left_elbow_link, torso]
  - [right_hand, torso]
  - [right_elbow_link, torso]
  - [left_hand, base_link]
  - [right_hand, base_link]
  - [left_hand, right_hand]
  - [left_elbow_link, right_elbow_link]
action:
  - {kind: joint_position}
action_dim: 14
state:
  - {kind: joint_position}
  - {kind: joint_velocity}
  - {kind: ee_pose, side: left}
  - {kind: ee_pose, side: right}
state_dim: 42
