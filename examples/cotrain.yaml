# Co-train XR-2 on synthetic X2W robot demos + converted UMI sessions (a CPU-sized run).
# Make the data first:
#   umi2robot synth-robot data/robot --episodes 6 --dagger 2 --seconds 12 --resolution 64
#   umi2robot synth data/sessions/s0 --seconds 20 --resolution 320 && \
#   umi2robot convert data/sessions/s0 --out data/umi --from-ground-truth --resolution 64
# Then: umi2robot train --config examples/cotrain.yaml [--set steps=400 --set batch_size=16]
datasets:
  - {path: data/robot, source: robot}
  - {path: data/umi, source: umi}
mixture:
  umi_share: 0.5          # half the samples from UMI trajectories; robot vs DAgger 1:1 by trajectory count
  dagger_to_expert: 1.0
  umi_share_decay: 0.0     # e.g. 0.5: over the last half of the steps the UMI share falls linearly to 0
normalisation: {low: q01, high: q99, min_range: 0.001, per_source: true}   # false: pooled per embodiment
state_blocks: null        # all; e.g. [joint_position, left_ee_pose, right_ee_pose, wheel_position] hides velocities and efforts
init_from: null           # post-training (DAgger): a checkpoint to start from, e.g. runs/cotrain
model:
  preset: tiny            # tiny / mini / small on CPU; paper = Qwen3-VL-4B + 18 x 1024 expert (GPU)
  backbone: {image_size: 32}
  expert: {sources: 0}    # 2: a token for the sample's source (robot or UMI) beside the robot's; served as the robot
optimiser: {lr: 3.0e-4, warmup_steps: 20, schedule: cosine, grad_clip: 1.0}
batch_size: 8
grad_accumulation: 1
steps: 200
precision: fp32           # bf16 autocast on GPU
ema: 0.99
seed: 0
checkpoint_dir: runs/cotrain
checkpoint_every: 100
eval: {held_out_episodes: 2, max_frames: 32}
threads: 1
