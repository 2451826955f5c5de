"""LeRobot's own `LeRobotDataset` reads a dataset `convert` wrote (marked: `pytest -m lerobot`).

LeRobot 0.6.1 needs Python ≥ 3.12 and a torch older than this project's pin, so it gets its own
virtual environment (made once under ~/.cache/umi2robot/lerobot-0.6.1, or at
UMI2ROBOT_LEROBOT_VENV). The interpreter is UMI2ROBOT_LEROBOT_PYTHON or the first python3.12 /
python3.13 on PATH. The test skips, saying why, when that environment cannot be made here.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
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


def _base_python() -> str | None:
    """A Python >= 3.12 that runs (a pyenv shim on PATH may name a version that is not selected)."""
    import glob

    candidates = [os.environ.get("UMI2ROBOT_LEROBOT_PYTHON"), shutil.which("python3.12"), shutil.which("python3.13"),
                  *sorted(glob.glob(str(Path.home() / ".pyenv" / "versions" / "3.1[23]*" / "bin" / "python3")))]
    for python in filter(None, candidates):
        if subprocess.run([python, "-c", "import sys; assert sys.version_info >= (3, 12)"], capture_output=True).returncode == 0:
            return python
    return None


def _lerobot_python() -> Path:
    venv = Path(os.environ.get("UMI2ROBOT_LEROBOT_VENV", Path.home() / ".cache" / "umi2robot" / "lerobot-0.6.1"))
    python = venv / "bin" / "python"
    probe = [str(python), "-c", "import lerobot.datasets.lerobot_dataset, lerobot.policies.smolvla, transformers, lerobot_doctor"]
    if python.exists() and subprocess.run(probe, capture_output=True).returncode == 0:
        return python
    if not python.exists():
        base = _base_python()
        if not base:
            pytest.skip("LeRobot 0.6.1 needs Python >= 3.12: none found (set UMI2ROBOT_LEROBOT_PYTHON)")
        made = subprocess.run([base, "-m", "venv", str(venv)], capture_output=True, text=True)
        if made.returncode != 0:
            pytest.skip(f"could not make a Python 3.12 venv for LeRobot: {made.stderr.strip()[-300:]}")
    install = subprocess.run([str(python), "-m", "pip", "install", "-q", "lerobot[dataset,smolvla]==0.6.1",
                              "lerobot-doctor==0.2.0"],
                             capture_output=True, text=True, timeout=3600)
    if install.returncode != 0:
        shutil.rmtree(venv, ignore_errors=True)
        pytest.skip(f"could not install lerobot==0.6.1 here: {install.stderr.strip()[-300:]}")
    return python


def test_lerobot_reads_our_dataset(small_session, tmp_path):
    from umi2robot.convert.batch import convert_batch
    from umi2robot.dataset.reader import LeRobotV3
    from umi2robot.pipeline import PipelineConfig, VideoSettings

    python = _lerobot_python()
    out = tmp_path / "dataset"
    result = convert_batch([small_session], out, PipelineConfig(trajectory="ground_truth", video=VideoSettings(resolution=64)), workers=1)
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


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """What our writers produce: `convert` (bimanual and one-gripper) and `synth-robot` (with DAgger)."""
    from umi2robot.convert.batch import convert_batch
    from umi2robot.pipeline import PipelineConfig, VideoSettings
    from umi2robot.synth.generate import SynthConfig, synthesize
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    root = tmp_path_factory.mktemp("written")
    out = {}
    # the bimanual one as long as a default session: episodes a policy's chunk fits in (lerobot-doctor checks)
    for name, sides, seconds in (("convert", ("left", "right"), 10.0), ("convert-one-gripper", ("right",), 4.0)):
        session = synthesize(root / f"{name}-session", SynthConfig(seed=3, seconds=seconds, resolution=320, sides=sides))
        result = convert_batch([session], root / name, PipelineConfig(trajectory="ground_truth", video=VideoSettings(resolution=64)), workers=1)
        assert not result.failed
        out[name] = root / name
    write_robot_demos(root / "synth-robot", RobotDemoConfig(episodes=1, dagger_rollouts=1, seconds=6.0, resolution=64))
    out["synth-robot"] = root / "synth-robot"
    return out


@pytest.fixture(scope="module")
def tiny_smolvlm(tmp_path_factory):
    python = _lerobot_python()
    folder = tmp_path_factory.mktemp("smolvlm")
    run = subprocess.run([str(python), str(Path(__file__).with_name("lerobot_tiny_smolvlm.py")), str(folder)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    return folder


POLICY_ARGS = {
    "act": ["--policy.type=act", "--policy.pretrained_backbone_weights=null"],  # no ImageNet download
    # LeRobot's VLA on a tiny SmolVLM made here (random weights); our state is 89-D, over its 32 default
    "smolvla": ["--policy.type=smolvla", "--policy.load_vlm_weights=false", "--policy.max_state_dim=96",
                "--policy.resize_imgs_with_padding=[64,64]", "--policy.chunk_size=10", "--policy.n_action_steps=10"],
}


@pytest.mark.parametrize("dataset,policy", [("convert", "act"), ("convert-one-gripper", "act"), ("synth-robot", "act"),
                                            ("convert", "smolvla"), ("synth-robot", "smolvla")])
def test_lerobot_train_runs_on_what_we_write(written, tiny_smolvlm, dataset, policy, tmp_path):
    """LeRobot's own trainer, a few steps on CPU, on the dataset as written: nothing removed."""
    python = _lerobot_python()
    args = POLICY_ARGS[policy] + ([f"--policy.vlm_model_name={tiny_smolvlm}"] if policy == "smolvla" else [])
    command = [str(python.parent / "lerobot-train"), "--dataset.repo_id=local/umi2robot", f"--dataset.root={written[dataset]}",
               "--dataset.video_backend=pyav", "--policy.device=cpu", "--policy.push_to_hub=false", *args, "--steps=3",
               "--batch_size=2", "--num_workers=0", "--save_checkpoint=false", "--wandb.enable=false", "--log_freq=1",
               f"--output_dir={tmp_path / 'run'}"]
    run = subprocess.run(command, capture_output=True, text=True, timeout=900, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    losses = [float(x) for x in re.findall(r"step:\d+ .*? loss:([0-9.]+)", log)]
    assert len(losses) == 3 and all(math.isfinite(x) for x in losses), log[-2000:]


# What lerobot-doctor 0.2.0 still says of a conversion, each explained in docs/dataset_format.md:
# constants by construction (a fixed base's wheels, masks, the base pose, ground truth never
# interpolated), strings without statistics, and X2W's 25-D action.
EXPLAINED = [r"(action\[2[2-4]\]|observation\.state\[8\d\]|mask\.[\w.]+\[\d+\]|retarget\.base_pose\[\d\]|"
             r"umi\.\w+\.(aperture_confidence|interpolated|uncertain)): zero variance",
             r"Features in data but not in stats\.json: \['annotation\.step', 'source'\]",
             r"stats\.json\[action\]: 3 dimension\(s\) have zero std",
             r"action: 25 dimensions is unusually large",
             r"observation\.state: 9 constant dimension\(s\) across ALL episodes: dim 80 ",
             r"(mask\.[\w.]+|retarget\.base_pose|umi\.\w+\.\w+): ALL \d+ dimensions constant across ALL episodes"]


def test_lerobot_doctor_finds_nothing_unexplained(written):
    python = _lerobot_python()
    run = subprocess.run([str(python.parent / "lerobot-doctor"), "check", str(written["convert"]), "--json"],
                         capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    report = json.loads(run.stdout)
    findings = [(c["name"], m["severity"], m["message"]) for c in report["checks"] for m in c["messages"]
                if m["severity"] not in ("PASS", "INFO")]
    assert not [f for f in findings if f[1] == "FAIL"], findings
    unexplained = [f for f in findings if not any(re.match(p, f[2]) for p in EXPLAINED)]
    assert not unexplained, unexplained
    passed = {c["name"] for c in report["checks"] if c["severity"] == "PASS"}
    assert {"Action Quality", "Temporal Consistency", "Video Integrity", "Episode Health"} <= passed


WRITE_IMAGES = """
import sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
features = {"observation.images.cam": {"dtype": "image", "shape": [32, 32, 3], "names": ["height", "width", "channels"]},
            "observation.state": {"dtype": "float32", "shape": [14], "names": None},
            "action": {"dtype": "float32", "shape": [14], "names": None}}
ds = LeRobotDataset.create("local/aloha", fps=50, root=sys.argv[1], features=features, use_videos=False, robot_type="aloha")
for e in range(2):
    for k in range(20):
        ds.add_frame({"observation.images.cam": np.full((32, 32, 3), 10 * k, np.uint8),
                      "observation.state": np.full(14, k + 100 * e, np.float32),
                      "action": np.full(14, k + 1 + 100 * e, np.float32), "task": "wave"})
    ds.save_episode()
ds.finalize()
"""


def test_our_trainer_reads_a_dataset_lerobot_wrote_as_images(tmp_path):
    """LeRobot's own writer, use_videos=False, 50 fps, a robot we do not ship: our loader reads it
    frame for frame, as generic, and resamples it onto 30 Hz."""
    from cotrain.data import load_episodes
    from cotrain.train_config import DatasetEntry

    python = _lerobot_python()
    root = tmp_path / "aloha"
    run = subprocess.run([str(python), "-c", WRITE_IMAGES, str(root)], capture_output=True, text=True, timeout=600,
                         env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    entry = DatasetEntry(path=str(root), source="robot", embodiment="generic",
                         keys={"cameras": {"head": "observation.images.cam"}})
    native, _ = load_episodes(entry, 32, fps=50)
    assert [len(e) for e in native] == [20, 20] and native[0].embodiment == "aloha"
    np.testing.assert_array_equal(native[1].states[:, 0], np.arange(20) + 100)
    np.testing.assert_array_equal(native[1].actions[:, 3], np.arange(20) + 101)
    np.testing.assert_array_equal(native[0].images["head"][:, 5, 5, 0], 10 * np.arange(20))
    resampled, _ = load_episodes(entry, 32, fps=30)
    assert len(resampled[0]) == 12  # 0.38 s of frames at 30 Hz
    np.testing.assert_allclose(resampled[0].states[:, 0], np.arange(12) * 50 / 30, atol=1e-5)
