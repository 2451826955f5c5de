"""The co-training loop: mixture sampling, flow-matching steps, EMA, checkpoints, exact resume, DDP.

    result = train(load_train_config("examples/cotrain.yaml"))

Every random draw of step s (which frames, the flow noise, t and the delay) comes from generators
seeded by (seed, rank, step, micro-batch), so a run resumed from a checkpoint takes exactly the
steps the uninterrupted run would have. Under `torchrun` each rank draws its own samples and DDP
averages the gradients (gloo on CPU, nccl on GPU).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from cotrain.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from cotrain.config import model_config_from
from cotrain.data import CAMERA_SLOTS, EpisodeData, Normaliser, load_episodes, make_batch, pad_episodes
from cotrain.embodiments import DataEmbodiment, check_consistent, dataset_embodiment
from cotrain.mixture import MixtureSampler, Trajectory
from cotrain.model import XR2
from cotrain.train_config import TrainConfig
from cotrain.transforms import action_transform, state_inputs
from umi2robot.dataset.reader import LeRobotV3


@dataclass
class TrainResult:
    losses: list[float]  # per optimiser step, this run
    first_step: int  # where this run started (> 0 when resumed)
    checkpoint: Path | None
    evaluation: dict | None


def _distributed() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (torch.distributed.get_rank() if world > 1 else 0), world


def resolved_device(want: str) -> str:
    """auto → cuda when torch sees a GPU, else cpu; a cuda device without a GPU is a ValueError."""
    if want == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if torch.device(want).type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device: {want}, but torch sees no GPU (torch.cuda.is_available() is False)")
    return want


def training_device(config: TrainConfig) -> torch.device:
    """The run's device: config.device, auto → CUDA when available; under torchrun, the rank's own GPU."""
    if resolved_device(config.device) == "cpu":
        return torch.device("cpu")
    device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    torch.cuda.set_device(device)
    return device


def learning_rate(config: TrainConfig, step: int) -> float:
    o = config.optimiser
    if step < o.warmup_steps:
        return o.lr * (step + 1) / o.warmup_steps
    if o.schedule == "constant":
        return o.lr
    progress = (step - o.warmup_steps) / max(1, config.steps - o.warmup_steps)
    return o.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


@dataclass
class RunData:
    episodes: list[EpisodeData]  # training episodes, padded to the run's largest action/state sizes
    held_out: list[EpisodeData]
    embodiments: dict[str, DataEmbodiment]  # by name, sorted: a name's rank is its token index

    @property
    def index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.embodiments)}


def resolve_embodiments(config: TrainConfig) -> tuple[list[DataEmbodiment], dict[str, DataEmbodiment]]:
    """Each dataset entry's embodiment (eval.dataset last) and the run's robots by name, checked
    before anything is loaded."""
    entries = [(f"datasets[{i}]", d) for i, d in enumerate(config.datasets)]
    if config.eval.dataset is not None:
        entries.append(("eval.dataset", config.eval.dataset))
    found = [dataset_embodiment(entry, LeRobotV3(entry.path), where) for where, entry in entries]
    by_name = check_consistent(found)
    generic = sorted(name for name, e in by_name.items() if e.layout is None)
    if config.actions == "delta" and generic:
        raise ValueError(f"actions: delta needs each robot's joint layout, and {', '.join(generic)} is generic "
                         "(use actions: absolute, or give those datasets an embodiment YAML)")
    return found, by_name


def _hide_state(episodes: list[EpisodeData], config: TrainConfig, emb: DataEmbodiment) -> list[EpisodeData]:
    """The episodes with the state blocks the model must not see (config.state_blocks) masked."""
    seen = state_inputs(config.state_blocks, emb.layout, emb.state_dim)
    for episode in episodes:
        episode.state_mask &= seen
    return episodes


def load_data(config: TrainConfig, image_size: int, progress=None) -> RunData:
    found, embodiments = resolve_embodiments(config)
    train_eps, held_out = [], []
    for entry, emb in zip(config.datasets, found):
        keep = config.eval.held_out_episodes if entry.source == "robot" else 0
        a, b = load_episodes(entry, image_size, keep, progress, emb, config.fps)
        train_eps += _hide_state(a, config, emb)
        held_out += _hide_state(b, config, emb)
    if config.eval.dataset is not None:
        extra = load_episodes(config.eval.dataset, image_size, 0, progress, found[-1], config.fps)[0]
        held_out += _hide_state(extra, config, found[-1])
    if not train_eps:
        raise ValueError("the datasets leave no training episodes (all held out?)")
    action_dim = max(e.action_dim for e in embodiments.values())
    state_dim = max(e.state_dim for e in embodiments.values())
    return RunData(pad_episodes(train_eps, action_dim, state_dim), pad_episodes(held_out, action_dim, state_dim),
                   embodiments)


def _sampler(config: TrainConfig, episodes: list[EpisodeData]) -> MixtureSampler:
    trajectories = [Trajectory(e.source, len(e), e.subtasks[0] or e.task, key=i) for i, e in enumerate(episodes)]
    m = config.mixture
    return MixtureSampler(trajectories, m.umi_share, m.dagger_to_expert, m.subtask_weights, m.umi_share_decay)


def model_config_for(config: TrainConfig, embodiments: dict[str, DataEmbodiment]):
    """The preset with the run's action/state sizes: the largest embodiment's, unless set (then at least that)."""
    overrides = config.model.model_dump(exclude={"preset"})
    expert = dict(overrides.get("expert") or {})
    need_a = max(e.action_dim for e in embodiments.values())
    need_s = max(e.state_dim for e in embodiments.values())
    given_a, given_s = expert.get("action_dim", need_a), expert.get("state_dim", need_s)
    if given_a < need_a or given_s < need_s:
        raise ValueError(f"model.expert action_dim/state_dim {given_a}/{given_s} are smaller than the datasets' "
                         f"{need_a}/{need_s} ({', '.join(f'{n} {e.action_dim}/{e.state_dim}' for n, e in embodiments.items())})")
    model_config = model_config_from(config.model.preset, {**overrides, "expert": {**expert, "action_dim": given_a,
                                                                                   "state_dim": given_s}})
    if len(embodiments) > model_config.expert.embodiments:
        raise ValueError(f"{len(embodiments)} embodiments but the model's table holds {model_config.expert.embodiments} "
                         "(set model.expert.embodiments)")
    return model_config


@dataclass
class _Run:
    """What a training run carries from step to step."""

    config: TrainConfig
    data: RunData
    model: XR2
    net: torch.nn.Module  # the model, or its DistributedDataParallel wrapper
    device: torch.device
    optimiser: torch.optim.Optimizer
    normaliser: Normaliser
    ema: dict | None  # exponential moving average of the weights (what is evaluated and served)
    sampler: MixtureSampler
    step: int
    rank: int
    world: int


def train(config: TrainConfig, resume: bool = True, progress: bool = False, log=print) -> TrainResult:
    device = training_device(config)  # before the process group: nccl needs each rank's GPU set
    rank, world = _distributed()
    if config.threads:
        torch.set_num_threads(config.threads)
    run = _start(config, resume, rank, world, device, log)
    ckpt_dir = Path(config.checkpoint_dir)
    metrics_path = ckpt_dir / "metrics.csv"
    if rank == 0:
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        if run.step == 0 or not metrics_path.exists():
            metrics_path.write_text("step,loss,lr,samples_per_s\n")
    bar = None
    if progress and rank == 0:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, initial=run.step, desc="train", unit="step")
    first_step, losses, evaluation = run.step, [], None
    extra = {"train": config.model_dump(), "embodiments": list(run.data.embodiments),
             "embodiment_specs": {n: e.to_dict() for n, e in run.data.embodiments.items()},
             # which action dims were made relative to which state dims (checked when the policy loads)
             "action_transforms": {n: action_transform(config.actions, e.layout).to_dict()
                                   for n, e in run.data.embodiments.items() if e.layout or config.actions == "absolute"},
             # the state dims the model saw (the rest masked), applied again when the policy serves
             "state_inputs": {n: np.flatnonzero(state_inputs(config.state_blocks, e.layout, e.state_dim)).tolist()
                              for n, e in run.data.embodiments.items()},
             # the camera slots some dataset fills: the policy reads only these when it serves
             "cameras": [slot for slot in CAMERA_SLOTS if any(slot in e.images for e in run.data.episodes)]}
    held_out = run.data.held_out
    while run.step < config.steps:
        start = time.perf_counter()
        lr = learning_rate(config, run.step)
        loss = _step(run, lr)
        losses.append(loss)
        rate = config.batch_size * config.grad_accumulation * world / (time.perf_counter() - start)
        if rank == 0:
            with open(metrics_path, "a") as f:
                f.write(f"{run.step},{loss:.6f},{lr:.3e},{rate:.2f}\n")
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.4f}", samples_s=f"{rate:.1f}")
            elif run.step % config.log_every == 0:
                log(f"step {run.step}/{config.steps} loss {loss:.4f} lr {lr:.2e} {rate:.1f} samples/s")
            due = config.checkpoint_every and run.step % config.checkpoint_every == 0
            if due or run.step == config.steps:
                save_checkpoint(ckpt_dir, run.model, run.ema, run.optimiser, run.normaliser, run.step, extra)
        if config.eval.every and run.step % config.eval.every == 0 and held_out and rank == 0:
            evaluation = evaluate(run.model, run.ema, run.normaliser, held_out, config, run.data.embodiments)
    if bar is not None:
        bar.close()
    if rank == 0:
        plot_metrics(metrics_path, ckpt_dir / "curves.png")
        if held_out:
            evaluation = evaluate(run.model, run.ema, run.normaliser, held_out, config, run.data.embodiments)
            (ckpt_dir / "evaluation.json").write_text(json.dumps(evaluation, indent=1))
    if world > 1:
        torch.distributed.barrier()
    return TrainResult(losses, first_step, latest_checkpoint(ckpt_dir), evaluation)


def _start(config: TrainConfig, resume: bool, rank: int, world: int, device: torch.device, log) -> _Run:
    """The data, a new model (same initial weights on every rank) and its optimiser, or the newest
    checkpoint's when resuming."""
    image_size = model_config_from(config.model.preset, config.model.model_dump(exclude={"preset"})).backbone.image_size
    data = load_data(config, image_size)
    model_config = model_config_for(config, data.embodiments)
    torch.manual_seed(config.seed)
    model = XR2(model_config).to(device)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.optimiser.lr, weight_decay=config.optimiser.weight_decay)
    normaliser = Normaliser.fit(data.episodes, config.normalisation, config.actions, model_config.expert.chunk)
    ema = {k: v.detach().clone() for k, v in model.state_dict().items()} if config.ema else None
    step = 0
    found = latest_checkpoint(Path(config.checkpoint_dir)) if resume else None
    if found is not None:
        step, ema_loaded, normaliser = load_checkpoint(found, model, optimiser)
        ema = {k: v.to(device) for k, v in ema_loaded.items()} if config.ema and ema_loaded else None
        if rank == 0:
            log(f"resumed from {found} at step {step}")
    elif config.init_from:
        normaliser = _start_from(config, model, normaliser)
        ema = {k: v.detach().clone() for k, v in model.state_dict().items()} if config.ema else None
        if rank == 0:
            log(f"post-training from {config.init_from}")
    ids = [device.index] if device.type == "cuda" else None
    net = torch.nn.parallel.DistributedDataParallel(model, device_ids=ids) if world > 1 else model
    return _Run(config, data, model, net, device, optimiser, normaliser, ema, _sampler(config, data.episodes), step,
                rank, world)


def _start_from(config: TrainConfig, model: XR2, fitted: Normaliser) -> Normaliser:
    """Post-training: the checkpoint's served weights (its EMA where it has one) into `model`; its
    statistics for the groups it has (its weights were learned on them), the fresh fit for the rest."""
    from cotrain.policy import checkpoint_folder

    folder = checkpoint_folder(config.init_from)
    saved = json.loads((folder / "config.json").read_text()).get("train", {})
    if saved.get("actions", "absolute") != config.actions:
        raise ValueError(f"init_from {folder} predicts {saved.get('actions', 'absolute')} actions; this run asks for "
                         f"{config.actions}")
    try:
        _, ema, normaliser = load_checkpoint(folder, model)
        if ema is not None:
            model.load_state_dict(ema)
    except RuntimeError as e:  # torch's size-mismatch report, one line of it
        raise ValueError(f"init_from {folder}: its weights do not fit this run's model (set the same model "
                         f"settings): {str(e).splitlines()[-1].strip()[:200]}") from None
    for group in fitted.centre:
        if group not in normaliser.centre:
            normaliser.centre[group], normaliser.half_range[group] = fitted.centre[group], fitted.half_range[group]
    return normaliser


def _step(run: _Run, lr: float) -> float:
    """One optimiser step over grad_accumulation micro-batches (each drawn from its own seeded
    generator, so a resumed run draws what the uninterrupted one did); returns the step's loss."""
    config, model = run.config, run.model
    expert = model.config.expert
    autocast = config.precision == "bf16" and run.device.type == "cuda"
    for group in run.optimiser.param_groups:
        group["lr"] = lr
    total = 0.0
    for micro in range(config.grad_accumulation):
        rng = np.random.default_rng([config.seed, run.rank, run.step, micro])
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        draws = [run.sampler.draw(rng, run.step / config.steps) for _ in range(config.batch_size)]
        obs, actions, action_mask, frame_mask = make_batch([(run.data.episodes[t.key], k) for _, t, k in draws],
                                                           run.normaliser, expert.chunk, model.config.backbone.vocab_size,
                                                           config.actions, run.data.index)
        if config.state_noise:  # drawn only when asked, so runs without it draw what they always did
            noise = torch.from_numpy(rng.normal(0.0, config.state_noise, obs.state.shape).astype(np.float32))
            obs.state = obs.state + noise * obs.state_mask
        obs = obs.to(run.device)
        actions, action_mask, frame_mask = actions.to(run.device), action_mask.to(run.device), frame_mask.to(run.device)
        last = micro == config.grad_accumulation - 1
        sync = contextlib.nullcontext() if last or run.world == 1 else run.net.no_sync()  # all-reduce once per step
        with sync, torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast):
            loss = run.net(obs, actions, action_mask, frame_mask, generator=generator) / config.grad_accumulation
            loss.backward()
        total += float(loss.detach())
    torch.nn.utils.clip_grad_norm_(model.parameters(), config.optimiser.grad_clip)
    run.optimiser.step()
    run.optimiser.zero_grad(set_to_none=True)
    if run.ema is not None:
        with torch.no_grad():
            for k, v in model.state_dict().items():
                if v.dtype.is_floating_point:
                    run.ema[k].mul_(config.ema).add_(v.detach(), alpha=1 - config.ema)
                else:
                    run.ema[k].copy_(v)
    run.step += 1
    return total


def plot_metrics(csv_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    steps = [int(r["step"]) for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    axes[0].plot(steps, [float(r["loss"]) for r in rows])
    axes[0].set(xlabel="step", ylabel="flow-matching loss", yscale="log")
    axes[1].plot(steps, [float(r["lr"]) for r in rows])
    axes[1].set(xlabel="step", ylabel="learning rate")
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


@torch.no_grad()
def evaluate(model: XR2, ema: dict | None, normaliser: Normaliser, episodes: list[EpisodeData], config: TrainConfig,
             embodiments: dict[str, DataEmbodiment]) -> dict:
    """Held-out action error (un-normalised, mean absolute) per embodiment: per dim group and per
    sub-task, at the chunk's first step and over the chunk; EMA weights when kept. With one
    embodiment its figures are also the top level; a generic one has no joint groups (said in `notes`)."""
    if ema is not None:
        live = {k: v.clone() for k, v in model.state_dict().items()}
        model.load_state_dict(ema)
    model.eval()
    index = {name: i for i, name in enumerate(embodiments)}
    per, notes = {}, []
    for name, emb in embodiments.items():
        mine = [e for e in episodes if e.embodiment == name]
        if not mine:
            continue
        if emb.layout is None:
            notes.append(f"{name}: generic embodiment, no joint groups: its error is over all {emb.action_dim} action dims")
        per[name] = _evaluate_embodiment(model, normaliser, mine, config, emb, index)
    if ema is not None:
        model.load_state_dict(live)
    model.train()
    out = dict(next(iter(per.values()))) if len(per) == 1 else {
        "overall_chunk": float(np.mean([r["overall_chunk"] for r in per.values()])),
        "episodes": sum(r["episodes"] for r in per.values())}
    return {**out, "per_embodiment": per, "notes": notes}


def _evaluate_embodiment(model: XR2, normaliser: Normaliser, episodes: list[EpisodeData], config: TrainConfig,
                         emb: DataEmbodiment, index: dict[str, int]) -> dict:
    chunk, vocab = model.config.expert.chunk, model.config.backbone.vocab_size
    device = next(model.parameters()).device
    groups = emb.action_groups()
    first, whole = {g: [] for g in groups}, {g: [] for g in groups}
    by_subtask: dict[str, list[float]] = {}
    for e_index, ep in enumerate(episodes):
        frames = np.linspace(0, len(ep) - 1, min(len(ep), config.eval.max_frames)).astype(int)
        for start in range(0, len(frames), 16):
            samples = [(ep, int(k)) for k in frames[start:start + 16]]
            # errors in the model's representation equal errors in joint targets: the state offset cancels
            obs, actions, action_mask, frame_mask = make_batch(samples, normaliser, chunk, vocab, config.actions, index)
            noise = torch.randn(actions.shape, generator=torch.Generator().manual_seed(1000 * e_index + start))
            predicted = model.sample(obs.to(device), action_mask.to(device), noise=noise).cpu().numpy()
            group_key = f"{ep.embodiment}/{ep.source}"
            truth = normaliser.unnormalise(group_key, "action", actions.numpy())[..., :emb.action_dim]
            pred = normaliser.unnormalise(group_key, "action", predicted)[..., :emb.action_dim]
            error = np.abs(pred - truth)  # (B, K, A) over this robot's own dims, padding left out
            valid = frame_mask.numpy()
            for g, idx in groups.items():
                first[g].append(error[:, 0, idx].mean(axis=1))
                whole[g].append(np.array([error[b, valid[b]][:, idx].mean() for b in range(len(samples))]))
            for (_, k), b in zip(samples, range(len(samples))):
                by_subtask.setdefault(ep.subtasks[k] or ep.task, []).append(float(error[b, valid[b]].mean()))
    return {"first_step": {g: float(np.concatenate(v).mean()) for g, v in first.items()},
            "chunk": {g: float(np.concatenate(v).mean()) for g, v in whole.items()},
            "per_subtask_chunk": {s: float(np.mean(v)) for s, v in sorted(by_subtask.items())},
            "overall_chunk": float(np.mean([x for v in by_subtask.values() for x in v])),
            "episodes": len(episodes)}
