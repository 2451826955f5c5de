"""XR-2: shapes and masks, prefix conditioning, flow-matching training, checkpoints, attention maths."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from cotrain.backbone import SpatialKeypoints, spatial_softmax
from cotrain.config import PRESETS, BackboneConfig, ExpertConfig, ModelConfig, model_config_from
from cotrain.expert import grouped_attention, timestep_embedding
from cotrain.model import XR2, Observation, parameter_counts

torch.set_num_threads(1)
TINY = PRESETS["tiny"]


def _observation(cfg: ModelConfig, batch: int = 3, seed: int = 0, image_size: int | None = None) -> Observation:
    g = torch.Generator().manual_seed(seed)
    size = image_size or cfg.backbone.image_size
    cameras = torch.ones(batch, 3, dtype=torch.bool)
    cameras[0, 0] = False  # a UMI sample: no head camera
    state_mask = torch.ones(batch, cfg.expert.state_dim, dtype=torch.bool)
    state_mask[0, 44:66] = False  # UMI: no joint torques
    return Observation(torch.rand(batch, 3, 3, size, size, generator=g), cameras,
                       torch.randint(0, 400, (batch, 6), generator=g), torch.ones(batch, 6, dtype=torch.bool),
                       torch.randn(batch, cfg.expert.state_dim, generator=g), state_mask)


def _targets(cfg: ModelConfig, batch: int = 3, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    e = cfg.expert
    actions = torch.randn(batch, e.chunk, e.action_dim, generator=g)
    action_mask = torch.ones(batch, e.action_dim, dtype=torch.bool)
    action_mask[0, 22:] = False  # e.g. no wheel commands in this source
    frame_mask = torch.ones(batch, e.chunk, dtype=torch.bool)
    frame_mask[1, -3:] = False  # the episode ended: padded frames
    return actions, action_mask, frame_mask


def test_shapes_and_missing_cameras_are_masked():
    torch.manual_seed(0)
    model = XR2(TINY)
    obs = _observation(TINY)
    out = model.backbone(obs.images, obs.camera_mask, obs.tokens, obs.token_mask)
    assert len(out.hidden_states) == TINY.backbone.exposed_layers
    per_camera = (TINY.backbone.image_size // TINY.backbone.patch) ** 2
    assert not out.mask[0, :per_camera].any() and out.mask[0, per_camera:].all()
    _, action_mask, _ = _targets(TINY)
    chunk = model.sample(obs, action_mask)
    assert chunk.shape == (3, TINY.expert.chunk, TINY.expert.action_dim)
    assert torch.isfinite(chunk).all()


def test_spatial_softmax_finds_a_blob_between_pixels():
    grid = torch.arange(32.0)
    x0, y0 = 11.3, 20.7  # pixels, off the pixel centres
    blob = -((grid[None, :] - x0) ** 2 + (grid[:, None] - y0) ** 2) / 2
    xy = spatial_softmax(blob[None, None], torch.tensor(1.0))[0, 0]
    assert torch.allclose((xy + 1) / 2 * 31, torch.tensor([x0, y0]), atol=1e-3)


def test_keypoints_are_tokens_of_their_camera_and_masked_with_it():
    cfg = replace(TINY, backbone=replace(TINY.backbone, keypoints=5))
    model = XR2(cfg)
    obs = _observation(cfg)
    out = model.backbone(obs.images, obs.camera_mask, obs.tokens, obs.token_mask)
    per_camera = (cfg.backbone.image_size // cfg.backbone.patch) ** 2 + 5
    assert out.hidden_states[0].shape[1] == 3 * per_camera + obs.tokens.shape[1]
    assert not out.mask[0, :per_camera].any() and out.mask[0, per_camera:].all()  # sample 0 has no head camera
    assert torch.isfinite(model.sample(obs, _targets(cfg)[1])).all()
    with pytest.raises(ValueError, match="small backbone"):
        XR2(ModelConfig(BackboneConfig(kind="qwen3vl", keypoints=5, exposed_layers=cfg.expert.blocks), cfg.expert))
    with pytest.raises(ValueError, match="keypoints must be 0 or more"):
        BackboneConfig(keypoints=-1)


@pytest.mark.parametrize("section, sizes, says", [
    ("backbone", {"image_size": -32}, "image_size must be 1 px or more"),
    ("backbone", {"patch": 0}, "patch must divide"),
    ("backbone", {"image_size": 40}, "patch must divide"),  # 16 px patches of 40 px would drop its last 8 rows and columns
    ("backbone", {"heads": 3}, "multiple of backbone.heads"),
    ("backbone", {"layers": 0}, "layers must be 1 or more"),
    ("backbone", {"cameras": 0}, "cameras must be 1 or more"),
    ("expert", {"heads": 5}, "multiple of expert.heads"),
    ("expert", {"kv_heads": 3}, "multiple of expert.kv_heads"),
    ("expert", {"chunk": 0}, "chunk must be 1 action or more"),
    ("expert", {"max_delay": 8}, r"max_delay must lie in \[0, chunk\)"),
    ("expert", {"blocks": 3}, "must equal expert.blocks"),
    ("flow", {"beta_b": 0.0}, "must be positive"),
    ("flow", {"t_max": 1.0}, r"t_max must lie in \(0, 1\)"),
    ("flow", {"steps": 0}, "steps must be 1 Euler step or more"),
])
def test_model_sizes_that_cannot_build_are_refused_in_one_sentence(section, sizes, says):
    """A YAML's model sizes are checked where the config is made, naming the key, not deep in torch."""
    with pytest.raises(ValueError, match=says):
        model_config_from("tiny", {section: sizes})


def test_a_keypoint_learns_where_a_dot_is_to_a_fraction_of_a_pixel():
    """What the keypoints are for: a 32 px image's 16 px patch is a quarter of the view."""
    torch.manual_seed(0)
    grid = torch.arange(32.0)

    def dots(n: int, g: torch.Generator):
        xy = torch.rand(n, 2, generator=g) * 20 + 6
        dot = torch.exp(-((grid - xy[:, :1, None]) ** 2 + (grid[:, None] - xy[:, 1:, None]) ** 2) / 2)
        images = torch.rand(n, 3, 32, 32, generator=g) * 0.3  # clutter in every channel
        images[:, 0] += dot  # the dot is red
        return images.clamp(0, 1) * 2 - 1, xy / 31 * 2 - 1

    keypoints, readout = SpatialKeypoints(1, 8), torch.nn.Linear(8, 2)
    optimizer = torch.optim.Adam([*keypoints.parameters(), *readout.parameters()], lr=1e-2)
    g = torch.Generator().manual_seed(1)
    for _ in range(120):
        images, xy = dots(16, g)
        loss = ((readout(keypoints(images)[:, 0]) - xy) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    images, xy = dots(128, torch.Generator().manual_seed(2))
    with torch.no_grad():
        error_px = ((readout(keypoints(images)[:, 0]) - xy) * 31 / 2).norm(dim=1)
    assert error_px.mean() < 0.6, error_px.mean()


def test_committed_prefix_comes_out_unchanged_and_too_long_a_prefix_is_refused():
    torch.manual_seed(0)
    model = XR2(TINY)
    obs = _observation(TINY)
    actions, action_mask, _ = _targets(TINY)
    prefix = actions[:, : TINY.expert.max_delay]
    chunk = model.sample(obs, action_mask, prefix=prefix)
    assert torch.equal(chunk[:, : TINY.expert.max_delay], prefix)
    with pytest.raises(ValueError, match="exceeds"):
        model.sample(obs, action_mask, prefix=actions[:, : TINY.expert.max_delay + 1])


def test_masked_dims_frames_and_prefix_get_no_gradient():
    torch.manual_seed(0)
    model = XR2(TINY)
    for p in model.expert.action_out.parameters():  # break the zero init so gradients reach the inputs
        torch.nn.init.normal_(p, std=0.1)
    obs = _observation(TINY)
    actions, action_mask, frame_mask = _targets(TINY)
    flows = []

    def keep(module, inputs, out):
        out.retain_grad()
        flows.append(out)

    handle = model.expert.register_forward_hook(keep)
    delay = torch.tensor([2, 0, 1])
    loss = model.loss(obs, actions, action_mask, frame_mask, delay=delay)
    loss.backward()
    handle.remove()
    grad = flows[0].grad
    assert torch.all(grad[0, :, 22:] == 0)  # masked action dims
    assert torch.all(grad[1, -3:] == 0)  # padded frames
    assert torch.all(grad[0, :2] == 0) and torch.all(grad[2, :1] == 0)  # committed prefix
    assert grad[1, 0].abs().sum() > 0 and grad[0, 2, :22].abs().sum() > 0


def test_tiny_model_overfits_a_small_batch():
    torch.manual_seed(0)
    model = XR2(TINY)
    obs = _observation(TINY, batch=4)
    actions, action_mask, frame_mask = _targets(TINY, batch=4)
    g = torch.Generator().manual_seed(3)
    noise = torch.randn(actions.shape, generator=g)
    t = model.sample_time(4, g)
    delay = torch.tensor([0, 1, 2, 3])
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(400):
        loss = model.loss(obs, actions, action_mask, frame_mask, noise=noise, t=t, delay=delay)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 100, (losses[0], losses[-1])


def test_safetensors_round_trip_gives_identical_outputs(tmp_path):
    torch.manual_seed(0)
    model = XR2(TINY)
    for p in model.parameters():
        p.data.add_(0.01 * torch.randn_like(p))
    obs = _observation(TINY)
    _, action_mask, _ = _targets(TINY)
    noise = torch.randn(3, TINY.expert.chunk, TINY.expert.action_dim)
    before = model.sample(obs, action_mask, noise=noise)
    model.save(tmp_path / "ckpt")
    assert (tmp_path / "ckpt/model.safetensors").exists()
    loaded = XR2.load(tmp_path / "ckpt")
    assert torch.equal(loaded.sample(obs, action_mask, noise=noise), before)


def test_backbone_and_cross_kv_run_once_per_chunk():
    model = XR2(TINY)
    calls = {"backbone": 0, "kv": 0}
    model.backbone.register_forward_hook(lambda *a: calls.__setitem__("backbone", calls["backbone"] + 1))
    original = model.expert.context_kv

    def counted(hidden):
        calls["kv"] += 1
        return original(hidden)

    model.expert.context_kv = counted
    obs = _observation(TINY)
    _, action_mask, _ = _targets(TINY)
    model.sample(obs, action_mask, steps=5)
    assert calls == {"backbone": 1, "kv": 1}
    model.sample(obs, action_mask, steps=5, reuse_context=False)
    assert calls == {"backbone": 2, "kv": 7}


def _naive_attention(q, k, v, key_mask):
    """Per head, with the KV head each query head shares written out: h // (H / G)."""
    heads, groups = q.shape[1], k.shape[1]
    out = torch.empty_like(q)
    for h in range(heads):
        g = h // (heads // groups)
        scores = q[:, h] @ k[:, g].transpose(-1, -2) / q.shape[-1] ** 0.5
        if key_mask is not None:
            scores = scores.masked_fill(~key_mask[:, None, :], float("-inf"))
        out[:, h] = scores.softmax(-1) @ v[:, g]
    return out


def test_grouped_query_attention_matches_the_naive_reference():
    g = torch.Generator().manual_seed(0)
    q = torch.randn(2, 8, 5, 16, generator=g)
    k, v = torch.randn(2, 4, 7, 16, generator=g), torch.randn(2, 4, 7, 16, generator=g)
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[1, 4:] = False
    torch.testing.assert_close(grouped_attention(q, k, v, mask), _naive_attention(q, k, v, mask))


def _naive_expert(expert, noisy, t, state, state_mask, action_mask, hidden, context_mask, embodiment, source=None):
    """The expert written out from its weights: [robot token (+ its source's), state token, action
    tokens]; block i cross-attends to hidden[i]."""
    def ln(x, eps=1e-6):
        return F.layer_norm(x, x.shape[-1:], eps=eps)

    am = action_mask[:, None, :].expand_as(noisy).float()
    x = expert.action_in(torch.cat([noisy * am, am], -1))
    sm = state_mask.float()
    robot = expert.embodiment_in.weight[embodiment][:, None]
    if source is not None:
        robot = robot + expert.source_in.weight[source][:, None]
    x = torch.cat([robot, expert.state_in(torch.cat([state * sm, sm], -1))[:, None], x], 1) + expert.position[: noisy.shape[1] + 2]
    cond = expert.time_mlp(timestep_embedding(torch.cat([torch.ones_like(t[:, :2]), t], 1), x.shape[-1]))
    for block, context in zip(expert.blocks, hidden):
        H, G, Dh, w = block.heads, block.kv_heads, block.head_dim, x.shape[-1]
        m = block.modulation(F.silu(cond)).chunk(9, -1)

        def heads_of(z, n):
            return z.view(z.shape[0], z.shape[1], n, Dh).transpose(1, 2)

        h = ln(x) * (1 + m[1]) + m[0]
        q, k, v = block.qkv(h).split([w, G * Dh, G * Dh], -1)
        a = _naive_attention(heads_of(q, H), heads_of(k, G), heads_of(v, G), None)
        x = x + m[2] * block.self_out(a.transpose(1, 2).reshape(x.shape))
        h = ln(x) * (1 + m[4]) + m[3]
        kc, vc = block.cross_kv(block.context_norm(context)).chunk(2, -1)
        a = _naive_attention(heads_of(block.cross_q(h), H), heads_of(kc, G), heads_of(vc, G), context_mask)
        x = x + m[5] * block.cross_out(a.transpose(1, 2).reshape(x.shape))
        h = ln(x) * (1 + m[7]) + m[6]
        gate, up = block.mlp.gate_up(h).chunk(2, -1)
        x = x + m[8] * block.mlp.down(F.silu(gate) * up)
    shift, scale = expert.final_modulation(F.silu(cond)).chunk(2, -1)
    return expert.action_out(ln(x) * (1 + scale) + shift)[:, 2:]


def test_depth_aligned_expert_matches_the_naive_reference():
    torch.manual_seed(0)
    cfg = ExpertConfig(blocks=3, width=64, heads=8, kv_heads=4, chunk=6, action_dim=5, state_dim=7, max_delay=2)
    from cotrain.expert import ActionExpert

    expert = ActionExpert(cfg, context_width=24)
    for p in expert.parameters():  # leave adaLN-zero's identity start: every path must count
        torch.nn.init.normal_(p, std=0.2)
    b = 2
    hidden = [torch.randn(b, 9, 24) for _ in range(3)]  # three different layers
    context_mask = torch.ones(b, 9, dtype=torch.bool)
    context_mask[0, 6:] = False
    args = (torch.randn(b, 6, 5), torch.rand(b, 6), torch.randn(b, 7), torch.ones(b, 7, dtype=torch.bool),
            torch.ones(b, 5, dtype=torch.bool))
    robots = torch.tensor([0, 3])
    ours = expert(*args, expert.context_kv(hidden), context_mask, robots)
    torch.testing.assert_close(ours, _naive_expert(expert, *args, hidden, context_mask, robots), atol=1e-4, rtol=1e-4)
    # swapping two layers changes the result: each block reads its own depth
    swapped = [hidden[1], hidden[0], hidden[2]]
    assert not torch.allclose(ours, expert(*args, expert.context_kv(swapped), context_mask, robots))
    # and the robot token is read: another embodiment, another flow
    assert not torch.allclose(ours[1], expert(*args, expert.context_kv(hidden), context_mask, torch.tensor([0, 1]))[1])
    assert not any("source" in name for name in expert.state_dict())  # no source table: checkpoints as before


def test_the_source_token_is_added_to_the_robot_token():
    torch.manual_seed(1)
    cfg = ExpertConfig(blocks=2, width=32, heads=4, kv_heads=2, chunk=4, action_dim=3, state_dim=5, max_delay=1, sources=2)
    from cotrain.expert import ActionExpert

    expert = ActionExpert(cfg, context_width=16)
    for p in expert.parameters():
        torch.nn.init.normal_(p, std=0.2)
    b = 2
    hidden = [torch.randn(b, 6, 16) for _ in range(2)]
    args = (torch.randn(b, 4, 3), torch.rand(b, 4), torch.randn(b, 5), torch.ones(b, 5, dtype=torch.bool),
            torch.ones(b, 3, dtype=torch.bool), expert.context_kv(hidden), None)
    robots, sources = torch.tensor([0, 0]), torch.tensor([0, 1])
    ours = expert(*args, robots, sources)
    torch.testing.assert_close(ours, _naive_expert(expert, *args[:5], hidden, None, robots, sources), atol=1e-4, rtol=1e-4)
    # the same observation from the other source, another flow; no source given reads as the robot's
    assert not torch.allclose(ours[0], ours[1])
    torch.testing.assert_close(expert(*args, robots), expert(*args, robots, torch.tensor([0, 0])))


def test_paper_configuration_is_about_five_billion_parameters():
    counts = parameter_counts(PRESETS["paper"])
    assert 4.3e9 < counts["backbone"] < 4.6e9  # Qwen3-VL-4B
    assert 0.4e9 < counts["expert"] < 0.55e9
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "model-info", "--preset", "paper", "--json"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["total"] == counts["total"]


def test_model_info_prints_the_cpu_presets_in_millions():
    # in billions with three decimals the CPU presets read 0.000 B or 0.003 B: no count at all
    total = parameter_counts(PRESETS["mini"])["total"]
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "model-info", "--preset", "mini"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == f"total: {total / 1e6:.2f} M parameters"
    assert 2e6 < total < 3e6


TINY_QWEN = {
    "text_config": {"hidden_size": 64, "intermediate_size": 128, "num_hidden_layers": 4, "num_attention_heads": 4,
                    "num_key_value_heads": 2, "head_dim": 16, "vocab_size": 1000,
                    "rope_parameters": {"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [4, 2, 2],
                                        "mrope_interleaved": True}},
    "vision_config": {"depth": 2, "hidden_size": 32, "intermediate_size": 64, "num_heads": 2, "out_hidden_size": 64,
                      "patch_size": 16, "spatial_merge_size": 2, "temporal_patch_size": 2,
                      "deepstack_visual_indexes": [0, 1], "num_position_embeddings": 64},
    "image_token_id": 900, "video_token_id": 901, "vision_start_token_id": 902, "vision_end_token_id": 903,
}


def test_qwen3vl_backbone_from_a_local_folder(tmp_path):
    pytest.importorskip("transformers")
    torch.manual_seed(0)
    expert = ExpertConfig(blocks=2, width=64, heads=4, kv_heads=2, chunk=8, max_delay=3)
    model = XR2(ModelConfig(BackboneConfig(kind="qwen3vl", exposed_layers=2, qwen3vl_config=TINY_QWEN), expert))
    model.backbone.model.save_pretrained(tmp_path / "qwen")
    local = XR2(ModelConfig(BackboneConfig(kind="qwen3vl", exposed_layers=2, path=str(tmp_path / "qwen")), expert))
    assert local.backbone.expose == [2, 4]  # evenly spaced, ending at the last layer
    obs = _observation(local.config, batch=2, image_size=64)
    obs.tokens = obs.tokens % 800
    out = local.backbone(obs.images, obs.camera_mask, obs.tokens, obs.token_mask)
    # sample 0 lacks the head camera: 2 images x (1 start + 4 merged patches) + 6 text tokens
    assert out.mask.sum(1).tolist() == [16, 21]
    reference = model.backbone(obs.images, obs.camera_mask, obs.tokens, obs.token_mask)
    torch.testing.assert_close(out.hidden_states[-1], reference.hidden_states[-1])
    actions = torch.randn(2, 8, 25)
    loss = local.loss(obs, actions, torch.ones(2, 25, dtype=torch.bool), torch.ones(2, 8, dtype=torch.bool))
    loss.backward()
    assert torch.isfinite(loss)
    assert local.backbone.model.model.language_model.layers[0].self_attn.q_proj.weight.grad is not None


@pytest.mark.parametrize("image_size", [40, 48])
def test_a_qwen3vl_image_size_off_its_patch_grid_is_refused_in_one_sentence(image_size):
    pytest.importorskip("transformers")
    expert = ExpertConfig(blocks=2, width=64, heads=4, kv_heads=2, chunk=8, max_delay=3)
    with pytest.raises(ValueError, match=f"multiple of this Qwen3-VL's patch x merge, 32 px \\(got {image_size}\\)"):
        XR2(ModelConfig(BackboneConfig(kind="qwen3vl", exposed_layers=2, qwen3vl_config=TINY_QWEN,
                                       image_size=image_size), expert))


def test_a_qwen3vl_folder_with_pickled_weights_is_never_torch_loaded(tmp_path, monkeypatch):
    pytest.importorskip("transformers")
    expert = ExpertConfig(blocks=2, width=64, heads=4, kv_heads=2, chunk=8, max_delay=3)
    model = XR2(ModelConfig(BackboneConfig(kind="qwen3vl", exposed_layers=2, qwen3vl_config=TINY_QWEN), expert))
    folder = tmp_path / "qwen-bin"
    model.backbone.model.config.save_pretrained(folder)
    torch.save(model.backbone.model.state_dict(), folder / "pytorch_model.bin")  # what older checkpoints ship

    def refuse(*args, **kwargs):
        raise AssertionError("torch.load was called on a pickle")

    monkeypatch.setattr(torch, "load", refuse)
    with pytest.raises(OSError, match="safetensors"):
        XR2(ModelConfig(BackboneConfig(kind="qwen3vl", exposed_layers=2, path=str(folder)), expert))
