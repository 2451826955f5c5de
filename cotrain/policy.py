"""A trained XR-2 checkpoint as a policy: robot-unit observations in, a robot-unit action chunk out.

    policy = Policy.load("runs/cotrain/step-002000")
    chunk = policy({"images": {"head": img, ...}, "state": state, "task": "fold the red shirt: grasp"}, prefix)

Only safetensors checkpoints load (weights, EMA, normaliser); the EMA weights are used when the
checkpoint has them. Normalisation is the training group `<embodiment>/<source>` (robot data).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cotrain.data import CAMERA_SLOTS, encode_observation


class CheckpointError(ValueError):
    pass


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


def checkpoint_folder(path: str | Path) -> Path:
    """A step folder, or a run folder (its `latest`); refuses anything but safetensors weights."""
    path = Path(path)
    if path.is_file():
        raise CheckpointError(f"{path}: give the checkpoint folder (with model.safetensors), not a file")
    if (path / "latest").exists():
        path = path / (path / "latest").read_text().strip()
    if not (path / "model.safetensors").exists():
        other = sorted(p.name for p in path.glob("*") if p.suffix in (".pt", ".pth", ".bin", ".ckpt", ".pkl"))
        hint = f" ({', '.join(other)} are pickle formats, which are never loaded)" if other else ""
        raise CheckpointError(f"{path}: no model.safetensors{hint}")
    for name in ("config.json", "normaliser.safetensors"):
        if not (path / name).exists():
            raise CheckpointError(f"{path}: no {name}; is this a `umi2robot train` checkpoint?")
    return path


class Policy:
    def __init__(self, model, normaliser, embodiment: str, source: str = "robot", actions: str = "absolute"):
        import torch

        from cotrain.transforms import action_transform

        self.model, self.normaliser = model.eval(), normaliser
        self.group = f"{embodiment}/{source}"
        if self.group not in normaliser.centre:
            raise CheckpointError(f"the checkpoint has no statistics for {self.group}; it has {sorted(normaliser.centre)}")
        c = model.config
        self.spec = PolicySpec(embodiment, c.expert.action_dim, c.expert.state_dim, c.expert.chunk, c.expert.max_delay,
                               CAMERA_SLOTS, c.backbone.image_size)
        self.transform = action_transform(actions, embodiment)
        self.generator = torch.Generator().manual_seed(0)

    @staticmethod
    def load(path: str | Path, source: str = "robot", embodiment: str | None = None) -> "Policy":
        from safetensors.numpy import load_file as load_numpy
        from safetensors.torch import load_file

        from cotrain.data import Normaliser
        from cotrain.model import XR2

        folder = checkpoint_folder(path)
        model = XR2.load(folder)
        if (folder / "ema.safetensors").exists():
            model.load_state_dict(load_file(str(folder / "ema.safetensors")))
        normaliser = Normaliser.from_tensors({k: np.asarray(v) for k, v in load_numpy(str(folder / "normaliser.safetensors")).items()})
        saved = json.loads((folder / "config.json").read_text())
        known = saved.get("embodiments", [])
        if embodiment is None:
            if len(known) != 1:
                raise CheckpointError(f"{folder}: trained on embodiments {known}; say which one to serve")
            embodiment = known[0]
        return Policy(model, normaliser, embodiment, source, saved.get("train", {}).get("actions", "absolute"))

    def __call__(self, observation: dict, prefix: np.ndarray | None = None) -> np.ndarray:
        """observation: images {slot: (H, W, 3) uint8} (missing slots are masked), state (S,) with
        NaN where unknown, task text. prefix: (d, A) committed actions. Returns (K, A)."""
        import torch

        from cotrain.model import Observation

        s = self.spec
        state = np.asarray(observation["state"], np.float32)
        if state.shape != (s.state_dim,):
            raise ValueError(f"state has shape {state.shape}; the policy expects ({s.state_dim},)")
        images = observation.get("images", {})
        for slot, img in images.items():
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ValueError(f"camera {slot}: expected (H, W, 3) uint8, got {img.shape} {img.dtype}")
        state_mask = np.isfinite(state)
        known = np.nan_to_num(state).astype(np.float64)
        arrays = encode_observation(images, known, state_mask, observation.get("task", ""), self.normaliser, self.group,
                                    self.model.config.backbone.vocab_size, s.image_size)
        pixels, camera_mask, tokens, token_mask, normed = (torch.from_numpy(a[None]) for a in arrays)
        obs = Observation(pixels, camera_mask, tokens, token_mask, normed, torch.from_numpy(state_mask[None]))
        action_mask = torch.ones(1, s.action_dim, dtype=torch.bool)
        prefix_t = None
        if prefix is not None and len(prefix):
            prefix = np.asarray(prefix, np.float64)
            if prefix.ndim != 2 or prefix.shape[1] != s.action_dim:
                raise ValueError(f"prefix has shape {prefix.shape}; expected (d, {s.action_dim})")
            if len(prefix) > s.max_delay:
                raise ValueError(f"a prefix of {len(prefix)} steps exceeds the model's maximum delay {s.max_delay}")
            encoded = self.transform.encode(prefix, known)
            prefix_t = torch.from_numpy(self.normaliser.normalise(self.group, "action", encoded)[None].astype(np.float32))
        noise = torch.randn(1, s.chunk, s.action_dim, generator=self.generator)
        out = self.model.sample(obs, action_mask, prefix=prefix_t, noise=noise)[0].numpy()
        chunk = self.transform.decode(self.normaliser.unnormalise(self.group, "action", out).astype(np.float64), known)
        if prefix_t is not None:
            chunk[:len(prefix)] = prefix  # exactly what was committed, not its round trip through normalisation
        return chunk
