"""The README's main command works end to end (on a tiny session)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_demo_runs_the_main_job(tmp_path):
    out = tmp_path / "demo"
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "demo", str(out), "--seconds", "3", "--resolution", "480"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    report = json.loads((out / "retarget/report.json").read_text())
    assert report["reach_rate_both"] > 0.9
    assert (out / "session/cameras/left/video.mp4").exists()
    assert json.loads((out / "slam/report.json").read_text())["grippers"]["left"]["failure"] is None


def test_robot_verb_prints_the_layouts():
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "robot", "x2w", "--json"], capture_output=True, text=True)
    info = json.loads(done.stdout)
    assert info["action_dim"] == 25 and info["state_dim"] == 89
    assert info["state_names"][-1] == "wheel_2.effort"


def test_synth_robot_refuses_bad_corrections_before_writing(tmp_path):
    out = tmp_path / "demos"
    for args, message in ((["--dagger-subtask", "grasp"], "give LABEL=N"),
                          (["--dagger-subtask", "fold=2"], "unknown sub-tasks ['fold']"),
                          (["--garment-shift", "0.1", "0.5"], "garment shift 0.5")):
        done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "synth-robot", str(out), "--episodes", "1", *args],
                              capture_output=True, text=True)
        assert done.returncode != 0 and message in done.stderr + done.stdout, (args, done.stderr)
    assert not out.exists()
