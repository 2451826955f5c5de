"""XR-2's action expert: a flow-matching transformer over the action chunk.

Each block: bidirectional self-attention over the action tokens (plus one state token), then
cross-attention to the backbone's hidden states (depth-aligned: block i attends to exposed layer
i), then a SwiGLU feed-forward; attention uses grouped-query heads. The denoising time enters per
token through adaLN-zero, so committed prefix tokens (t = 1) and noisy suffix tokens (t < 1) are
modulated differently in the same chunk. Cross-attention keys/values depend only on the backbone
output, so `context_kv` computes them once per inference and every Euler step reuses them.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from cotrain.config import ExpertConfig


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal embedding of t in [0, 1] (scaled to [0, 1000] like diffusion timesteps), (..., dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = (t.float() * 1000.0)[..., None] * freqs
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


def grouped_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, key_mask: torch.Tensor | None) -> torch.Tensor:
    """q (B, H, Tq, Dh); k, v (B, G, Tk, Dh) with H a multiple of G; key_mask (B, Tk) True = attend."""
    heads, groups = q.shape[1], k.shape[1]
    if groups != heads:
        k = k.repeat_interleave(heads // groups, dim=1)
        v = v.repeat_interleave(heads // groups, dim=1)
    mask = None if key_mask is None else key_mask[:, None, None, :]
    return F.scaled_dot_product_attention(q, k, v, attn_mask=mask)


class SwiGLU(nn.Module):
    def __init__(self, width: int, hidden: int):
        super().__init__()
        self.gate_up = nn.Linear(width, 2 * hidden, bias=False)
        self.down = nn.Linear(hidden, width, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        gate, up = self.gate_up(x).chunk(2, dim=-1)
        return self.down(F.silu(gate) * up)


class ExpertBlock(nn.Module):
    def __init__(self, cfg: ExpertConfig, context_width: int):
        super().__init__()
        w, self.heads, self.kv_heads = cfg.width, cfg.heads, cfg.kv_heads
        self.head_dim = w // cfg.heads
        kv = self.kv_heads * self.head_dim
        self.norm1 = nn.LayerNorm(w, elementwise_affine=False, eps=1e-6)
        self.qkv = nn.Linear(w, w + 2 * kv, bias=False)
        self.self_out = nn.Linear(w, w, bias=False)
        self.norm2 = nn.LayerNorm(w, elementwise_affine=False, eps=1e-6)
        self.cross_q = nn.Linear(w, w, bias=False)
        self.context_norm = nn.LayerNorm(context_width, eps=1e-6)
        self.cross_kv = nn.Linear(context_width, 2 * kv, bias=False)
        self.cross_out = nn.Linear(w, w, bias=False)
        self.norm3 = nn.LayerNorm(w, elementwise_affine=False, eps=1e-6)
        self.mlp = SwiGLU(w, int(round(cfg.mlp_ratio * w / 64)) * 64)
        self.modulation = nn.Linear(w, 9 * w)  # shift, scale, gate for self-attn, cross-attn, MLP
        nn.init.zeros_(self.modulation.weight)  # adaLN-zero: every block starts as the identity
        nn.init.zeros_(self.modulation.bias)

    def _split(self, x: torch.Tensor, heads: int) -> torch.Tensor:
        b, t, _ = x.shape
        return x.view(b, t, heads, self.head_dim).transpose(1, 2)

    def _merge(self, x: torch.Tensor) -> torch.Tensor:
        b, h, t, d = x.shape
        return x.transpose(1, 2).reshape(b, t, h * d)

    def context_kv(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.cross_kv(self.context_norm(context)).chunk(2, dim=-1)
        return self._split(k, self.kv_heads), self._split(v, self.kv_heads)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor],
                context_mask: torch.Tensor | None) -> torch.Tensor:
        mods = self.modulation(F.silu(cond)).chunk(9, dim=-1)
        (s1, c1, g1), (s2, c2, g2), (s3, c3, g3) = mods[0:3], mods[3:6], mods[6:9]
        w = x.shape[-1]
        h = self.norm1(x) * (1 + c1) + s1
        q, k, v = self.qkv(h).split([w, self.kv_heads * self.head_dim, self.kv_heads * self.head_dim], dim=-1)
        attn = grouped_attention(self._split(q, self.heads), self._split(k, self.kv_heads), self._split(v, self.kv_heads), None)
        x = x + g1 * self.self_out(self._merge(attn))
        h = self.norm2(x) * (1 + c2) + s2
        attn = grouped_attention(self._split(self.cross_q(h), self.heads), kv[0], kv[1], context_mask)
        x = x + g2 * self.cross_out(self._merge(attn))
        h = self.norm3(x) * (1 + c3) + s3
        return x + g3 * self.mlp(h)


class ActionExpert(nn.Module):
    """Predicts the flow (a - eps) for every action token of a chunk."""

    def __init__(self, cfg: ExpertConfig, context_width: int):
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.action_in = nn.Linear(2 * cfg.action_dim, w)  # actions and their validity mask
        self.state_in = nn.Linear(2 * cfg.state_dim, w)  # state and its mask: a missing dim is not a zero
        # Which robot, as its own token (GR00T and openpi condition on the embodiment too): padded
        # dims mean nothing by themselves, the token says whose layout the vectors are in.
        self.embodiment_in = nn.Embedding(cfg.embodiments, w)
        # Optionally which data source too (robot teleoperation or UMI retargeted onto that robot), added
        # to the same token: UMI frames lack the head camera and show another gripper, and a policy
        # served as the robot can keep what is the robot's own apart from what it learnt from UMI.
        self.source_in = nn.Embedding(cfg.sources, w) if cfg.sources else None
        self.position = nn.Parameter(torch.zeros(cfg.chunk + 2, w))
        nn.init.normal_(self.position, std=0.02)
        self.time_mlp = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.blocks = nn.ModuleList(ExpertBlock(cfg, context_width) for _ in range(cfg.blocks))
        self.final_norm = nn.LayerNorm(w, elementwise_affine=False, eps=1e-6)
        self.final_modulation = nn.Linear(w, 2 * w)
        self.action_out = nn.Linear(w, cfg.action_dim)
        for layer in (self.final_modulation, self.action_out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def context_kv(self, hidden_states: list[torch.Tensor]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Depth-aligned cross-attention keys/values: block i from exposed backbone layer i."""
        if len(hidden_states) != len(self.blocks):
            raise ValueError(f"the expert has {len(self.blocks)} blocks but the backbone exposes {len(hidden_states)} layers")
        return [block.context_kv(h) for block, h in zip(self.blocks, hidden_states)]

    def forward(self, noisy_actions: torch.Tensor, t: torch.Tensor, state: torch.Tensor, state_mask: torch.Tensor,
                action_mask: torch.Tensor, kv: list[tuple[torch.Tensor, torch.Tensor]],
                context_mask: torch.Tensor | None, embodiment: torch.Tensor | None = None,
                source: torch.Tensor | None = None) -> torch.Tensor:
        """noisy_actions (B, K, A), t (B, K) per token, state (B, S), masks (B, S) / (B, A), embodiment
        and source (B,) indices (None: 0; source read only with a source table) → flow (B, K, A)."""
        b, k, _ = noisy_actions.shape
        am = action_mask[:, None, :].expand(b, k, -1).to(noisy_actions.dtype)
        tokens = self.action_in(torch.cat([noisy_actions * am, am], dim=-1))
        sm = state_mask.to(state.dtype)
        state_token = self.state_in(torch.cat([state * sm, sm], dim=-1))[:, None]
        if embodiment is None:
            embodiment = torch.zeros(b, dtype=torch.long, device=noisy_actions.device)
        robot_token = self.embodiment_in(embodiment)[:, None]
        if self.source_in is not None:
            source = torch.zeros_like(embodiment) if source is None else source
            robot_token = robot_token + self.source_in(source)[:, None]
        robot_token = robot_token.to(tokens.dtype)
        x = torch.cat([robot_token, state_token, tokens], dim=1) + self.position[: k + 2]
        t_tokens = torch.cat([torch.ones_like(t[:, :2]), t], dim=1)  # robot and state tokens are always "clean"
        cond = self.time_mlp(timestep_embedding(t_tokens, x.shape[-1]).to(x.dtype))
        for block, block_kv in zip(self.blocks, kv):
            x = block(x, cond, block_kv, context_mask)
        shift, scale = self.final_modulation(F.silu(cond)).chunk(2, dim=-1)
        x = self.final_norm(x) * (1 + scale) + shift
        return self.action_out(x[:, 2:])
