"""examples/ runs as a user would run it (the YAML configs are checked in test_train.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_retargeting_example_writes_an_episode(tmp_path):
    run = subprocess.run([sys.executable, str(EXAMPLES / "retarget_synthetic.py")], cwd=tmp_path,  # onto X2W
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "feasible:" in run.stdout
    report = json.loads((tmp_path / "example_out" / "retarget" / "report.json").read_text())
    assert report["frames"] > 500 and report["feasible_fraction"] > 0.9
    assert (tmp_path / "example_out" / "retarget" / "episode.parquet").exists()
