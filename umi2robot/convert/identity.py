"""What a shard was made from, so that resuming reuses a shard only for the same work.

A shard's identity is the content of its session (a SHA-256 of every file in the folder, the
videos included: hashing reads at disk speed, far below what slam costs), every setting of the
pipeline that decides the result, and the versions of the toolkit and of the libraries whose
numbers end up in it. `stale_reason` says in one sentence why an earlier shard cannot be reused.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from umi2robot.outputs import MARKER, toolkit_version
from umi2robot.pipeline import PipelineConfig

RESULT_LIBRARIES = ("pycolmap", "placo", "pin", "opencv-python-headless", "numpy", "scipy", "av")


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def session_digests(session_dir: str | Path, with_truth: bool) -> dict[str, str]:
    """relative path → SHA-256 of every regular file in the session (ground_truth/ only when it is
    the input); the toolkit's output marker is not content."""
    root = Path(session_dir)
    digests = {}
    for folder, dirs, files in os.walk(root):
        dirs.sort()
        here = Path(folder)
        if not with_truth and here == root and "ground_truth" in dirs:
            dirs.remove("ground_truth")
        for name in sorted(files):
            path = here / name
            try:
                regular = stat.S_ISREG(os.stat(path).st_mode)
            except OSError:  # a dangling link
                regular = False
            if name == MARKER or not regular:
                continue
            digests[str(path.relative_to(root))] = file_sha256(path)
    return digests


def library_versions() -> dict[str, str]:
    found = {"umi2robot": toolkit_version()}
    for name in RESULT_LIBRARIES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "absent"
    return found


def pipeline_identity(config: PipelineConfig) -> dict:
    """The part of every shard's identity that the batch shares: settings (with their hash) and versions."""
    return {"settings": config.shard_settings(), "versions": library_versions()}


def shard_identity(session_dir: str | Path, config: PipelineConfig, pipeline: dict | None = None) -> dict:
    """pipeline: pipeline_identity(config), computed once for a batch."""
    identity = {"files": session_digests(session_dir, config.trajectory == "ground_truth"),
                **(pipeline or pipeline_identity(config))}
    return json.loads(json.dumps(identity))  # as stored: tuples become lists, so a stored one compares equal


def _changed(old: dict, new: dict, prefix: str = "") -> list[str]:
    keys = sorted(set(old) | set(new))
    out = []
    for k in keys:
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _changed(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}")
    return out


def stale_reason(old: dict | None, new: dict) -> str | None:
    """None when a shard made with identity `old` is the one `new` asks for, else why not."""
    if not isinstance(old, dict):
        return "the earlier shard does not say what it was made from"
    for part, what in (("files", "the session's files changed"), ("settings", "the settings changed"),
                       ("versions", "the toolkit or a library it uses changed version")):
        changed = _changed(old.get(part) or {}, new[part])
        if changed:
            more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
            return f"{what} since the earlier run ({', '.join(changed[:3])}{more})"
    return None
