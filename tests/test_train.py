"""Co-training runs: config errors, loss goes down, exact resume, masks and normalisation, DDP on gloo."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cotrain.train_config import ConfigError, load_train_config

sys.path.insert(0, str(Path(__file__).parent))  # tests/foreign_dataset.py


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    from umi2robot.convert.batch import convert_batch
    from umi2robot.pipeline import PipelineConfig, VideoSettings
    from umi2robot.synth.generate import SynthConfig, synthesize
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    root = tmp_path_factory.mktemp("train")
    write_robot_demos(root / "robot", RobotDemoConfig(episodes=2, dagger_rollouts=1, seconds=5.0, resolution=32,
                                                      codec="h264"))
    session = synthesize(root / "session", SynthConfig(seed=4, seconds=5.0, resolution=160))
    result = convert_batch([session], root / "umi", PipelineConfig(trajectory="ground_truth", video=VideoSettings(codec="h264", resolution=32)),
                           workers=1)
    assert not result.failed
    return root


def _config(root: Path, tmp: Path, **overrides):
    data = {"datasets": [{"path": str(root / "robot"), "source": "robot"}, {"path": str(root / "umi"), "source": "umi"}],
            "mixture": {"umi_share": 0.4}, "model": {"preset": "tiny", "backbone": {"image_size": 32}},
            "batch_size": 4, "steps": 6, "checkpoint_dir": str(tmp / "ckpt"), "eval": {"held_out_episodes": 1,
                                                                                       "max_frames": 8},
            "threads": 1, "optimiser": {"warmup_steps": 2}}
    data.update(overrides)
    return load_train_config(None, data=data)


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="batch_sise"):
        load_train_config(None, data={"datasets": [{"path": "x", "source": "robot"}], "batch_sise": 4})
    with pytest.raises(ConfigError, match="steps"):
        load_train_config(None, data={"datasets": [{"path": "x", "source": "robot"}], "steps": "many"})
    with pytest.raises(ConfigError, match="source"):
        load_train_config(None, data={"datasets": [{"path": "x", "source": "youtube"}]})
    config = load_train_config(None, ["steps=7", "mixture.umi_share=0.25", "datasets.0.path=y"],
                               data={"datasets": [{"path": "x", "source": "robot"}]})
    assert config.steps == 7 and config.mixture.umi_share == 0.25 and config.datasets[0].path == "y"


def test_batches_mask_what_a_source_lacks(datasets):
    from cotrain.data import CAMERA_SLOTS, Normaliser, load_episodes, make_batch
    from cotrain.train_config import DatasetEntry, NormalisationConfig

    robot, _ = load_episodes(DatasetEntry(path=str(datasets / "robot"), source="robot"), 32)
    umi, _ = load_episodes(DatasetEntry(path=str(datasets / "umi"), source="umi"), 32)
    norm = Normaliser.fit(robot + umi, NormalisationConfig())
    obs, actions, action_mask, frame_mask = make_batch([(umi[0], 0), (robot[0], len(robot[0]) - 2)], norm, 8, 512)
    assert obs.source.tolist() == [1, 0]  # the source token's index: UMI 1, robot 0
    head = CAMERA_SLOTS.index("head")
    assert not obs.camera_mask[0, head] and obs.camera_mask[1, head]  # UMI has no head camera
    assert float(obs.images[0, head].abs().sum()) == 0.0
    assert not obs.state_mask[0].all() and obs.state_mask[1].all()  # UMI: wheel effort not measured
    assert frame_mask[1].sum() == 2  # the chunk runs past the episode's end
    # normalisation: robot actions land in about [-1, 1]; a constant dim is centred, not blown up
    y = norm.normalise("x2w/robot", "action", robot[0].actions)
    assert np.nanpercentile(np.abs(y), 98) <= 1.2
    constant = np.flatnonzero(np.ptp(np.concatenate([e.actions for e in robot]), axis=0) < 1e-6)
    if len(constant):
        assert np.abs(y[:, constant]).max() < 1e-3
    # pooled statistics: one set per embodiment, the pooled quantiles of robot and UMI together
    pooled = Normaliser.fit(robot + umi, NormalisationConfig(per_source=False))
    for kind in ("action", "state"):
        np.testing.assert_array_equal(pooled.centre["x2w/robot"][kind], pooled.centre["x2w/umi"][kind])
    both = np.concatenate([e.actions for e in robot + umi])[:, 0]
    lo, hi = np.quantile(both, [0.01, 0.99])
    assert pooled.centre["x2w/umi"]["action"][0] == pytest.approx((lo + hi) / 2, abs=1e-6)
    assert not np.allclose(norm.centre["x2w/robot"]["action"], norm.centre["x2w/umi"]["action"])
    # DAgger corrections are the robot's own data: fitted with it, normalised as it is served
    dagger, _ = load_episodes(DatasetEntry(path=str(datasets / "robot"), source="dagger"), 32)
    assert dagger[0].source == "dagger"
    served = Normaliser.fit(robot + dagger, NormalisationConfig())
    assert set(served.centre) == {"x2w/robot"}
    obs, actions, _, _ = make_batch([(dagger[0], 3), (robot[0], 3)], served, 8, 512)
    np.testing.assert_array_equal(actions[0].numpy(), actions[1].numpy())  # the same frame, the same numbers
    assert obs.source.tolist() == [0, 0]  # and the robot's source token


def test_a_policy_serves_its_source_token(datasets, tmp_path):
    """With a source table the policy served as UMI answers otherwise than served as the robot, the
    statistics being pooled, so the token is the only difference; without one the two are the same."""
    from cotrain.policy import Policy
    from cotrain.train import train

    def chunks(folder, **model):
        config = _config(datasets, tmp_path / folder, steps=40, ema=None, normalisation={"per_source": False},
                         optimiser={"warmup_steps": 2, "lr": 3e-3},
                         model={"preset": "tiny", "backbone": {"image_size": 32}, "expert": model})
        checkpoint = train(config, log=lambda *a: None).checkpoint
        observation = {"images": {"head": np.full((32, 32, 3), 90, np.uint8)}, "state": np.zeros(89), "task": "fold"}
        served = {source: Policy.load(checkpoint, source=source) for source in ("robot", "umi")}
        assert [p.source for p in served.values()] == [0, 1]
        return {source: policy(observation) for source, policy in served.items()}

    with_token = chunks("token", sources=2)
    assert np.abs(with_token["robot"] - with_token["umi"]).max() > 1e-3
    without = chunks("none")
    np.testing.assert_allclose(without["robot"], without["umi"], atol=1e-6)


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="checks the message a machine without a GPU gives")
def test_cuda_without_a_gpu_is_one_sentence(datasets, tmp_path):
    from cotrain.train import train

    with pytest.raises(ValueError, match="torch sees no GPU"):
        train(_config(datasets, tmp_path, device="cuda"), log=lambda *a: None)


def test_training_reduces_the_loss(datasets, tmp_path):
    from cotrain.train import train

    config = _config(datasets, tmp_path, steps=100, optimiser={"lr": 3e-3, "warmup_steps": 5})
    result = train(config, log=lambda *a: None)
    assert np.mean(result.losses[-10:]) < 0.6 * np.mean(result.losses[:10])
    assert (tmp_path / "ckpt" / "curves.png").stat().st_size > 1000
    assert result.evaluation and set(result.evaluation["chunk"]) >= {"left_arm", "right_arm", "grippers", "wheels"}


def test_delta_actions_round_trip_through_training_and_the_policy(datasets, tmp_path):
    from cotrain.data import load_episodes
    from cotrain.policy import Policy
    from cotrain.train import train
    from cotrain.train_config import DatasetEntry
    from cotrain.transforms import action_transform

    t = action_transform("delta", "x2w")
    robot, _ = load_episodes(DatasetEntry(path=str(datasets / "robot"), source="robot"), 32)
    ep = robot[0]
    chunk, state = ep.actions[5:13], ep.states[5]
    delta = t.encode(chunk, state)
    np.testing.assert_allclose(t.decode(delta, state), chunk, atol=1e-6)
    from umi2robot.embodiment import load_embodiment

    emb = load_embodiment("x2w")
    grippers = [emb.joints.index(g.joint) for g in emb.spec.grippers.values()]
    arms = [j for j in range(22) if j not in grippers]
    assert np.abs(delta[0, arms]).max() < 0.1 < np.abs(chunk[0, arms]).max()  # the next target is near the pose
    np.testing.assert_array_equal(delta[:, 22:], chunk[:, 22:])  # wheel velocities stay absolute
    np.testing.assert_array_equal(delta[:, grippers], chunk[:, grippers])  # and the grippers' targets (openpi's mask)
    result = train(_config(datasets, tmp_path, actions="delta"), log=lambda *a: None)
    policy = Policy.load(result.checkpoint)
    assert policy.transform.kind == "delta"
    images = {s: ep.images[s][5] for s in ep.images}
    prefix = ep.actions[5:7].astype(np.float64)
    out = policy({"images": images, "state": state, "task": ep.task}, prefix)
    np.testing.assert_array_equal(out[:2], prefix)
    assert np.abs(out[2:, :22] - state[:22]).max() < 3.0  # decoded around the pose, in joint units
    # a delta checkpoint that does not record its convention (made before the grippers stayed absolute) is refused
    import json

    from cotrain.policy import CheckpointError

    config_path = result.checkpoint / "config.json"
    saved = json.loads(config_path.read_text())
    del saved["action_transforms"]
    config_path.write_text(json.dumps(saved))
    with pytest.raises(CheckpointError, match="another convention"):
        Policy.load(result.checkpoint)


def test_state_blocks_hide_velocities_in_training_and_serving(datasets, tmp_path):
    from cotrain.data import load_episodes
    from cotrain.policy import Policy
    from cotrain.train import train
    from cotrain.train_config import DatasetEntry
    from umi2robot.embodiment import load_embodiment

    seen = ["joint_position", "left_ee_pose", "right_ee_pose", "wheel_position"]
    with pytest.raises(ValueError, match="joint_speed not in the x2w state"):
        train(_config(datasets, tmp_path, state_blocks=["joint_position", "joint_speed"]), log=lambda *a: None)
    state = load_embodiment("x2w").state
    expected = np.zeros(89, bool)
    for name in seen:
        expected[state.block(name).slice] = True
    ep = load_episodes(DatasetEntry(path=str(datasets / "robot"), source="robot"), 32)[0][0]
    observation = {"images": {s: ep.images[s][5] for s in ep.images}, "state": ep.states[5].astype(np.float64), "task": ep.task}
    moving = dict(observation, state=observation["state"].copy())
    moving["state"][state.block("joint_velocity").slice] += 2.0  # the arm now "moves" at 2 rad/s

    def served(policy):
        """What the expert is given of each observation's state, and the chunks."""
        given, sample = [], policy.model.sample
        policy.model.sample = lambda obs, *a, **k: given.append((obs.state[0].numpy(), obs.state_mask[0].numpy())) or sample(obs, *a, **k)
        chunks = []
        for obs in (observation, moving):
            policy.generator.manual_seed(0)
            chunks.append(policy(obs))
        return given, chunks

    hidden = Policy.load(train(_config(datasets, tmp_path, state_blocks=seen), log=lambda *a: None).checkpoint)
    np.testing.assert_array_equal(hidden.state_seen, expected)
    given, chunks = served(hidden)
    for normed, mask in given:
        np.testing.assert_array_equal(mask, expected & np.isfinite(ep.states[5]))
        assert not normed[~expected].any()  # hidden dims reach the expert as masked zeros
    np.testing.assert_array_equal(chunks[0], chunks[1])  # so what the model never saw cannot steer it
    given, _ = served(Policy.load(train(_config(datasets, tmp_path / "all"), log=lambda *a: None).checkpoint))
    velocity = state.block("joint_velocity").slice
    assert given[0][1][velocity].all() and not np.allclose(given[0][0][velocity], given[1][0][velocity])  # by default it sees them


def test_a_policy_reads_only_the_cameras_it_was_trained_on(datasets, tmp_path):
    """Trained with the robot's head camera left out (as UMI has none), the policy says so in its spec and a
    head image sent to it reaches the model masked and changes nothing; trained with it, the image is read."""
    from cotrain.data import load_episodes
    from cotrain.policy import Policy
    from cotrain.train import train
    from cotrain.train_config import DatasetEntry

    wrists = {"left_wrist": "observation.images.left_wrist", "right_wrist": "observation.images.right_wrist"}
    ep = load_episodes(DatasetEntry(path=str(datasets / "robot"), source="robot"), 32)[0][0]
    observation = {"images": {s: ep.images[s][5] for s in ep.images}, "state": ep.states[5].astype(np.float64), "task": ep.task}
    other_head = dict(observation, images={**observation["images"], "head": 255 - observation["images"]["head"]})

    def chunks(policy):
        out = []
        for obs in (observation, other_head):
            policy.generator.manual_seed(0)
            out.append(policy(obs))
        return out

    robot = {"path": str(datasets / "robot"), "source": "robot"}
    umi = {"path": str(datasets / "umi"), "source": "umi"}
    wrist_only = Policy.load(train(_config(datasets, tmp_path / "wrists", datasets=[{**robot, "keys": {"cameras": wrists}}, umi], ema=None),
                                   log=lambda *a: None).checkpoint)
    assert wrist_only.spec.cameras == ("left_wrist", "right_wrist")
    given, sample = [], wrist_only.model.sample
    wrist_only.model.sample = lambda obs, *a, **k: given.append(obs.camera_mask[0].tolist()) or sample(obs, *a, **k)
    same = chunks(wrist_only)
    np.testing.assert_array_equal(same[0], same[1])
    assert given == [[False, True, True]] * 2  # the head slot reaches the model masked, as a UMI frame's does
    every = Policy.load(train(_config(datasets, tmp_path / "all", ema=None), log=lambda *a: None).checkpoint)
    assert every.spec.cameras == ("head", "left_wrist", "right_wrist")
    given, sample = [], every.model.sample
    every.model.sample = lambda obs, *a, **k: given.append(obs.camera_mask[0].tolist()) or sample(obs, *a, **k)
    differ = chunks(every)
    assert given == [[True, True, True]] * 2 and not np.array_equal(differ[0], differ[1])


def test_state_noise_perturbs_only_the_seen_state_of_training_samples(datasets, tmp_path, monkeypatch):
    from cotrain.model import XR2
    from cotrain.train import train

    given = []
    loss = XR2.loss
    monkeypatch.setattr(XR2, "loss", lambda self, obs, actions, *a, **k: given.append(
        (obs.state.clone(), obs.state_mask.clone(), actions.clone())) or loss(self, obs, actions, *a, **k))

    def batches(folder, **noise):
        given.clear()
        train(_config(datasets, tmp_path / folder, steps=3, batch_size=16, **noise), log=lambda *a: None)
        return list(given)

    clean, noisy = batches("clean"), batches("noisy", state_noise=0.5)
    for (c, m, ca), (n, nm, na) in zip(clean, noisy):
        np.testing.assert_array_equal(ca.numpy(), na.numpy())  # the same samples, their targets unchanged
        np.testing.assert_array_equal(m.numpy(), nm.numpy())
        assert (n[~m] == 0).all()  # what a source lacks stays masked and zero
    difference = np.concatenate([(n - c)[m].numpy() for (c, m, _), (n, _, _) in zip(clean, noisy)])
    assert len(difference) > 3000 and 0.45 < difference.std() < 0.55 and abs(difference.mean()) < 0.05


def test_post_training_starts_from_the_checkpoint(datasets, tmp_path):
    from safetensors.torch import load_file

    from cotrain.checkpoint import load_checkpoint
    from cotrain.model import XR2
    from cotrain.train import train

    robot = [{"path": str(datasets / "robot"), "source": "robot"}]
    # no EMA here: over 60 steps an EMA of 0.99 would still be half the initial weights
    trained = train(_config(datasets, tmp_path / "a", datasets=robot, steps=60, ema=None,
                            optimiser={"lr": 3e-3, "warmup_steps": 5}), log=lambda *a: None)
    fresh = train(_config(datasets, tmp_path / "b", datasets=robot, steps=5), log=lambda *a: None)
    post = train(_config(datasets, tmp_path / "c", datasets=robot, steps=5, init_from=str(trained.checkpoint)), log=lambda *a: None)
    assert post.first_step == 0  # a fresh step count, not a resume
    # it starts where the checkpoint left off, not from scratch
    assert np.mean(post.losses) < 0.7 * np.mean(fresh.losses)
    assert np.mean(post.losses) < 1.5 * np.mean(trained.losses[-10:])
    _, _, before = load_checkpoint(trained.checkpoint, XR2.load(trained.checkpoint))
    _, _, after = load_checkpoint(post.checkpoint, XR2.load(post.checkpoint))
    np.testing.assert_array_equal(after.centre["x2w/robot"]["action"], before.centre["x2w/robot"]["action"])
    both = train(_config(datasets, tmp_path / "g", steps=1, init_from=str(trained.checkpoint)), log=lambda *a: None)
    _, _, mixed = load_checkpoint(both.checkpoint, XR2.load(both.checkpoint))
    assert set(mixed.centre) - set(before.centre)  # the UMI data's group: fitted fresh
    np.testing.assert_array_equal(mixed.centre["x2w/robot"]["state"], before.centre["x2w/robot"]["state"])
    # what it starts from is the checkpoint's served weights, its EMA where it has one: one step at a
    # vanishing rate leaves them as they were
    with_ema = train(_config(datasets, tmp_path / "d", datasets=robot, steps=3), log=lambda *a: None).checkpoint
    still = train(_config(datasets, tmp_path / "e", datasets=robot, steps=1, ema=None, init_from=str(with_ema),
                          optimiser={"lr": 1e-12, "warmup_steps": 0}), log=lambda *a: None)
    ema, weights = load_file(str(with_ema / "ema.safetensors")), load_file(str(still.checkpoint / "model.safetensors"))
    raw = load_file(str(with_ema / "model.safetensors"))
    moved = [n for n in ema if not np.allclose(raw[n].numpy(), ema[n].numpy())]
    assert moved  # the EMA differs from the raw weights, so the check below tells them apart
    for name in moved:
        np.testing.assert_allclose(weights[name].numpy(), ema[name].numpy(), atol=1e-6)
    with pytest.raises(ValueError, match="do not fit"):
        train(_config(datasets, tmp_path / "h", init_from=str(trained.checkpoint), model={
            "preset": "mini", "backbone": {"image_size": 32}}), log=lambda *a: None)
    with pytest.raises(ValueError, match="predicts absolute actions"):
        train(_config(datasets, tmp_path / "f", actions="delta", init_from=str(trained.checkpoint)), log=lambda *a: None)


def test_resume_reproduces_the_next_losses(datasets, tmp_path):
    from cotrain.train import train

    straight = train(_config(datasets, tmp_path / "a", checkpoint_every=3), log=lambda *a: None).losses
    train(_config(datasets, tmp_path / "b", steps=3), log=lambda *a: None)
    resumed = train(_config(datasets, tmp_path / "b", steps=6), log=lambda *a: None)
    assert resumed.first_step == 3
    np.testing.assert_allclose(resumed.losses, straight[3:], rtol=1e-5)


def test_training_tells_the_sampler_how_far_it_is(datasets, tmp_path, monkeypatch):
    from cotrain.mixture import MixtureSampler
    from cotrain.train import train

    seen = []
    draw = MixtureSampler.draw
    monkeypatch.setattr(MixtureSampler, "draw", lambda self, rng, progress=0.0: seen.append(progress) or
                        draw(self, rng, progress))
    config = _config(datasets, tmp_path, mixture={"umi_share": 0.4, "umi_share_decay": 0.5})
    assert config.mixture.umi_share_decay == 0.5
    train(config, log=lambda *a: None)
    assert sorted(set(seen)) == pytest.approx([k / 6 for k in range(6)])  # a step's draws at its step / steps
    with pytest.raises(ConfigError, match="umi_share_decay"):
        _config(datasets, tmp_path, mixture={"umi_share": 0.4, "umi_share_decay": 2})


def test_two_process_ddp_on_gloo(datasets, tmp_path):
    import yaml

    config = _config(datasets, tmp_path, steps=2).model_dump()
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(config))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
                          "-m", "umi2robot.cli", "train", "--config", str(path)], capture_output=True, text=True,
                         timeout=300, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "ckpt" / "step-000002" / "model.safetensors").exists()


def test_a_dataset_from_elsewhere_image_stored_at_50_fps(datasets, tmp_path):
    """A foreign LeRobot dataset (images in the parquet, 50 fps, robot_type 'aloha'): its embodiment
    is checked before anything loads, and once named generic it reads, resampled onto 30 Hz."""
    from foreign_dataset import write_foreign_dataset

    from cotrain.train import load_data

    foreign = write_foreign_dataset(tmp_path / "aloha", episodes=2, frames=50)
    entry = {"path": str(foreign), "source": "robot", "keys": {"cameras": {"head": "observation.images.cam_high"}}}
    config = _config(datasets, tmp_path, datasets=[entry])
    with pytest.raises(ValueError, match=r"robot_type 'aloha' is not an embodiment umi2robot knows.*'generic'"):
        load_data(config, 32)
    config = _config(datasets, tmp_path, datasets=[{**entry, "embodiment": "generic"}], actions="delta")
    with pytest.raises(ValueError, match="delta needs each robot's joint layout, and aloha is generic"):
        load_data(config, 32)
    wrong = _config(datasets, tmp_path, datasets=[{**entry, "embodiment": "x2w"}])
    with pytest.raises(ValueError, match="'x2w' has a 25-D action, the dataset's 'action' is 14-D"):
        load_data(wrong, 32)
    data = load_data(_config(datasets, tmp_path, datasets=[{**entry, "embodiment": "generic"}],
                             eval={"held_out_episodes": 0}), 32)
    (ep,) = [e for e in data.episodes if e.name.endswith("#0")]
    assert len(ep) == 30 and ep.embodiment == "aloha"  # 50 frames at 50 fps: 0.98 s, 30 frames at 30 Hz
    # linear resampling: frame k at 30 Hz lies between source frames; the sine is smooth, so close
    t = np.arange(30) / 30
    truth = 0.4 * np.sin(2 * np.pi * 0.5 * t[:, None] + np.linspace(0, 1, 14)[None])
    np.testing.assert_allclose(ep.states, truth, atol=2e-3)
    assert ep.images["head"].shape == (30, 32, 32, 3)


def test_cross_embodiment_co_training_learns_both_robots(datasets, tmp_path):
    """A 14-D robot from elsewhere and our 25-D X2W in one run: padded with masks to 25/89, one
    normaliser per robot and source, the robot as a token; the loss falls on both, and the
    checkpoint serves each robot at its own size."""
    import torch
    from foreign_dataset import write_foreign_dataset

    from cotrain.data import Normaliser, make_batch
    from cotrain.model import XR2
    from cotrain.policy import Policy
    from cotrain.train import load_data, model_config_for, train

    foreign = write_foreign_dataset(tmp_path / "aloha", episodes=4, frames=75)
    entries = [{"path": str(datasets / "robot"), "source": "robot"},
               {"path": str(foreign), "source": "robot", "embodiment": "generic",
                "keys": {"cameras": {"head": "observation.images.cam_high"}}}]
    config = _config(datasets, tmp_path, datasets=entries, steps=80, batch_size=8, ema=None,  # the live weights
                     eval={"held_out_episodes": 1, "max_frames": 8}, optimiser={"warmup_steps": 5, "lr": 3e-3})
    data = load_data(config, 32)
    assert list(data.embodiments) == ["aloha", "x2w"]
    assert {e.actions.shape[1] for e in data.episodes} == {25} and {e.states.shape[1] for e in data.episodes} == {89}
    (aloha,) = [e for e in data.episodes if e.embodiment == "aloha"][:1]
    assert aloha.action_mask[:, :14].all() and not aloha.action_mask[:, 14:].any() and not aloha.state_mask[:, 14:].any()

    def losses(model, normaliser):
        out = {}
        for name in data.embodiments:
            eps = [e for e in data.episodes if e.embodiment == name]
            samples = [(eps[i % len(eps)], (7 * i) % (len(eps[i % len(eps)]) - 1)) for i in range(16)]
            batch = make_batch(samples, normaliser, model.config.expert.chunk, model.config.backbone.vocab_size,
                               "absolute", data.index)
            g = torch.Generator().manual_seed(5)
            with torch.no_grad():
                out[name] = float(model.loss(*batch, generator=g))
        return out

    torch.manual_seed(config.seed)
    before = losses(XR2(model_config_for(config, data.embodiments)), Normaliser.fit(data.episodes, config.normalisation))
    result = train(config, log=lambda *_: None)
    policy = {name: Policy.load(result.checkpoint, embodiment=name) for name in ("aloha", "x2w")}
    trained = policy["x2w"].model
    after = losses(trained, policy["x2w"].normaliser)
    for name in before:
        assert after[name] < 0.6 * before[name], (name, before[name], after[name])
    assert set(result.evaluation["per_embodiment"]) == {"aloha", "x2w"}
    assert "all" in result.evaluation["per_embodiment"]["aloha"]["chunk"]
    assert any("aloha: generic" in n for n in result.evaluation["notes"])
    image = np.zeros((32, 32, 3), np.uint8)
    chunk = policy["aloha"]({"images": {"head": image}, "state": np.zeros(14), "task": "wave"})
    assert chunk.shape == (8, 14) and np.isfinite(chunk).all()
    assert policy["x2w"]({"images": {"head": image}, "state": np.zeros(89), "task": "fold"}).shape == (8, 25)
    with pytest.raises(ValueError, match=r"expects \(14,\)"):
        policy["aloha"]({"images": {"head": image}, "state": np.zeros(89), "task": "wave"})


@pytest.mark.parametrize("name", ["cotrain.yaml", "cross_embodiment.yaml"])
def test_the_example_configs_are_valid(name):
    config = load_train_config(Path(__file__).parents[1] / "examples" / name)
    assert config.datasets and config.steps > 0
