"""XR-2 model configuration: the paper's sizes as defaults, presets down to a CPU-trainable toy."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Literal


@dataclass(frozen=True)
class BackboneConfig:
    kind: Literal["small", "qwen3vl"] = "small"
    exposed_layers: int = 18  # hidden states handed to the expert, one per expert block
    # small (trained from scratch): patch encoder + text embedding + transformer
    width: int = 128
    layers: int = 4
    heads: int = 4
    patch: int = 16
    image_size: int = 64
    # spatial-softmax keypoints a camera, tokens beside its patches (0: none): where a feature is, finer
    # than a patch (a 16 px patch of a 32 px image is a quarter of the view)
    keypoints: int = 0
    vocab_size: int = 512
    cameras: int = 3  # camera slots (head, left wrist, right wrist); absent ones are masked
    # qwen3vl: a local checkpoint folder, or None to build `qwen3vl_config` with random weights
    path: str | None = None
    qwen3vl_config: dict | None = None

    def __post_init__(self):
        # one sentence naming the key, where torch would fail deep in a layer (or, for a patch that
        # does not divide the image, silently drop its right and bottom edges)
        if self.image_size < 1:
            raise ValueError(f"backbone.image_size must be 1 px or more (got {self.image_size})")
        if self.kind == "small":
            if self.patch < 1 or self.image_size % self.patch:
                raise ValueError(f"backbone.patch must divide backbone.image_size into whole patches "
                                 f"(got patch {self.patch}, image_size {self.image_size})")
            if self.width < 1 or self.heads < 1 or self.width % self.heads:
                raise ValueError(f"backbone.width must be a positive multiple of backbone.heads "
                                 f"(got width {self.width}, heads {self.heads})")
            if self.layers < 1:
                raise ValueError(f"backbone.layers must be 1 or more (got {self.layers})")
        if self.exposed_layers < 1:
            raise ValueError(f"backbone.exposed_layers must be 1 or more (got {self.exposed_layers})")
        if self.cameras < 1:
            raise ValueError(f"backbone.cameras must be 1 or more (got {self.cameras})")
        if self.keypoints < 0:
            raise ValueError(f"backbone.keypoints must be 0 or more (got {self.keypoints})")
        if self.keypoints and self.kind != "small":
            raise ValueError("keypoints are the small backbone's option; Qwen3-VL's vision tower sees every patch itself")


@dataclass(frozen=True)
class ExpertConfig:
    blocks: int = 18
    width: int = 1024
    heads: int = 8
    kv_heads: int = 4  # grouped-query attention
    mlp_ratio: float = 8 / 3  # SwiGLU hidden = ratio x width (the usual 4x at equal parameters)
    chunk: int = 50  # K action steps per chunk
    action_dim: int = 25
    state_dim: int = 89
    max_delay: int = 10  # d_max: longest committed prefix seen in training
    embodiments: int = 8  # rows of the embodiment-token table (robots one checkpoint can serve)
    sources: int = 0  # rows of the data-source table added to that token (cotrain.data.SOURCES: robot, UMI); 0: none

    def __post_init__(self):
        if self.blocks < 1:
            raise ValueError(f"expert.blocks must be 1 or more (got {self.blocks})")
        if self.heads < 1 or self.width < 1 or self.width % self.heads:
            raise ValueError(f"expert.width must be a positive multiple of expert.heads (got width {self.width}, heads {self.heads})")
        if self.kv_heads < 1 or self.heads % self.kv_heads:
            raise ValueError(f"expert.heads must be a multiple of expert.kv_heads, the grouped-query groups "
                             f"(got heads {self.heads}, kv_heads {self.kv_heads})")
        if self.chunk < 1:
            raise ValueError(f"expert.chunk must be 1 action or more (got {self.chunk})")
        # a committed prefix as long as the chunk leaves nothing to predict
        if not 0 <= self.max_delay < self.chunk:
            raise ValueError(f"expert.max_delay must lie in [0, chunk) (got max_delay {self.max_delay}, chunk {self.chunk})")


@dataclass(frozen=True)
class FlowConfig:
    beta_a: float = 1.0  # t ~ Beta(1.0, 1.5), GR00T's convention: t = 1 is the clean action
    beta_b: float = 1.5
    t_max: float = 0.999  # sampled t stays below 1, which means only "committed prefix"
    steps: int = 5  # Euler steps at inference

    def __post_init__(self):
        if self.beta_a <= 0 or self.beta_b <= 0:
            raise ValueError(f"flow.beta_a and flow.beta_b must be positive (got {self.beta_a}, {self.beta_b})")
        if not 0 < self.t_max < 1:  # t = 1 is reserved for the committed prefix's tokens
            raise ValueError(f"flow.t_max must lie in (0, 1) (got {self.t_max})")
        if self.steps < 1:
            raise ValueError(f"flow.steps must be 1 Euler step or more (got {self.steps})")


@dataclass(frozen=True)
class ModelConfig:
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    flow: FlowConfig = field(default_factory=FlowConfig)

    def __post_init__(self):
        # depth-aligned cross-attention: expert block i reads exposed backbone layer i
        if self.backbone.exposed_layers != self.expert.blocks:
            raise ValueError(f"backbone.exposed_layers ({self.backbone.exposed_layers}) must equal expert.blocks "
                             f"({self.expert.blocks}): each expert block reads one exposed backbone layer")

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        return ModelConfig(BackboneConfig(**d["backbone"]), ExpertConfig(**d["expert"]), FlowConfig(**d["flow"]))


# Qwen3-VL-4B-Instruct's published dimensions (text 36 x 2560, GQA 32/8; vision 24 x 1024).
QWEN3_VL_4B = {
    "text_config": {
        "hidden_size": 2560, "intermediate_size": 9728, "num_hidden_layers": 36, "num_attention_heads": 32,
        "num_key_value_heads": 8, "head_dim": 128, "vocab_size": 151936, "max_position_embeddings": 262144,
        "rope_parameters": {"rope_type": "default", "rope_theta": 5000000.0, "mrope_section": [24, 20, 20],
                            "mrope_interleaved": True},
        "tie_word_embeddings": True,
    },
    "vision_config": {
        "depth": 24, "hidden_size": 1024, "intermediate_size": 4096, "num_heads": 16, "out_hidden_size": 2560,
        "patch_size": 16, "spatial_merge_size": 2, "temporal_patch_size": 2, "deepstack_visual_indexes": [5, 11, 17],
        "num_position_embeddings": 2304,
    },
    "tie_word_embeddings": True,
}

PRESETS = {
    "paper": ModelConfig(BackboneConfig(kind="qwen3vl", exposed_layers=18, qwen3vl_config=QWEN3_VL_4B), ExpertConfig()),
    "small": ModelConfig(BackboneConfig(kind="small", width=256, layers=6, exposed_layers=6),
                         ExpertConfig(blocks=6, width=256, heads=8, kv_heads=4)),
    # the CPU experiments' size (2.6 M parameters; ~90 samples/s training on 2 cores at its 64 px, chunk 50, batch 32)
    # with the paper's chunk and delay
    "mini": ModelConfig(BackboneConfig(kind="small", width=128, layers=4, exposed_layers=4),
                        ExpertConfig(blocks=4, width=128, heads=4, kv_heads=2)),
    "tiny": ModelConfig(BackboneConfig(kind="small", width=64, layers=2, heads=4, exposed_layers=2, image_size=32),
                        ExpertConfig(blocks=2, width=64, heads=4, kv_heads=2, chunk=8, max_delay=3)),
}


def model_config_from(preset: str, overrides: dict | None = None) -> ModelConfig:
    """A preset with backbone/expert/flow keys overridden; unknown sections or keys raise TypeError."""
    if preset not in PRESETS:
        raise TypeError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    config = PRESETS[preset]
    overrides = {k: v for k, v in (overrides or {}).items() if v}
    parts = ("backbone", "expert", "flow")
    unknown = set(overrides) - set(parts)
    if unknown:
        raise TypeError(f"unknown sections {sorted(unknown)}; use backbone, expert, flow")
    return replace(config, **{k: replace(getattr(config, k), **v) for k, v in overrides.items()})
