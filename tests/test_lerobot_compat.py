"""LeRobot's own `LeRobotDataset` reads a dataset `convert` wrote (marked: `pytest -m lerobot`).

LeRobot 0.6.1 needs Python ≥ 3.12 and a torch older than this project's pin, so it gets its own
virtual environment (made once under ~/.cache/umi2robot/lerobot-0.6.1, or at
UMI2ROBOT_LEROBOT_VENV). The interpreter is UMI2ROBOT_LEROBOT_PYTHON or the first python3.12 /
python3.13 on PATH. The test skips, saying why, when that environment cannot be made here.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.lerobot

READ = """
import json, sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("local/umi2robot", root=sys.argv[1], video_backend="pyav")
item = ds[len(ds) // 2]
print(json.dumps({"frames": len(ds), "episodes": ds.num_episodes, "fps": ds.fps, "task": item["task"],
                  "action": list(item["action"].shape), "state": list(item["observation.state"].shape),
                  "image": list(item["observation.images.left_wrist"].shape)}))
"""


def _lerobot_python() -> Path:
    venv = Path(os.environ.get("UMI2ROBOT_LEROBOT_VENV", Path.home() / ".cache" / "umi2robot" / "lerobot-0.6.1"))
    python = venv / "bin" / "python"
    probe = [str(python), "-c", "import lerobot.datasets.lerobot_dataset"]
    if python.exists() and subprocess.run(probe, capture_output=True).returncode == 0:
        return python
    if not python.exists():
        base = os.environ.get("UMI2ROBOT_LEROBOT_PYTHON") or shutil.which("python3.12") or shutil.which("python3.13")
        if not base:
            pytest.skip("LeRobot 0.6.1 needs Python >= 3.12: none found (set UMI2ROBOT_LEROBOT_PYTHON)")
        made = subprocess.run([base, "-m", "venv", str(venv)], capture_output=True, text=True)
        if made.returncode != 0:
            pytest.skip(f"could not make a Python 3.12 venv for LeRobot: {made.stderr.strip()[-300:]}")
    install = subprocess.run([str(python), "-m", "pip", "install", "-q", "lerobot[dataset]==0.6.1"], capture_output=True,
                             text=True, timeout=3600)
    if install.returncode != 0:
        shutil.rmtree(venv, ignore_errors=True)
        pytest.skip(f"could not install lerobot==0.6.1 here: {install.stderr.strip()[-300:]}")
    return python


def test_lerobot_reads_our_dataset(small_session, tmp_path):
    from umi2robot.convert.batch import convert_batch
    from umi2robot.convert.job import ConvertOptions
    from umi2robot.dataset.reader import LeRobotV3

    python = _lerobot_python()
    out = tmp_path / "dataset"
    result = convert_batch([small_session], out, ConvertOptions(from_ground_truth=True, resolution=64), workers=1)
    assert not result.failed
    ours = LeRobotV3(out)
    run = subprocess.run([str(python), "-c", READ, str(out)], capture_output=True, text=True, timeout=600,
                         env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    read = json.loads(run.stdout.strip().splitlines()[-1])
    assert read["frames"] == sum(int(e["length"]) for e in ours.episodes)
    assert read["episodes"] == len(ours.episodes) and read["fps"] == ours.fps
    assert read["action"] == [25] and read["state"] == [89] and read["image"] == [3, 64, 64]
    assert read["task"] in ours.tasks
