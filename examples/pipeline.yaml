# Settings of session → dataset (umi2robot.pipeline.PipelineConfig), for `umi2robot convert`,
# `slam`, `retarget` and `demo` with --config. Every key is optional; a key not given keeps its
# default. Any setting of the stages' config dataclasses is reachable by its dotted path
# (slam.pipeline.SlamConfig, retarget.pipeline.RetargetConfig: each field's comment is there), in
# this file or as --set, e.g. --set slam.mapping.match_window=6. Flags override this file, --set
# overrides both. A shard converted earlier is reused only with the same settings (their SHA-256
# is in each shard's identity.json).

robot: x2w                  # a shipped robot (x2w, dualarm) or an embodiment YAML
trajectory: slam            # slam | ground_truth (a synthetic session's ground_truth/)

slam:
  max_gap: 10               # frames: shorter gaps in tracking are interpolated, longer ones lost
  max_tracked_sigma: 0.005  # m: a posed frame less precise than this is `uncertain`, not `tracked`

retarget:
  solver:
    self_collisions: true   # keep the embodiment's curated link pairs 1.1 cm apart
  placement:
    table_height: 0.75      # m: the UMI world's z = 0 (the table tag) above the robot's floor
    stance: null            # [x, y, yaw] of the base in the UMI world, the same every episode; null: searched

episodes:
  min_frames: 24            # episode pieces shorter than this are dropped
  default_task: bimanual manipulation

video:
  codec: av1                # av1 (what LeRobot writes) | h264
  resolution: 0             # square size of the stored videos; 0 keeps the session's

dataset:
  format: v3                # v3 (LeRobot v3.0) | v2.1 (what openpi reads)
