# X2W embodiment: the XR-2 paper's mobile bimanual robot (model written by this project, see
# umi2robot/assets/build_robots.py). Names and order here define every action/state vector.
name: x2w
urdf: x2w.urdf
base:
  type: omni3
  wheel_radius: 0.06
  base_radius: 0.22
  wheel_angles: [1.5707963267948966, 3.6651914291880923, 5.759586531581287]  # pi/2 + k 2pi/3
joints:  # the 22 controllable joints, in action/state order
  - waist_yaw
  - waist_pitch_lower
  - waist_pitch_upper
  - waist_roll
  - head_yaw
  - head_pitch
  - left_shoulder_pitch
  - left_shoulder_roll
  - left_shoulder_yaw
  - left_elbow
  - left_wrist_roll
  - left_wrist_pitch
  - left_wrist_yaw
  - left_gripper
  - right_shoulder_pitch
  - right_shoulder_roll
  - right_shoulder_yaw
  - right_elbow
  - right_wrist_roll
  - right_wrist_pitch
  - right_wrist_yaw
  - right_gripper
wheels: [wheel_0, wheel_1, wheel_2]
groups:  # used for per-group regularisation and per-group evaluation
  waist: [waist_yaw, waist_pitch_lower, waist_pitch_upper, waist_roll]
  head: [head_yaw, head_pitch]
  left_arm: [left_shoulder_pitch, left_shoulder_roll, left_shoulder_yaw, left_elbow, left_wrist_roll, left_wrist_pitch, left_wrist_yaw]
  right_arm: [right_shoulder_pitch, right_shoulder_roll, right_shoulder_yaw, right_elbow, right_wrist_roll, right_wrist_pitch, right_wrist_yaw]
  grippers: [left_gripper, right_gripper]
  wheels: [wheel_0, wheel_1, wheel_2]
tcp_frames: {left: left_tcp, right: right_tcp}
cameras: {head: head_camera, left_wrist: left_wrist_camera, right_wrist: right_wrist_camera}
grippers:
  left: {joint: left_gripper, aperture_range: [0.0, 0.09]}
  right: {joint: right_gripper, aperture_range: [0.0, 0.09]}
# The robot TCP frame uses the UMI TCP convention (camera axes, z along the fingers).
umi_tcp_to_robot_tcp: [0, 0, 0, 0, 0, 0, 1]
home:
  head_pitch: 0.5
  left_shoulder_pitch: -0.4
  left_shoulder_roll: 0.15
  left_elbow: -1.3
  left_wrist_pitch: 0.6
  left_gripper: 0.02
  right_shoulder_pitch: -0.4
  right_shoulder_roll: -0.15
  right_elbow: -1.3
  right_wrist_pitch: 0.6
  right_gripper: 0.02
collision_pairs:  # curated: pairs that can meet in practice and are apart at home
  - [left_shoulder_yaw_link, torso]
  - [left_elbow_link, torso]
  - [left_wrist_roll_link, torso]
  - [left_hand, torso]
  - [left_elbow_link, lower_torso]
  - [left_hand, lower_torso]
  - [left_hand, base_link]
  - [left_wrist_roll_link, base_link]
  - [left_hand, head]
  - [right_shoulder_yaw_link, torso]
  - [right_elbow_link, torso]
  - [right_wrist_roll_link, torso]
  - [right_hand, torso]
  - [right_elbow_link, lower_torso]
  - [right_hand, lower_torso]
  - [right_hand, base_link]
  - [right_wrist_roll_link, base_link]
  - [right_hand, head]
  - [left_hand, right_hand]
  - [left_hand, right_wrist_roll_link]
  - [right_hand, left_wrist_roll_link]
  - [left_wrist_roll_link, right_wrist_roll_link]
  - [left_elbow_link, right_elbow_link]
action:  # 22 joint targets + 3 wheel velocities
  - {kind: joint_position}
  - {kind: wheel_velocity}
action_dim: 25
state:  # q, qd, tau (22 each), EE poses in the base frame, wheel pos/vel/tau
  - {kind: joint_position}
  - {kind: joint_velocity}
  - {kind: joint_effort}
  - {kind: ee_pose, side: left}
  - {kind: ee_pose, side: right}
  - {kind: wheel_position}
  - {kind: wheel_velocity}
  - {kind: wheel_effort}
state_dim: 89
