"""Co-training data: episodes of LeRobot datasets in memory, quantile normalisation, batches.

Each dataset entry maps its own keys onto the model's (actions, states, masks, camera slots);
a camera or a state dimension a source lacks is masked, never fed as a silent zero. Statistics
are quantiles per embodiment and source over the training episodes (held-out ones excluded).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cotrain.embodiments import DataEmbodiment, dataset_embodiment
from cotrain.train_config import DatasetEntry, NormalisationConfig
from cotrain.transforms import action_transform
from umi2robot.dataset.features import LEGACY_MASKS
from umi2robot.dataset.reader import LeRobotV3

CAMERA_SLOTS = ("head", "left_wrist", "right_wrist")
TOKENS = 32  # instruction length (byte-level tokens)
SOURCES = ("robot", "umi")  # the data-source token's rows (ExpertConfig.sources), by served_source


def served_source(source: str) -> str:
    """The source a sample is normalised and tokenised as: DAgger corrections are their robot's own
    teleoperation (apart, a correction's state and action would mean something else to the model
    than the same state and action served)."""
    return "robot" if source == "dagger" else source


@dataclass
class EpisodeData:
    source: str
    embodiment: str
    task: str
    actions: np.ndarray  # (N, A) float32
    states: np.ndarray  # (N, S)
    action_mask: np.ndarray  # (N, A) bool
    state_mask: np.ndarray  # (N, S) bool
    images: dict[str, np.ndarray]  # slot → (N, h, w, 3) uint8, only the cameras this dataset has
    subtasks: list[str]
    name: str = ""
    layout: str | None = None  # the embodiment load_embodiment takes (None: generic), for delta actions

    def __len__(self) -> int:
        return len(self.actions)


def load_episodes(entry: DatasetEntry, image_size: int, held_out: int = 0, progress=None,
                  embodiment: DataEmbodiment | None = None, fps: int | None = None
                  ) -> tuple[list[EpisodeData], list[EpisodeData]]:
    """(training episodes, held-out episodes: the last `held_out` ones) of one dataset, resampled
    onto `fps` when the dataset was recorded at another rate."""
    import cv2

    ds = LeRobotV3(entry.path)
    keys = entry.keys
    embodiment = embodiment or dataset_embodiment(entry, ds, "dataset")
    cameras = {slot: key for slot, key in keys.cameras.items() if key in ds.camera_keys}
    if not cameras:
        raise ValueError(f"{entry.path}: none of the cameras {list(keys.cameras.values())} is in the dataset "
                         f"(it has {ds.camera_keys}; map them in datasets[].keys.cameras)")
    unknown = set(cameras) - set(CAMERA_SLOTS)
    if unknown:
        raise ValueError(f"{entry.path}: camera slots {sorted(unknown)} unknown; the model has {list(CAMERA_SLOTS)}")
    count = len(ds.episodes) if entry.max_episodes is None else min(entry.max_episodes + held_out, len(ds.episodes))
    out = []
    for i in range(count):
        ep = ds.episode(i)
        n = len(ep[keys.action])
        actions, states = ep[keys.action].astype(np.float32), ep[keys.state].astype(np.float32)
        masks = {}
        for name, key, values in (("action", keys.action_mask, actions), ("state", keys.state_mask, states)):
            key = key if key in ep else LEGACY_MASKS.get(key, key)  # datasets written before the masks' rename
            masks[name] = ep[key].astype(bool) if key in ep else np.isfinite(values)
        images = {}
        for slot, key in cameras.items():
            frames = ds.camera_frames(key, i)
            images[slot] = np.stack([cv2.resize(f, (image_size, image_size), interpolation=cv2.INTER_AREA) for f in frames])
        subtasks = list(ep[keys.subtask]) if keys.subtask and keys.subtask in ep else [""] * n
        task = ds.tasks[int(ep["task_index"][0])] if "task_index" in ep else ""
        episode = EpisodeData(entry.source, embodiment.name, task, np.nan_to_num(actions), np.nan_to_num(states),
                              masks["action"], masks["state"], images, subtasks, f"{entry.path}#{i}", embodiment.layout)
        out.append(resample(episode, ds.fps, fps) if fps and fps != ds.fps else episode)
        if progress:
            progress()
    split = max(0, len(out) - held_out) if held_out else len(out)
    return out[:split], out[split:]


def resample(ep: EpisodeData, from_fps: float, to_fps: float) -> EpisodeData:
    """The episode on a `to_fps` grid over the same span: actions and states linearly interpolated
    (quaternion components too: between frames a few ms apart the error is far below the data's),
    masks, images and labels from the nearest frame."""
    n = len(ep)
    src = np.arange(n) / from_fps
    dst = np.arange(0.0, src[-1] + 1e-9, 1.0 / to_fps) if n > 1 else np.zeros(1)
    nearest = np.clip(np.rint(dst * from_fps).astype(int), 0, n - 1)

    def lerp(x: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(dst, src, x[:, d]) for d in range(x.shape[1])], axis=1).astype(x.dtype)

    return EpisodeData(ep.source, ep.embodiment, ep.task, lerp(ep.actions), lerp(ep.states), ep.action_mask[nearest],
                       ep.state_mask[nearest], {slot: f[nearest] for slot, f in ep.images.items()},
                       [ep.subtasks[k] for k in nearest], ep.name, ep.layout)


def pad_episodes(episodes: list[EpisodeData], action_dim: int, state_dim: int) -> list[EpisodeData]:
    """Actions and states padded with masked zeros to (action_dim, state_dim): one model for robots
    of different sizes (openpi and GR00T do the same); a padded dim carries no loss and no input."""
    out = []
    for e in episodes:
        pa, ps = action_dim - e.actions.shape[1], state_dim - e.states.shape[1]
        if pa < 0 or ps < 0:
            raise ValueError(f"{e.name}: {e.actions.shape[1]}/{e.states.shape[1]}-D actions/states exceed the model's "
                             f"{action_dim}/{state_dim}")
        if pa == ps == 0:
            out.append(e)
            continue
        pad = lambda x, k: np.pad(x, ((0, 0), (0, k)))  # noqa: E731 - zeros, and False for the masks
        out.append(EpisodeData(e.source, e.embodiment, e.task, pad(e.actions, pa), pad(e.states, ps),
                               pad(e.action_mask, pa), pad(e.state_mask, ps), e.images, e.subtasks, e.name, e.layout))
    return out


@dataclass
class Normaliser:
    """x → (x − centre) / half_range per (embodiment/source) and dim; dims with a tiny range are only centred.
    Pooled statistics (`per_source: false`) are stored under every source's group all the same."""

    centre: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # group → {"action", "state"} → (D,)
    half_range: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    @staticmethod
    def fit(episodes: list[EpisodeData], config: NormalisationConfig, actions: str = "absolute",
            chunk: int = 1) -> "Normaliser":
        """Statistics of what the model sees: for delta actions, of the chunks (every 4th start
        frame, all `chunk` offsets) relative to their first frame's state."""
        q = {"q01": 0.01, "q10": 0.10, "q50": 0.5, "q90": 0.9, "q99": 0.99}
        lo_q, hi_q = q[config.low], q[config.high]
        norm = Normaliser()
        for group in sorted({_group(e) for e in episodes}):
            pooled = lambda e: e.embodiment == group.split("/")[0]  # noqa: E731
            eps = [e for e in episodes if (_group(e) == group if config.per_source else pooled(e))]
            norm.centre[group], norm.half_range[group] = {}, {}
            for kind in ("action", "state"):
                if kind == "action" and actions != "absolute":
                    x, m = _chunk_samples(eps, actions, chunk)
                else:
                    x = np.concatenate([e.actions if kind == "action" else e.states for e in eps]).astype(np.float64)
                    m = np.concatenate([e.action_mask if kind == "action" else e.state_mask for e in eps])
                lo, hi = np.zeros(x.shape[1]), np.zeros(x.shape[1])
                for d in range(x.shape[1]):
                    values = x[m[:, d], d]
                    if len(values):
                        lo[d], hi[d] = np.quantile(values, [lo_q, hi_q])
                half = (hi - lo) / 2
                norm.centre[group][kind] = ((hi + lo) / 2).astype(np.float32)
                norm.half_range[group][kind] = np.where(half < config.min_range / 2, 1.0, half).astype(np.float32)
        return norm

    def normalise(self, group: str, kind: str, x: np.ndarray) -> np.ndarray:
        return (x - self.centre[group][kind]) / self.half_range[group][kind]

    def unnormalise(self, group: str, kind: str, y: np.ndarray) -> np.ndarray:
        return y * self.half_range[group][kind] + self.centre[group][kind]

    def tensors(self) -> dict:
        """For the checkpoint (safetensors): flat name → array."""
        out = {}
        for group in self.centre:
            for kind in ("action", "state"):
                out[f"{group}/{kind}/centre"] = self.centre[group][kind]
                out[f"{group}/{kind}/half_range"] = self.half_range[group][kind]
        return out

    @staticmethod
    def from_tensors(flat: dict) -> "Normaliser":
        norm = Normaliser()
        for name, value in flat.items():
            group, kind, what = name.rsplit("/", 2)
            target = norm.centre if what == "centre" else norm.half_range
            target.setdefault(group, {})[kind] = np.asarray(value, np.float32)
        return norm


def _chunk_samples(episodes: list[EpisodeData], actions: str, chunk: int, stride: int = 4):
    xs, ms = [], []
    for e in episodes:
        t = action_transform(actions, e.layout)
        for k in range(0, len(e), stride):
            xs.append(t.encode(e.actions[k:k + chunk].astype(np.float64), e.states[k]))
            ms.append(e.action_mask[k:k + chunk])
    return np.concatenate(xs), np.concatenate(ms)


def _group(e: EpisodeData) -> str:
    """The normalisation group, `<embodiment>/<served source>`: DAgger corrections with their robot's statistics."""
    return f"{e.embodiment}/{served_source(e.source)}"


def tokenize(text: str, vocab: int, length: int = TOKENS) -> tuple[np.ndarray, np.ndarray]:
    """Byte-level ids (0 = padding) for the small backbone's text embedding."""
    ids = [2 + b % (vocab - 2) for b in text.encode("utf-8")][:length]
    tokens = np.zeros(length, np.int64)
    tokens[:len(ids)] = ids
    return tokens, tokens > 0


def encode_observation(images: dict[str, np.ndarray], state: np.ndarray, state_mask: np.ndarray, text: str,
                       norm: Normaliser, group: str, vocab: int, size: int):
    """One sample's model inputs, shared by training batches and the policy: camera slots
    (C, 3, size, size) in [0, 1] and which are present, instruction tokens and mask, and the
    normalised state with 0 where it is masked."""
    out = np.zeros((len(CAMERA_SLOTS), 3, size, size), np.float32)
    present = np.zeros(len(CAMERA_SLOTS), bool)
    for c, slot in enumerate(CAMERA_SLOTS):
        img = images.get(slot)
        if img is None:
            continue
        if img.shape[:2] != (size, size):
            import cv2

            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        out[c], present[c] = img.transpose(2, 0, 1) / 255.0, True
    tokens, token_mask = tokenize(text, vocab)
    normed = np.where(state_mask, norm.normalise(group, "state", np.nan_to_num(state)), 0.0)
    return out, present, tokens, token_mask, normed.astype(np.float32)


def make_batch(samples: list[tuple[EpisodeData, int]], norm: Normaliser, chunk: int, vocab: int,
               actions_as: str = "absolute", embodiment_index: dict[str, int] | None = None):
    """Model inputs for (episode, frame) pairs: a chunk of the next `chunk` actions from the frame,
    in the representation `actions_as` (cotrain/transforms.py), normalised; embodiment_index: the
    run's embodiment name → token index (None: every sample 0)."""
    import torch

    from cotrain.model import Observation

    b = len(samples)
    e0 = samples[0][0]
    size = next(iter(e0.images.values())).shape[1]
    images = np.zeros((b, len(CAMERA_SLOTS), 3, size, size), np.float32)
    camera_mask = np.zeros((b, len(CAMERA_SLOTS)), bool)
    tokens, token_mask = np.zeros((b, TOKENS), np.int64), np.zeros((b, TOKENS), bool)
    a_dim, s_dim = e0.actions.shape[1], e0.states.shape[1]
    actions, frame_mask = np.zeros((b, chunk, a_dim), np.float32), np.zeros((b, chunk), bool)
    state, state_mask, action_mask = np.zeros((b, s_dim), np.float32), np.zeros((b, s_dim), bool), np.zeros((b, a_dim), bool)
    for i, (ep, k) in enumerate(samples):
        group = _group(ep)
        images[i], camera_mask[i], tokens[i], token_mask[i], state[i] = encode_observation(
            {slot: frames[k] for slot, frames in ep.images.items()}, ep.states[k], ep.state_mask[k],
            f"{ep.task}: {ep.subtasks[k]}", norm, group, vocab, size)
        end = min(len(ep), k + chunk)
        target = action_transform(actions_as, ep.layout).encode(ep.actions[k:end], ep.states[k])
        actions[i, :end - k] = norm.normalise(group, "action", target)
        actions[i, end - k:] = actions[i, end - k - 1]  # past the end: hold the last action, no loss (frame_mask)
        frame_mask[i, :end - k] = True
        state_mask[i], action_mask[i] = ep.state_mask[k], ep.action_mask[k]
    robots = torch.tensor([(embodiment_index or {}).get(ep.embodiment, 0) for ep, _ in samples], dtype=torch.long)
    sources = torch.tensor([SOURCES.index(served_source(ep.source)) for ep, _ in samples], dtype=torch.long)
    obs = Observation(torch.from_numpy(images), torch.from_numpy(camera_mask), torch.from_numpy(tokens),
                      torch.from_numpy(token_mask), torch.from_numpy(state), torch.from_numpy(state_mask), robots, sources)
    return obs, torch.from_numpy(actions), torch.from_numpy(action_mask), torch.from_numpy(frame_mask)
