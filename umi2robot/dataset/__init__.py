"""LeRobot datasets (v3.0, export to v2.1) written with pyarrow + PyAV, no `lerobot` dependency.

    writer = ShardWriter(folder, features)           # one per session / job
    writer.add_episode(task, columns, videos)
    writer.close()
    assemble([shard, ...], "dataset/")                # the committed v3.0 dataset
    ds = LeRobotV3("dataset/"); ds.episode(0)
"""

from umi2robot.dataset.assemble import assemble
from umi2robot.dataset.features import FeatureSet, robot_features, umi_features
from umi2robot.dataset.reader import LeRobotV3
from umi2robot.dataset.shard import ShardWriter

__all__ = ["FeatureSet", "LeRobotV3", "ShardWriter", "assemble", "robot_features", "umi_features"]
