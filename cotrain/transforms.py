"""What the model predicts, explicitly (openpi's style of named transforms), before normalisation.

    t = action_transform("delta", "x2w")  # the embodiment: a shipped name or a YAML path
    model_actions = t.encode(actions, state)        # (K, A) chunk, state (S,) at the chunk's first frame
    actions = t.decode(model_actions, state)

absolute: the joint targets themselves. delta: joint targets relative to the joint positions in the
observation's state (openpi's DeltaActions); wheel velocities stay absolute. With delta actions
holding still is the zero action whatever the pose, so the model need not relearn each pose's
absolute joint values from a handful of demonstrations.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from umi2robot.embodiment import EmbodimentError, load_embodiment

KINDS = ("absolute", "delta")


@dataclass(frozen=True)
class ActionTransform:
    kind: str
    action_dims: tuple[int, ...]  # action dims made relative ...
    state_dims: tuple[int, ...]  # ... to these state dims

    def encode(self, actions: np.ndarray, state: np.ndarray) -> np.ndarray:
        return actions if not self.action_dims else self._shift(actions, state, -1.0)

    def decode(self, actions: np.ndarray, state: np.ndarray) -> np.ndarray:
        return actions if not self.action_dims else self._shift(actions, state, 1.0)

    def _shift(self, actions: np.ndarray, state: np.ndarray, sign: float) -> np.ndarray:
        """actions (..., K, A) or (..., A) with state (..., S): the chosen dims moved by ± the state's."""
        out = np.array(actions, copy=True)
        offset = np.asarray(state)[..., list(self.state_dims)]
        if out.ndim == offset.ndim + 1:  # a chunk: one state for all its steps
            offset = offset[..., None, :]
        out[..., list(self.action_dims)] += sign * offset
        return out


@lru_cache(maxsize=None)
def action_transform(kind: str, layout: str | None) -> ActionTransform:
    """layout: the embodiment (a shipped name or a YAML path); None: a generic robot, absolute only."""
    if kind not in KINDS:
        raise ValueError(f"unknown action representation {kind!r}; use {' or '.join(KINDS)}")
    if kind == "absolute":
        return ActionTransform(kind, (), ())
    if layout is None:
        raise ValueError("delta actions need the embodiment's joint layout, and a generic embodiment has none "
                         "(train it with actions: absolute, or give the dataset an embodiment YAML)")

    try:
        emb = load_embodiment(layout)
    except (EmbodimentError, FileNotFoundError, OSError) as e:
        raise ValueError(f"delta actions need the embodiment's layout, and {layout!r} has none: {e}") from None
    a, s = emb.action.block("joint_position").slice, emb.state.block("joint_position").slice
    return ActionTransform(kind, tuple(range(a.start, a.stop)), tuple(range(s.start, s.stop)))
