"""slam/: metric gripper trajectories and visual aperture from the wrist videos (in progress)."""
