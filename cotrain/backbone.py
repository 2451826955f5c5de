"""Backbones: images from any subset of cameras + an instruction → N exposed hidden-state layers.

Both implementations share one interface:

    out = backbone(images, camera_mask, tokens, token_mask)
    out.hidden_states   # list of N tensors (B, T, D), one per exposed layer, evenly spaced in depth
    out.mask            # (B, T) True on real tokens (absent cameras and text padding are False)

`SmallBackbone` trains from scratch (CPU runs and tests). `Qwen3VLBackbone` wraps Qwen3-VL through
transformers, from a local folder only (never a hub), or from a config with random weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from cotrain.config import BackboneConfig


@dataclass
class BackboneOutput:
    hidden_states: list[torch.Tensor]
    mask: torch.Tensor


def exposed_indices(total_layers: int, exposed: int) -> list[int]:
    """Which of the layers' outputs (1..total) to expose: evenly spaced, always ending at the last."""
    if exposed > total_layers:
        raise ValueError(f"cannot expose {exposed} layers of a {total_layers}-layer backbone")
    return [round((i + 1) * total_layers / exposed) for i in range(exposed)]


def spatial_softmax(features: torch.Tensor, temperature: torch.Tensor) -> torch.Tensor:
    """(N, K, H, W) feature maps → (N, K, 2) expected (x, y) of each map's softmax, in [-1, 1] over pixel centres."""
    n, k, h, w = features.shape
    weights = torch.softmax(features.flatten(2) / temperature, dim=-1).view(n, k, h, w)
    xs = torch.linspace(-1, 1, w, device=features.device, dtype=features.dtype)
    ys = torch.linspace(-1, 1, h, device=features.device, dtype=features.dtype)
    return torch.stack([(weights.sum(2) * xs).sum(-1), (weights.sum(3) * ys).sum(-1)], dim=-1)


class SpatialKeypoints(nn.Module):
    """A full-resolution conv net whose K maps each become one keypoint (spatial softmax, as in Levine et al.'s
    visuomotor policies and robomimic): a token per keypoint, its embedding plus its (x, y) projected."""

    def __init__(self, keypoints: int, width: int, channels: int = 16):
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(3, channels, 5, padding=2), nn.ReLU(),
                                 nn.Conv2d(channels, channels, 3, padding=1), nn.ReLU(),
                                 nn.Conv2d(channels, keypoints, 1))
        self.log_temperature = nn.Parameter(torch.zeros(()))
        self.position = nn.Linear(2, width)
        self.embed = nn.Parameter(torch.randn(keypoints, width) * 0.02)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) in [-1, 1] → (N, K, width)."""
        xy = spatial_softmax(self.net(images), self.log_temperature.exp())
        return self.position(xy) + self.embed


class SmallBackbone(nn.Module):
    """Patch encoder per camera (+ camera embedding) and a text embedding into one transformer."""

    def __init__(self, cfg: BackboneConfig):
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.patches_per_camera = (cfg.image_size // cfg.patch) ** 2
        self.tokens_per_camera = self.patches_per_camera + cfg.keypoints
        self.patch_embed = nn.Conv2d(3, w, kernel_size=cfg.patch, stride=cfg.patch)
        self.keypoints = SpatialKeypoints(cfg.keypoints, w) if cfg.keypoints else None
        self.camera_embed = nn.Parameter(torch.zeros(cfg.cameras, 1, w))
        self.patch_position = nn.Parameter(torch.zeros(1, self.patches_per_camera, w))
        self.text_embed = nn.Embedding(cfg.vocab_size, w)
        self.text_position = nn.Parameter(torch.zeros(1, 256, w))
        for p in (self.camera_embed, self.patch_position, self.text_position):
            nn.init.normal_(p, std=0.02)
        self.layers = nn.ModuleList(
            nn.TransformerEncoderLayer(w, cfg.heads, 4 * w, dropout=0.0, activation="gelu", batch_first=True, norm_first=True)
            for _ in range(cfg.layers))
        self.expose = exposed_indices(cfg.layers, cfg.exposed_layers)
        self.norm = nn.LayerNorm(w)

    @property
    def width(self) -> int:
        return self.cfg.width

    def forward(self, images: torch.Tensor, camera_mask: torch.Tensor, tokens: torch.Tensor,
                token_mask: torch.Tensor) -> BackboneOutput:
        """images (B, C, 3, H, W) in [0, 1]; camera_mask (B, C); tokens, token_mask (B, L)."""
        b, c = images.shape[:2]
        pixels = images.flatten(0, 1) * 2 - 1
        patches = self.patch_embed(pixels).flatten(2).transpose(1, 2) + self.patch_position  # (B*C, P, w)
        if self.keypoints is not None:
            patches = torch.cat([patches, self.keypoints(pixels)], dim=1)  # (B*C, P + K, w)
        patches = patches.view(b, c, -1, self.cfg.width) + self.camera_embed[:c]
        patch_mask = camera_mask[:, :, None].expand(b, c, self.tokens_per_camera).reshape(b, -1)
        text = self.text_embed(tokens) + self.text_position[:, : tokens.shape[1]]
        x = torch.cat([patches.reshape(b, -1, self.cfg.width), text], dim=1)
        mask = torch.cat([patch_mask, token_mask.bool()], dim=1)
        exposed = []
        for i, layer in enumerate(self.layers, start=1):
            x = layer(x, src_key_padding_mask=~mask)
            if i in self.expose:
                exposed.append(self.norm(x) if i == len(self.layers) else x)
        return BackboneOutput(exposed, mask)


class Qwen3VLBackbone(nn.Module):
    """Qwen3-VL's language model over image + instruction tokens; exposes N of its decoder layers.

    Images arrive as (B, C, 3, H, W) with H, W multiples of patch x merge (32); each present camera
    becomes one image in the prompt; absent cameras contribute no tokens at all (their slots are
    padding, masked out)."""

    def __init__(self, cfg: BackboneConfig):
        super().__init__()
        from transformers import Qwen3VLConfig, Qwen3VLForConditionalGeneration

        self.cfg = cfg
        if cfg.path is not None:
            # safetensors only: transformers would otherwise torch.load a pytorch_model.bin (pickle)
            self.model = Qwen3VLForConditionalGeneration.from_pretrained(cfg.path, local_files_only=True,
                                                                         dtype=torch.float32, use_safetensors=True)
        else:
            self.model = Qwen3VLForConditionalGeneration(Qwen3VLConfig(**(cfg.qwen3vl_config or {})))
        config = self.model.config
        self.text_config, self.vision_config = config.text_config, config.vision_config
        tile = self.vision_config.patch_size * self.vision_config.spatial_merge_size
        if cfg.image_size % tile:  # the checkpoint decides the tile, so this cannot be checked in BackboneConfig
            raise ValueError(f"backbone.image_size must be a multiple of this Qwen3-VL's patch x merge, {tile} px "
                             f"(got {cfg.image_size})")
        self.image_token_id = config.image_token_id
        self.vision_start_id = getattr(config, "vision_start_token_id", None)
        self.expose = exposed_indices(self.text_config.num_hidden_layers, cfg.exposed_layers)

    @property
    def width(self) -> int:
        return self.text_config.hidden_size

    def _pixel_patches(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One (3, H, W) image → Qwen3-VL's flattened patches and its (t, h, w) grid."""
        vc = self.vision_config
        p, m, tp = vc.patch_size, vc.spatial_merge_size, vc.temporal_patch_size
        _, h, w = image.shape
        gh, gw = h // p, w // p
        x = (image * 2 - 1).unsqueeze(0).expand(tp, -1, -1, -1)  # a still image fills the temporal patch
        x = x.reshape(1, tp, 3, gh // m, m, p, gw // m, m, p)
        x = x.permute(0, 3, 6, 4, 7, 2, 1, 5, 8).reshape(gh * gw, 3 * tp * p * p)
        return x, torch.tensor([1, gh, gw])

    def forward(self, images: torch.Tensor, camera_mask: torch.Tensor, tokens: torch.Tensor,
                token_mask: torch.Tensor) -> BackboneOutput:
        b, c = images.shape[:2]
        merge = self.vision_config.spatial_merge_size ** 2
        sequences, pixel_values, grids = [], [], []
        for i in range(b):
            ids = []
            for cam in range(c):
                if camera_mask[i, cam]:
                    patches, grid = self._pixel_patches(images[i, cam])
                    pixel_values.append(patches)
                    grids.append(grid)
                    if self.vision_start_id is not None:
                        ids.append(self.vision_start_id)
                    ids.extend([self.image_token_id] * (patches.shape[0] // merge))
            ids.extend(tokens[i][token_mask[i].bool()].tolist())
            sequences.append(ids)
        length = max(len(s) for s in sequences)
        input_ids = torch.zeros(b, length, dtype=torch.long)
        attention = torch.zeros(b, length, dtype=torch.long)
        for i, ids in enumerate(sequences):  # left-aligned, right padding
            input_ids[i, : len(ids)] = torch.tensor(ids)
            attention[i, : len(ids)] = 1
        kwargs = {}
        if pixel_values:
            kwargs = {"pixel_values": torch.cat(pixel_values).to(images.dtype), "image_grid_thw": torch.stack(grids),
                      "mm_token_type_ids": (input_ids == self.image_token_id).long()}
        out = self.model.model(input_ids=input_ids.to(images.device), attention_mask=attention.to(images.device),
                               output_hidden_states=True, **{k: v.to(images.device) for k, v in kwargs.items()})
        hidden = out.hidden_states  # embeddings + every layer's output
        return BackboneOutput([hidden[i] for i in self.expose], attention.bool().to(images.device))


BACKBONES = {"small": SmallBackbone, "qwen3vl": Qwen3VLBackbone}


def make_backbone(cfg: BackboneConfig) -> nn.Module:
    if cfg.kind not in BACKBONES:
        raise ValueError(f"unknown backbone kind {cfg.kind!r}; use one of {', '.join(BACKBONES)}")
    return BACKBONES[cfg.kind](cfg)
