"""XR-2 = backbone + action expert, trained by flow matching with action-prefix conditioning.

Training (GR00T's convention, as the paper writes it): a_t = (1 - t) eps + t a, target a - eps,
t ~ Beta(1, 1.5) capped below 1. A delay d in [0, d_max] per sample marks the first d actions as
committed: they enter clean with t = 1 and carry no loss. Inference integrates 5 Euler steps from
noise, clamping the committed prefix at every step; the backbone and the cross-attention K/V run
once per chunk.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

import torch
from torch import nn

from cotrain.backbone import make_backbone
from cotrain.config import ModelConfig
from cotrain.expert import ActionExpert


@dataclass
class Observation:
    images: torch.Tensor  # (B, C, 3, H, W) in [0, 1]
    camera_mask: torch.Tensor  # (B, C) bool: which cameras this sample has
    tokens: torch.Tensor  # (B, L) instruction token ids
    token_mask: torch.Tensor  # (B, L)
    state: torch.Tensor  # (B, S)
    state_mask: torch.Tensor  # (B, S) bool: dims the source supplies
    embodiment: torch.Tensor | None = None  # (B,) long: which robot (the run's sorted embodiment names); None: 0
    source: torch.Tensor | None = None  # (B,) long: which data source (cotrain.data.SOURCES); None: 0 (robot)

    def to(self, device) -> "Observation":
        values = (getattr(self, f.name) for f in fields(self))
        return Observation(*(None if x is None else x.to(device) for x in values))


class XR2(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.backbone = make_backbone(config.backbone)
        self.expert = ActionExpert(config.expert, self.backbone.width)

    # ---- shared pieces ----
    def context(self, obs: Observation):
        out = self.backbone(obs.images, obs.camera_mask, obs.tokens, obs.token_mask)
        return self.expert.context_kv(out.hidden_states), out.mask

    def sample_time(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """t ~ Beta(a, b) capped below 1; for the paper's a = 1 by its inverse CDF, 1 - (1 - u)^(1/b)."""
        f = self.config.flow
        if f.beta_a == 1.0:
            t = 1 - (1 - torch.rand(batch, generator=generator)) ** (1 / f.beta_b)
        else:
            t = torch.distributions.Beta(torch.tensor(f.beta_a), torch.tensor(f.beta_b)).sample((batch,))
        return t.clamp(max=f.t_max)

    # ---- training ----
    def loss(self, obs: Observation, actions: torch.Tensor, action_mask: torch.Tensor, frame_mask: torch.Tensor,
             noise: torch.Tensor | None = None, t: torch.Tensor | None = None, delay: torch.Tensor | None = None,
             generator: torch.Generator | None = None) -> torch.Tensor:
        """Flow-matching loss on valid dims (action_mask (B, A)) of valid, uncommitted frames (frame_mask (B, K)).

        noise, t (B,) and delay (B,) may be given (tests, exact resume); otherwise they are drawn."""
        b, k, _ = actions.shape
        d_max, device = self.config.expert.max_delay, actions.device
        # drawn on the CPU generator whatever the device: a run draws the same numbers on any device
        noise = (torch.randn(actions.shape, generator=generator) if noise is None else noise).to(device)
        t = (self.sample_time(b, generator) if t is None else t).to(device)
        delay = (torch.randint(0, d_max + 1, (b,), generator=generator) if delay is None else delay).to(device)
        committed = torch.arange(k, device=device)[None, :] < delay[:, None]  # (B, K)
        t_tokens = torch.where(committed, torch.ones(b, k, device=device), t[:, None].expand(b, k)).to(actions.dtype)
        noisy = (1 - t_tokens[..., None]) * noise + t_tokens[..., None] * actions
        kv, context_mask = self.context(obs)
        flow = self.expert(noisy, t_tokens, obs.state, obs.state_mask, action_mask, kv, context_mask, obs.embodiment, obs.source)
        weight = (frame_mask.bool() & ~committed)[..., None] & action_mask.bool()[:, None, :]
        error = (flow - (actions - noise)) ** 2
        return (error * weight).sum() / weight.sum().clamp(min=1)

    def forward(self, *args, **kwargs) -> torch.Tensor:
        """The training loss (so that DistributedDataParallel, which wraps forward, syncs its gradients)."""
        return self.loss(*args, **kwargs)

    # ---- inference ----
    @torch.no_grad()
    def sample(self, obs: Observation, action_mask: torch.Tensor, prefix: torch.Tensor | None = None,
               steps: int | None = None, noise: torch.Tensor | None = None, reuse_context: bool = True) -> torch.Tensor:
        """A (B, K, A) chunk. `prefix` (B, d, A): actions already committed, returned unchanged.

        reuse_context=False recomputes the cross-attention K/V at every step (the naive variant,
        kept for the benchmark)."""
        e = self.config.expert
        steps = steps or self.config.flow.steps
        b = obs.state.shape[0]
        d = 0 if prefix is None else prefix.shape[1]
        if d > e.max_delay:
            raise ValueError(f"a committed prefix of {d} steps exceeds the {e.max_delay} the model was trained with")
        device = obs.state.device
        prefix = None if prefix is None else prefix.to(device)
        x = (torch.randn(b, e.chunk, e.action_dim) if noise is None else noise.clone()).to(device)
        committed = torch.arange(e.chunk, device=device)[None, :] < d
        out = self.backbone(obs.images, obs.camera_mask, obs.tokens, obs.token_mask)
        kv = self.expert.context_kv(out.hidden_states)
        for i in range(steps):
            t = i / steps
            if d:
                x[:, :d] = prefix
            t_tokens = torch.where(committed, torch.ones(b, e.chunk, device=device), torch.full((b, e.chunk), t, device=device))
            if not reuse_context:
                kv = self.expert.context_kv(out.hidden_states)
            x = x + self.expert(x, t_tokens, obs.state, obs.state_mask, action_mask, kv, out.mask, obs.embodiment, obs.source) / steps
        if d:
            x[:, :d] = prefix
        return x

    # ---- checkpoints: safetensors weights + JSON config, nothing pickled ----
    def save(self, folder: str | Path, extra: dict | None = None) -> Path:
        from safetensors.torch import save_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        save_file(state, str(folder / "model.safetensors"))
        (folder / "config.json").write_text(json.dumps({"model": self.config.to_dict(), **(extra or {})}, indent=1))
        return folder

    @staticmethod
    def load(folder: str | Path) -> "XR2":
        from safetensors.torch import load_file

        folder = Path(folder)
        config = ModelConfig.from_dict(json.loads((folder / "config.json").read_text())["model"])
        model = XR2(config)
        model.load_state_dict(load_file(str(folder / "model.safetensors")))
        return model


def parameter_counts(config: ModelConfig) -> dict[str, int]:
    """Backbone / expert / total parameters, built on the meta device (no memory, no weights)."""
    with torch.device("meta"):
        model = XR2(config)
    backbone = sum(p.numel() for p in model.backbone.parameters())
    expert = sum(p.numel() for p in model.expert.parameters())
    return {"backbone": backbone, "expert": expert, "total": backbone + expert}
