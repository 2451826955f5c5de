# Co-train one XR-2 on our X2W robot demos and a robot dataset from elsewhere (a 14-D ALOHA-like
# arm pair recorded at 50 fps with image-stored cameras). docs/training_on_other_datasets.md
# walks through it; the aloha path is wherever that LeRobot dataset lives.
#   umi2robot synth-robot data/robot --episodes 6 --seconds 12 --resolution 64
#   umi2robot train --config examples/cross_embodiment.yaml
datasets:
  - {path: data/robot, source: robot}                  # robot_type x2w: our layout, 25-D actions, 89-D states
  - path: data/aloha
    source: robot
    embodiment: generic                                # robot_type aloha is not one we ship: its own 14/14 dims
    keys:
      action: action
      state: observation.state
      action_mask: null                                # it has none: every finite value counts
      state_mask: null
      subtask: null
      cameras: {head: observation.images.cam_high, left_wrist: observation.images.cam_left_wrist,
                right_wrist: observation.images.cam_right_wrist}
fps: 30                                                # its 50 fps episodes are resampled onto 30 Hz chunks
actions: absolute                                      # delta needs a joint layout, which generic has not
model:
  preset: tiny
  backbone: {image_size: 32}
batch_size: 8
steps: 200
checkpoint_dir: runs/cross_embodiment
eval: {held_out_episodes: 1, max_frames: 32}
threads: 1
