"""retarget/: gripper trajectories → whole-body IK → robot actions, states and a feasibility report.

See `retarget.pipeline.Retargeter`; nothing here knows a particular robot: everything comes from
the embodiment YAML and its URDF.
"""
