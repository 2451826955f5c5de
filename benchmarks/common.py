"""What every benchmark prints first (the machine and the exact command), and rendered sessions kept for reuse."""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path


def header(title: str) -> None:
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    print(f"# {title}")
    print(f"machine: {platform.node()} | {cpu} | {os.cpu_count()} cores | Python {platform.python_version()}")
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")


def cached_session(folder: Path, name: str, config) -> Path:
    """A synthetic session rendered once into folder/name and reused while its `.done` marker
    (written after the videos are complete) exists."""
    from umi2robot.synth.generate import synthesize

    path = Path(folder) / name
    done = path.with_suffix(".done")
    if not done.exists():
        synthesize(path, config)
        done.touch()
    return path


def without_mapping(session: Path, out: Path) -> Path:
    """A copy of a session with its mapping video left out: the baseline for what the video adds."""
    import shutil

    import yaml

    shutil.rmtree(out, ignore_errors=True)
    shutil.copytree(session, out, ignore=shutil.ignore_patterns("mapping"))
    meta = yaml.safe_load((out / "session.yaml").read_text())
    meta.pop("mapping", None)
    (out / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return out
