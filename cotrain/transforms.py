"""What the model predicts, explicitly (openpi's style of named transforms), before normalisation.

    t = action_transform("delta", "x2w")  # the embodiment: a shipped name or a YAML path
    model_actions = t.encode(actions, state)        # (K, A) chunk, state (S,) at the chunk's first frame
    actions = t.decode(model_actions, state)

absolute: the joint targets themselves. delta: joint targets relative to the joint positions in the
observation's state (openpi's DeltaActions), but for the grippers' and the wheels', which stay
absolute (openpi's mask keeps its grippers absolute too: a gripper's target is "open" or "closed",
not a step from where the fingers are; relative, its rare large changes dwarf the normalised
range and went unlearnt). With delta actions holding still is the zero action whatever the arm
pose, so the model need not relearn each pose's absolute joint values from a handful of demos.
A checkpoint records the dims it made relative (`ActionTransform.to_dict`).

What the model sees of the state is a transform too: `state_inputs(blocks, layout, dim)` keeps the
named state blocks and masks the others (a masked dim reaches the expert as "unknown", as a dim a
source lacks does). Joint velocities and efforts are the usual ones to drop: with them a policy
learns to continue the motion it sees, and in closed loop, starting from rest, it crawls (the
copycat problem). A checkpoint records the dims it keeps (`state_inputs` in its config).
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

    def to_dict(self) -> dict:
        return {"kind": self.kind, "action_dims": list(self.action_dims), "state_dims": list(self.state_dims)}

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
    grippers = {emb.joints.index(g.joint) for g in emb.spec.grippers.values()}
    joints = [j for j in range(a.stop - a.start) if j not in grippers]
    return ActionTransform(kind, tuple(a.start + j for j in joints), tuple(s.start + j for j in joints))


def state_inputs(blocks: tuple[str, ...] | None, layout: str | None, state_dim: int) -> np.ndarray:
    """(state_dim,) bool: the state dims the model sees, from the embodiment's block names (None: all)."""
    keep = np.ones(state_dim, bool)
    if blocks is None:
        return keep
    if layout is None:
        raise ValueError("state_blocks names the embodiment's state blocks, and a generic embodiment has none "
                         "(leave state_blocks unset, or give the dataset an embodiment YAML)")
    layout_state = load_embodiment(layout).state
    names = [b.name for b in layout_state.blocks]
    unknown = [b for b in blocks if b not in names]
    if unknown:
        raise ValueError(f"state_blocks: {', '.join(unknown)} not in the {layout} state; its blocks are {', '.join(names)}")
    keep[:] = False
    for b in blocks:
        keep[layout_state.block(b).slice] = True
    return keep
