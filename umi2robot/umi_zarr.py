"""UMI's processed datasets: the replay buffer (`dataset.zarr.zip`) that UMI's
`07_generate_replay_buffer.py` writes and its diffusion policy trains on.

    buffer = open_replay_buffer("dataset.zarr.zip")     # checks every key; UmiZarrError otherwise
    for k in range(len(buffer.episodes)):
        trajectory = buffer.trajectory(k)                # on our 30 Hz grid, world = UMI's table-tag frame
        frames = buffer.frames(k, "right", trajectory.t) # the wrist camera's images at those times

Layout (zarr v2, read with the zarr library; images decoded by imagecodecs' numcodecs codecs):
`meta/episode_ends` (cumulative row counts) and `data/robot{i}_eef_pos` (N, 3, metres),
`robot{i}_eef_rot_axis_angle` (N, 3, rotation vector), `robot{i}_gripper_width` (N, 1, metres),
`robot{i}_demo_start_pose` / `_demo_end_pose` (N, 6), `camera{i}_rgb` (N, H, W, 3, uint8, JPEG-XL).
UMI numbers grippers from right (0) to left (1), so robot0 is the right hand; a one-gripper
buffer's robot0 is given the side the user picks. Its eef pose is the TCP (camera axes, UMI's TCP
offset) in the table tag's frame (z up), which is our TCP convention and our world frame. The
buffer keeps no timestamps: rows are video frames at the rate they were recorded (UMI's GoPros:
59.94 fps), an assumption the caller can change.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from umi2robot.dataset.reader import LeRobotV3
from umi2robot.geometry import pose7_to_matrix
from umi2robot.trajectory import BimanualTrajectory, measured_trajectory, nearest_rows

UMI_FPS = 60000 / 1001
SIDES_BY_ROBOT = ("right", "left")  # UMI's gripper order: right (0), left (1)
POSE_KEYS = ("eef_pos", "eef_rot_axis_angle", "gripper_width")


class UmiZarrError(ValueError):
    """A replay buffer that cannot be read; one sentence naming the file and key."""


def _open_group(path: Path):
    import zarr
    from imagecodecs.numcodecs import register_codecs

    register_codecs(["imagecodecs_jpegxl"], verbose=False)  # UMI's images: JPEG-XL through imagecodecs' numcodecs codec
    if not path.exists():
        raise UmiZarrError(f"{path}: no such replay buffer")
    try:
        if path.is_file():
            store = zarr.ZipStore(str(path), mode="r")
        else:
            store = zarr.DirectoryStore(str(path))
        return zarr.open_group(store=store, mode="r"), store
    except Exception as e:  # zarr raises many kinds for a file that is not a zarr store
        raise UmiZarrError(f"{path}: not a zarr replay buffer ({type(e).__name__}: {e})") from None


@dataclass
class ReplayBuffer:
    path: Path
    group: object  # zarr.Group
    episodes: list[tuple[int, int]]  # [start, end) rows
    sides: dict[int, str]  # robot index → hand
    cameras: dict[str, int]  # hand → camera index (UMI: camera i is robot i's wrist camera)
    fps: float

    @property
    def image_sides(self) -> list[str]:
        return list(self.cameras)

    def _data(self, key: str):
        return self.group["data"][key]

    def trajectory(self, k: int) -> BimanualTrajectory:
        """Episode k on a 30 Hz grid from its first row, every hand's TCP in the table-tag frame."""
        from scipy.spatial.transform import Rotation

        start, end = self.episodes[k]
        measured = {}
        for robot, side in self.sides.items():
            pos = np.asarray(self._data(f"robot{robot}_eef_pos")[start:end], float)
            rotvec = np.asarray(self._data(f"robot{robot}_eef_rot_axis_angle")[start:end], float)
            width = np.asarray(self._data(f"robot{robot}_gripper_width")[start:end], float).reshape(-1)
            if not (np.isfinite(pos).all() and np.isfinite(rotvec).all() and np.isfinite(width).all()):
                raise UmiZarrError(f"{self.path}: episode {k} robot{robot}: NaN or infinite poses or gripper widths")
            T = np.tile(np.eye(4), (len(pos), 1, 1))
            T[:, :3, :3], T[:, :3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), pos
            measured[side] = (T, width)
        # UMI's pipeline kept only well-tracked demos (≤ 10 lost frames) and interpolated those: all tracked
        return measured_trajectory(np.arange(end - start) / self.fps, measured)

    def frames(self, k: int, side: str, times: np.ndarray, threads: int = 2, lookahead: int = 16):
        """The side's wrist-camera images nearest each time (s from the episode's first row), in
        order, each decoded once. JPEG-XL decoding is most of a conversion's time and releases the
        GIL, so `threads` decode ahead, at most `lookahead` images (memory stays flat)."""
        start, end = self.episodes[k]
        name = f"camera{self.cameras[side]}_rgb"
        images = self._data(name)
        rows = nearest_rows(times, self.fps, end - start)
        distinct = list(dict.fromkeys(rows.tolist()))  # in order, each once

        def decode(row: int) -> np.ndarray:
            try:
                return np.asarray(images[start + row])
            except Exception as e:  # a corrupt chunk: the codec's own error, named
                raise UmiZarrError(f"{self.path}: data/{name} row {start + row} does not decode "
                                   f"({type(e).__name__}: {e})") from None

        with ThreadPoolExecutor(threads) as pool:
            pending = deque()
            upcoming = iter(distinct)
            for row in upcoming:
                pending.append((row, pool.submit(decode, row)))
                if len(pending) >= lookahead:
                    break
            current_row, image = -1, None
            for row in rows:
                while current_row != row:
                    current_row, future = pending.popleft()
                    image = future.result()
                    following = next(upcoming, None)
                    if following is not None:
                        pending.append((following, pool.submit(decode, following)))
                yield image


def open_replay_buffer(path: str | Path, one_arm_side: str = "right", fps: float = UMI_FPS) -> ReplayBuffer:
    """Open and check a replay buffer: every key each robot and camera needs, with one row per
    frame, and episode_ends that count the rows. Problems raise UmiZarrError (nothing is written)."""
    path = Path(path)
    group, _ = _open_group(path)
    if "data" not in group or "meta" not in group or "episode_ends" not in group["meta"]:
        raise UmiZarrError(f"{path}: not UMI's replay buffer layout (needs data/ and meta/episode_ends)")
    data = group["data"]
    robots = sorted(int(k[5:].split("_")[0]) for k in data.array_keys() if k.startswith("robot") and k.endswith("_eef_pos"))
    if not robots or robots != list(range(len(robots))) or len(robots) > 2:
        raise UmiZarrError(f"{path}: data/ needs robot0_eef_pos (and robot1_* for a bimanual buffer), found "
                           f"{sorted(data.array_keys())}")
    rows = data["robot0_eef_pos"].shape[0]
    widths = {"eef_pos": 3, "eef_rot_axis_angle": 3, "gripper_width": 1}
    for robot in robots:
        for key in POSE_KEYS:
            name = f"robot{robot}_{key}"
            if name not in data:
                raise UmiZarrError(f"{path}: data/{name} is missing")
            shape = data[name].shape
            if shape[0] != rows or int(np.prod(shape[1:])) != widths[key]:
                raise UmiZarrError(f"{path}: data/{name} has shape {shape}, expected ({rows}, {widths[key]})")
        camera = f"camera{robot}_rgb"
        if camera not in data:
            raise UmiZarrError(f"{path}: data/{camera} (robot{robot}'s wrist camera) is missing")
        if data[camera].shape[0] != rows or len(data[camera].shape) != 4 or data[camera].shape[-1] != 3:
            raise UmiZarrError(f"{path}: data/{camera} has shape {data[camera].shape}, expected ({rows}, H, W, 3)")
    ends = np.asarray(group["meta"]["episode_ends"][:], dtype=np.int64).reshape(-1)
    if len(ends) == 0 or np.any(np.diff(np.concatenate([[0], ends])) <= 0) or ends[-1] != rows:
        raise UmiZarrError(f"{path}: meta/episode_ends must increase and end at the data's {rows} rows "
                           f"(it ends at {ends[-1] if len(ends) else 'nothing'})")
    if one_arm_side not in ("left", "right"):
        raise UmiZarrError(f"one-arm side {one_arm_side!r}: use left or right")
    sides = {0: one_arm_side} if len(robots) == 1 else dict(enumerate(SIDES_BY_ROBOT))
    starts = np.concatenate([[0], ends[:-1]])
    return ReplayBuffer(path, group, list(zip(starts.tolist(), ends.tolist())), sides,
                        {side: robot for robot, side in sides.items()}, float(fps))


WRITTEN_BY = "umi2robot export-umi"  # in the buffer's root attributes: how a re-export knows the file is ours


def write_replay_buffer(path: str | Path, episodes, image_size: int = 224, overwrite: bool = False) -> dict:
    """UMI's replay buffer, key for key and dtype for dtype, from episodes: each a dict side →
    (T_world_tcp (N, 4, 4), width (N,), images (N, H, W, 3) uint8). Images are resized to
    image_size (the fisheye kept, as UMI does) and JPEG-XL compressed as UMI's script does
    (level 99). A file there is replaced only if an earlier export wrote it. Returns counts."""
    import cv2
    import zarr
    from imagecodecs.numcodecs import Jpegxl, register_codecs
    from scipy.spatial.transform import Rotation

    register_codecs(["imagecodecs_jpegxl"], verbose=False)
    path = Path(path)
    if path.exists():
        try:
            ours = zarr.open_group(zarr.ZipStore(str(path), mode="r"), mode="r").attrs.get("written_by") == WRITTEN_BY
        except Exception:
            ours = False
        if not ours:
            raise UmiZarrError(f"{path}: exists and was not written by umi2robot export-umi; it is left as it is")
        if not overwrite:
            raise UmiZarrError(f"{path}: an earlier export is there; give --overwrite to replace it")
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    store = zarr.ZipStore(str(tmp), mode="w")
    root = zarr.group(store=store)
    root.attrs["written_by"] = WRITTEN_BY
    data, ends, rows, robots = root.create_group("data"), [], 0, None
    arrays: dict[str, object] = {}
    try:
        for episode in episodes:
            sides = [s for s in SIDES_BY_ROBOT if s in episode]
            if robots is None:
                robots = sides
            elif sides != robots:
                raise UmiZarrError(f"{path}: every episode must have the same grippers ({robots}, then {sides})")
            n = len(episode[sides[0]][0])
            for robot, side in enumerate(sides):
                T, width, images = episode[side]
                pose6 = np.concatenate([T[0, :3, 3], Rotation.from_matrix(T[0, :3, :3]).as_rotvec()])
                end6 = np.concatenate([T[-1, :3, 3], Rotation.from_matrix(T[-1, :3, :3]).as_rotvec()])
                columns = {
                    f"robot{robot}_eef_pos": T[:, :3, 3].astype(np.float32),
                    f"robot{robot}_eef_rot_axis_angle": Rotation.from_matrix(T[:, :3, :3]).as_rotvec().astype(np.float32),
                    f"robot{robot}_gripper_width": np.asarray(width, np.float32).reshape(n, 1),
                    f"robot{robot}_demo_start_pose": np.tile(pose6, (n, 1)),
                    f"robot{robot}_demo_end_pose": np.tile(end6, (n, 1)),
                }
                for key, values in columns.items():
                    if key not in arrays:
                        arrays[key] = data.zeros(key, shape=(0, values.shape[1]), chunks=(4096, values.shape[1]),
                                                 dtype=values.dtype, compressor=None)
                    arrays[key].append(values)
                key = f"camera{robot}_rgb"
                if key not in arrays:
                    arrays[key] = data.zeros(key, shape=(0, image_size, image_size, 3),
                                             chunks=(1, image_size, image_size, 3), dtype=np.uint8,
                                             compressor=Jpegxl(level=99, numthreads=1))
                small = np.stack([cv2.resize(img, (image_size, image_size), interpolation=cv2.INTER_AREA)
                                  for img in images])
                arrays[key].append(small)
            rows += n
            ends.append(rows)
        if not ends:
            raise UmiZarrError(f"{path}: no episode to export")
        root.create_group("meta").array("episode_ends", np.array(ends, np.int64))
    except BaseException:
        store.close()
        tmp.unlink(missing_ok=True)
        raise
    store.close()
    tmp.replace(path)
    return {"episodes": len(ends), "rows": rows, "robots": len(robots)}


def export_dataset(dataset: str | Path, out: str | Path, image_size: int = 224, overwrite: bool = False) -> dict:
    """A dataset `convert` wrote, its UMI-native columns (umi.<side>.tcp_pose, umi.<side>.aperture)
    and wrist videos, as UMI's replay buffer at the dataset's frame rate."""
    ds = LeRobotV3(dataset)
    sides = [s for s in SIDES_BY_ROBOT if f"umi.{s}.tcp_pose" in ds.features]
    if not sides:
        raise UmiZarrError(f"{dataset}: no umi.<side>.tcp_pose features: not a dataset converted from UMI data")

    def episodes():
        for k in range(len(ds.episodes)):
            columns = ds.episode(k)
            yield {s: (pose7_to_matrix(np.asarray(columns[f"umi.{s}.tcp_pose"], float)),
                       np.asarray(columns[f"umi.{s}.aperture"], float),
                       ds.video_frames(f"observation.images.{s}_wrist", k)) for s in sides}

    return {**write_replay_buffer(out, episodes(), image_size, overwrite), "fps": ds.fps}
