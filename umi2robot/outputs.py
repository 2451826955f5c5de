"""Output folders the toolkit owns: it writes into a folder only when that folder is new, empty or
carries its marker, and it deletes only folders that carry the marker.

    OUT/.umi2robot-output    {"written_by": "umi2robot", "kind": "synth", "version": "0.1.0"}

A folder marked by the same kind of job is rewritten without asking (re-running a command redoes
it); one marked by another kind needs `overwrite=True`; a folder the toolkit did not write is never
touched, whatever the flags.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

MARKER = ".umi2robot-output"


class OutputError(ValueError):
    """A folder the toolkit will not write into or delete; the message says why in one sentence."""


def toolkit_version() -> str:
    try:
        return version("umi2robot")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown"


# Outputs of toolkit versions that wrote no marker, known by a file only the toolkit writes and a
# sentence in it: so that `make demo` or a resumed convert keeps working after an upgrade.
LEGACY_SIGNS = {
    "synth": ("ground_truth/truth.yaml", "No pipeline stage reads this folder"),
    "slam": ("report.json", '"time_offset_s"'),
    "retarget": ("summary.txt", "QP failures"),
    "convert": ("meta/umi2robot.json", '"converted_by": "umi2robot convert"'),
    "convert-work": ("options.json", '"min_frames"'),
    "synth-robot": ("meta/umi2robot.json", '"written_by": "umi2robot synth-robot"'),
    "synth-robot-work": ("demos/shard.json", '"video_shape"'),
}


def _legacy_kind(folder: Path) -> str | None:
    for kind, (name, sign) in LEGACY_SIGNS.items():
        path = folder / name
        try:
            if path.is_file() and path.stat().st_size < 2**24 and sign in path.read_text(errors="replace"):
                return kind
        except OSError:
            continue
    return None


def output_kind(folder: str | Path) -> str | None:
    """The kind of job that wrote `folder`, or None when the toolkit did not write it."""
    marker = Path(folder) / MARKER
    if not marker.is_file():
        return _legacy_kind(Path(folder)) if Path(folder).is_dir() else None
    try:
        meta = json.loads(marker.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return meta.get("kind") if isinstance(meta, dict) and meta.get("written_by") == "umi2robot" else None


def mark(folder: str | Path, kind: str) -> None:
    (Path(folder) / MARKER).write_text(json.dumps({"written_by": "umi2robot", "kind": kind,
                                                    "version": toolkit_version()}))


def check_output(folder: str | Path, kind: str, overwrite: bool = False) -> bool:
    """Raise OutputError unless the toolkit may write `folder` as a `kind` output; True when it
    already holds toolkit output (so replacing it deletes only the toolkit's own files)."""
    folder = Path(folder)
    if not folder.exists() and not folder.is_symlink():
        return False
    if not folder.is_dir():
        raise OutputError(f"{folder}: exists and is not a folder; choose a new folder for the output")
    found = output_kind(folder)
    if found is None:
        if not any(folder.iterdir()):
            return False
        raise OutputError(f"{folder}: the folder is not empty and umi2robot did not write it; nothing was changed "
                          "(choose a new or empty folder: the toolkit never deletes files it did not write)")
    if found != kind and not overwrite:
        raise OutputError(f"{folder}: holds the output of `umi2robot {found}`, not of `{kind}`; "
                          "pass --overwrite to replace it")
    return True


def claim_output(folder: str | Path, kind: str, overwrite: bool = False, fresh: bool = False) -> Path:
    """Make `folder` a `kind` output: created if absent; with fresh=True emptied first (only when it
    is the toolkit's own). Raises OutputError for a folder the toolkit may not write."""
    folder = Path(folder)
    ours = check_output(folder, kind, overwrite)
    if fresh and ours:
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mark(folder, kind)
    return folder


def link_or_copy(src: str | Path, dst: str | Path) -> None:
    """dst as a hard link to src (no bytes copied), a copy where the filesystem cannot link. A
    symbolic link is followed: Linux's link() would link the symlink itself, which then leads
    outside the folder it was put in."""
    src, dst = Path(src).resolve(), Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def remove_own(folder: str | Path) -> None:
    """Delete a folder the toolkit wrote (a staging or superseded copy) or an empty one; refuse any other."""
    folder = Path(folder)
    if not folder.exists():
        return
    if folder.is_dir() and not any(folder.iterdir()):  # an empty folder holds nobody's work
        folder.rmdir()
        return
    if output_kind(folder) is None:
        raise OutputError(f"{folder}: umi2robot did not write this folder, so it will not delete it; move it away")
    shutil.rmtree(folder)


@contextmanager
def writer_lock(folder: str | Path, what: str):
    """Hold `folder/lock` while writing there; OutputError when another process holds it.

    An advisory lock (flock) that the kernel drops when its holder exits, however it exits, so a
    killed run never leaves a lock behind; the file keeps the holder's pid, host and command so
    that a refused run can say who holds it."""
    import fcntl

    path = Path(folder) / "lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 4096).decode(errors="replace")
        os.close(fd)
        try:
            who = json.loads(holder)
            since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(who["started"]))
            holder = f"`{who['what']}` (pid {who['pid']} on {who['host']}, since {since})"
        except (ValueError, KeyError, TypeError):
            holder = "another process"
        raise OutputError(f"{folder}: {holder} is writing here; one run at a time (wait for it to finish)") from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": time.time(),
                                 "what": what}).encode())
        yield
    finally:
        os.close(fd)  # releases the lock; the file stays, telling who held it last
