"""slam/: metric gripper trajectories and visual aperture from the two wrist videos (`slam.pipeline.run_slam`)."""
