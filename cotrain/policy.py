"""A trained XR-2 checkpoint as a policy: robot-unit observations in, a robot-unit action chunk out.

    policy = Policy.load("runs/cotrain/step-002000")
    chunk = policy({"images": {"head": img, ...}, "state": state, "task": "fold the red shirt: grasp"}, prefix)

Only safetensors checkpoints load (weights, EMA, normaliser); the EMA weights are used when the
checkpoint has them. Normalisation is the training group `<embodiment>/<source>` (robot data); a
checkpoint trained on several robots serves the one named (`embodiment=`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cotrain.data import CAMERA_SLOTS, SOURCES, Normaliser, encode_observation, served_source
from cotrain.embodiments import DataEmbodiment
from cotrain.transforms import action_transform

MAX_ABS_INPUT = 1e6  # robot units (rad, m, N·m): anything larger is an error, not a state
MAX_IMAGE_SIDE = 4096


class CheckpointError(ValueError):
    pass


def check_observation(observation: dict, prefix, spec: "PolicySpec") -> None:
    """ValueError (one sentence) for an observation the policy cannot answer with finite actions."""
    state = np.asarray(observation["state"], np.float64)
    if state.shape != (spec.state_dim,):
        raise ValueError(f"state has shape {state.shape}; the policy expects ({spec.state_dim},)")
    wild = ~np.isnan(state) & ~(np.abs(state) <= MAX_ABS_INPUT)
    if wild.any():
        raise ValueError(f"state[{int(np.flatnonzero(wild)[0])}] is {state[wild][0]:g}: values must be finite and within "
                         f"±{MAX_ABS_INPUT:g} (NaN marks an unknown value)")
    images = observation.get("images", {})
    for slot, img in images.items():
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"camera {slot}: expected (H, W, 3) uint8, got {img.shape} {img.dtype}")
        if not (1 <= img.shape[0] <= MAX_IMAGE_SIDE and 1 <= img.shape[1] <= MAX_IMAGE_SIDE):
            raise ValueError(f"camera {slot}: an image of {img.shape[0]}x{img.shape[1]} px (1 to {MAX_IMAGE_SIDE} px a side)")
    if not images and not str(observation.get("task", "")).strip():
        raise ValueError("the observation has neither a camera image nor a task text: there is nothing to condition on")
    if prefix is not None and len(prefix):
        p = np.asarray(prefix, np.float64)
        if not (np.abs(p) <= MAX_ABS_INPUT).all():
            raise ValueError(f"the prefix must be finite and within ±{MAX_ABS_INPUT:g}")


@dataclass(frozen=True)
class PolicySpec:
    """What a client must agree on with the checkpoint."""

    embodiment: str
    action_dim: int
    state_dim: int
    chunk: int
    max_delay: int
    cameras: tuple[str, ...]
    image_size: int

    def to_dict(self) -> dict:
        return {**self.__dict__, "cameras": list(self.cameras)}


PICKLE_SUFFIXES = (".pt", ".pth", ".bin", ".ckpt", ".pkl", ".pickle", ".joblib")


def checkpoint_folder(path: str | Path) -> Path:
    """A step folder, or a run folder (its `latest`); refuses a folder holding any pickle-capable
    weights, even beside safetensors ones (which of the two a tool would load is not ours to guess)."""
    path = Path(path)
    if path.is_file():
        raise CheckpointError(f"{path}: give the checkpoint folder (with model.safetensors), not a file")
    if not path.is_dir():
        raise CheckpointError(f"{path}: no such checkpoint folder")
    if (path / "latest").is_file():
        path = path / (path / "latest").read_text(errors="replace").strip()[:200]
    pickled = sorted(p.name for p in path.glob("*") if p.suffix in PICKLE_SUFFIXES)
    if pickled:
        raise CheckpointError(f"{path}: holds {', '.join(pickled)}, pickle formats that can run code when loaded; "
                              "a checkpoint folder must hold safetensors weights only")
    if not (path / "model.safetensors").is_file():
        raise CheckpointError(f"{path}: no model.safetensors")
    for name in ("config.json", "normaliser.safetensors"):
        if not (path / name).exists():
            raise CheckpointError(f"{path}: no {name}; is this a `umi2robot train` checkpoint?")
    return path


class Policy:
    """Serves one embodiment of a checkpoint: its own action/state sizes (the model's padded ones
    stay inside), its normaliser group `<embodiment>/<source>`, its embodiment token and, where the
    model has one, that source's token."""

    def __init__(self, model, normaliser, embodiment: DataEmbodiment, index: int = 0, source: str = "robot",
                 actions: str = "absolute", state_inputs: list[int] | None = None, cameras: list[str] | None = None):
        import torch

        self.model, self.normaliser, self.embodiment, self.index = model.eval(), normaliser, embodiment, index
        self.group = f"{embodiment.name}/{source}"
        if self.group not in normaliser.centre:
            raise CheckpointError(f"the checkpoint has no statistics for {self.group}; it has {sorted(normaliser.centre)}")
        self.source = SOURCES.index(served_source(source))
        c = model.config
        # the camera slots the model was trained on: an image in another slot is not read (its embedding never learned)
        read = tuple(slot for slot in CAMERA_SLOTS if cameras is None or slot in cameras)
        self.spec = PolicySpec(embodiment.name, embodiment.action_dim, embodiment.state_dim, c.expert.chunk,
                               c.expert.max_delay, read, c.backbone.image_size)
        self.transform = action_transform(actions, embodiment.layout)
        # the state dims the model was trained to see; the others are masked as they were in training
        self.state_seen = np.ones(model.config.expert.state_dim, bool)
        if state_inputs is not None:
            self.state_seen[:] = False
            self.state_seen[list(state_inputs)] = True
        self.generator = torch.Generator().manual_seed(0)

    @staticmethod
    def load(path: str | Path, source: str = "robot", embodiment: str | None = None) -> "Policy":
        from safetensors.numpy import load_file as load_numpy
        from safetensors.torch import load_file

        from cotrain.model import XR2

        folder = checkpoint_folder(path)
        try:
            model = XR2.load(folder)
            if (folder / "ema.safetensors").exists():
                model.load_state_dict(load_file(str(folder / "ema.safetensors")))
            normaliser = Normaliser.from_tensors({k: np.asarray(v) for k, v in
                                                  load_numpy(str(folder / "normaliser.safetensors")).items()})
            saved = json.loads((folder / "config.json").read_text())
        except Exception as e:  # a truncated, foreign or mismatched file: safetensors, torch and json each raise their own
            first = (str(e).splitlines() or [""])[0][:300]
            raise CheckpointError(f"{folder}: not a loadable umi2robot checkpoint ({type(e).__name__}: {first})") from None
        known = saved.get("embodiments", [])
        if embodiment is None:
            if len(known) != 1:
                raise CheckpointError(f"{folder}: trained on embodiments {known}; say which one to serve")
            embodiment = known[0]
        if embodiment not in known:
            raise CheckpointError(f"{folder}: not trained on {embodiment!r}; it serves {known}")
        specs = saved.get("embodiment_specs", {})
        if embodiment in specs:
            emb = DataEmbodiment.from_dict(embodiment, specs[embodiment])
        else:  # a checkpoint from before per-embodiment specs: one robot, the model's own sizes
            e = model.config.expert
            emb = DataEmbodiment(embodiment, tuple(f"action[{i}]" for i in range(e.action_dim)),
                                 tuple(f"state[{i}]" for i in range(e.state_dim)), embodiment)
        actions = saved.get("train", {}).get("actions", "absolute")
        recorded = saved.get("action_transforms", {}).get(embodiment)
        if actions == "delta" and recorded != action_transform(actions, emb.layout).to_dict():
            raise CheckpointError(f"{folder}: trained on delta actions of another convention (before the grippers "
                                  "stayed absolute); this version would decode its grippers wrongly: train it again")
        seen = saved.get("state_inputs", {}).get(embodiment)  # absent (older checkpoints): every dim was seen
        cameras = saved.get("cameras")  # absent (older checkpoints): every slot was read
        return Policy(model, normaliser, emb, known.index(embodiment), source, actions, seen, cameras)

    def __call__(self, observation: dict, prefix: np.ndarray | None = None) -> np.ndarray:
        """observation: images {slot: (H, W, 3) uint8} (missing slots are masked), state (S,) with
        NaN where unknown, task text. prefix: (d, A) committed actions. Returns (K, A)."""
        import torch

        from cotrain.model import Observation

        s, e = self.spec, self.model.config.expert
        check_observation(observation, prefix, s)
        state = np.full(e.state_dim, np.nan, np.float32)  # the model's padded size: dims past this robot's are unknown
        state[:s.state_dim] = np.asarray(observation["state"], np.float32)
        images = {slot: img for slot, img in observation.get("images", {}).items() if slot in s.cameras}
        state_mask = np.isfinite(state) & self.state_seen
        known = np.nan_to_num(state).astype(np.float64)
        arrays = encode_observation(images, known, state_mask, observation.get("task", ""), self.normaliser, self.group,
                                    self.model.config.backbone.vocab_size, s.image_size)
        pixels, camera_mask, tokens, token_mask, normed = (torch.from_numpy(a[None]) for a in arrays)
        obs = Observation(pixels, camera_mask, tokens, token_mask, normed, torch.from_numpy(state_mask[None]),
                          torch.tensor([self.index]), torch.tensor([self.source]))
        action_mask = torch.zeros(1, e.action_dim, dtype=torch.bool)
        action_mask[:, :s.action_dim] = True
        prefix_t = None
        if prefix is not None and len(prefix):
            prefix = np.asarray(prefix, np.float64)
            if prefix.ndim != 2 or prefix.shape[1] != s.action_dim:
                raise ValueError(f"prefix has shape {prefix.shape}; expected (d, {s.action_dim})")
            if len(prefix) > s.max_delay:
                raise ValueError(f"a prefix of {len(prefix)} steps exceeds the model's maximum delay {s.max_delay}")
            padded = np.zeros((len(prefix), e.action_dim))
            padded[:, :s.action_dim] = prefix
            encoded = self.transform.encode(padded, known)
            prefix_t = torch.from_numpy(self.normaliser.normalise(self.group, "action", encoded)[None].astype(np.float32))
        noise = torch.randn(1, s.chunk, e.action_dim, generator=self.generator)
        out = self.model.sample(obs, action_mask, prefix=prefix_t, noise=noise)[0].numpy()
        chunk = self.transform.decode(self.normaliser.unnormalise(self.group, "action", out).astype(np.float64), known)
        chunk = chunk[:, :s.action_dim]
        if prefix_t is not None:
            chunk[:len(prefix)] = prefix  # exactly what was committed, not its round trip through normalisation
        if not np.isfinite(chunk).all():
            raise ValueError("the policy produced non-finite actions for this observation; none are sent")
        return chunk
