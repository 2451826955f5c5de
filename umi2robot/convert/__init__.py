"""`umi2robot convert`: UMI sessions → one LeRobot dataset (validate → slam → retarget → episodes → shard)."""
