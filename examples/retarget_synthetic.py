"""Render nothing, just synthesize ground-truth gripper motion and retarget it onto a robot.

    python examples/retarget_synthetic.py [x2w|dualarm|path/to/embodiment.yaml]

X2W follows ~100 % of these frames. DualArm (fixed base, 6-DoF arms whose wrist has no roll)
follows almost none: its hands cannot take UMI's wrist rotations over this table (said in
docs/embodiment_format.md); it is there to show a second layout, not a second capable robot.
"""

import sys

from retarget.pipeline import Retargeter, write_result
from retarget.report import summary_text
from umi2robot.embodiment import load_embodiment
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.trajectory import load_trajectory

robot = sys.argv[1] if len(sys.argv) > 1 else "x2w"
session = synthesize("example_out/session", SynthConfig(seed=0, seconds=20.0), render=False)
result = Retargeter(load_embodiment(robot)).run(load_trajectory(session / "ground_truth"))
write_result(result, "example_out/retarget")
print(summary_text(result.report))
