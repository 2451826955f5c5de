"""Training checkpoints, nothing pickled: safetensors for weights, EMA, optimiser state and
normalisation statistics; JSON for configs and counters.

    <dir>/step-000100/model.safetensors  config.json  ema.safetensors  optimiser.safetensors
                      normaliser.safetensors  trainer.json
    <dir>/latest                           name of the newest complete checkpoint
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import torch

from cotrain.data import Normaliser


def _optimiser_tensors(optimiser: torch.optim.Optimizer) -> tuple[dict, dict]:
    state = optimiser.state_dict()
    tensors = {}
    for index, slots in state["state"].items():
        for name, value in slots.items():
            tensors[f"{index}.{name}"] = value if torch.is_tensor(value) else torch.tensor(value)
    return tensors, {"param_groups": state["param_groups"]}


def save_checkpoint(folder: Path, model, ema: dict | None, optimiser, normaliser, step: int, extra: dict) -> Path:
    from safetensors.numpy import save_file as save_numpy
    from safetensors.torch import save_file

    folder = Path(folder)
    target = folder / f"step-{step:06d}"
    staging = folder / f".step-{step:06d}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    model.save(staging, extra=extra)
    if ema is not None:
        save_file({k: v.cpu().contiguous() for k, v in ema.items()}, str(staging / "ema.safetensors"))
    tensors, groups = _optimiser_tensors(optimiser)
    save_file({k: v.cpu().contiguous() for k, v in tensors.items()}, str(staging / "optimiser.safetensors"))
    save_numpy(normaliser.tensors(), str(staging / "normaliser.safetensors"))
    (staging / "trainer.json").write_text(json.dumps({"step": step, **groups}))
    shutil.rmtree(target, ignore_errors=True)
    staging.rename(target)
    (folder / "latest").write_text(target.name)
    return target


def latest_checkpoint(folder: Path) -> Path | None:
    marker = Path(folder) / "latest"
    if not marker.exists():
        return None
    path = Path(folder) / marker.read_text().strip()
    return path if (path / "trainer.json").exists() else None


def load_checkpoint(path: Path, model, optimiser=None) -> tuple[int, dict | None, object]:
    """Weights into `model` (and optimiser state); returns (step, ema tensors or None, normaliser)."""
    from safetensors.numpy import load_file as load_numpy
    from safetensors.torch import load_file

    path = Path(path)
    model.load_state_dict(load_file(str(path / "model.safetensors")))
    trainer = json.loads((path / "trainer.json").read_text())
    if optimiser is not None:
        flat = load_file(str(path / "optimiser.safetensors"))
        state: dict[int, dict] = {}
        for name, value in flat.items():
            index, slot = name.split(".", 1)
            state.setdefault(int(index), {})[slot] = value
        optimiser.load_state_dict({"state": state, "param_groups": trainer["param_groups"]})
    ema = load_file(str(path / "ema.safetensors")) if (path / "ema.safetensors").exists() else None
    normaliser = Normaliser.from_tensors({k: np.asarray(v) for k, v in load_numpy(str(path / "normaliser.safetensors")).items()})
    return int(trainer["step"]), ema, normaliser
