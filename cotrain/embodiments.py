"""Which robot a training dataset comes from, settled before any episode is loaded.

    emb = dataset_embodiment(entry, LeRobotV3(entry.path), where="datasets[1]")
    emb.name, emb.action_dim, emb.state_dim, emb.action_groups()

A dataset entry names its embodiment: a shipped one (`x2w`), an embodiment YAML, or `generic` (a
robot umi2robot has no model of: its action and state sizes and names are read off the dataset;
no delta actions, and evaluation reports its error over all action dims instead of per joint
group). Without a name the dataset's own `robot_type` must be one umi2robot knows. Runs mixing
embodiments pad every action and state to the largest (cotrain/data.py `pad_episodes`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from umi2robot.embodiment import EmbodimentError, load_embodiment

GENERIC = "generic"


class EmbodimentMismatch(ValueError):
    pass


@dataclass(frozen=True)
class DataEmbodiment:
    name: str  # its normaliser groups are "<name>/<source>"; its token index is its rank among the run's names
    action_names: tuple[str, ...]
    state_names: tuple[str, ...]
    layout: str | None  # what load_embodiment takes (a shipped name or a YAML path); None: generic

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    def action_groups(self) -> dict[str, list[int]]:
        """Action dims per evaluation group (arms, grippers, waist, head, wheels); generic: one group."""
        if self.layout is None:
            return {"all": list(range(self.action_dim))}

        spec = load_embodiment(self.layout).spec
        groups = {g: [i for i, n in enumerate(self.action_names) if n.split(".")[0] in joints]
                  for g, joints in spec.groups.items()}
        return {g: idx for g, idx in groups.items() if idx}

    def to_dict(self) -> dict:
        return {"action_names": list(self.action_names), "state_names": list(self.state_names), "layout": self.layout}

    @staticmethod
    def from_dict(name: str, d: dict) -> "DataEmbodiment":
        return DataEmbodiment(name, tuple(d["action_names"]), tuple(d["state_names"]), d["layout"])


def _names(feature: dict, key: str) -> tuple[str, ...]:
    """A feature's per-dim names (LeRobot writes a list, a {"motors": [...]} dict, or nothing)."""
    shape = feature.get("shape", [1])
    dim = int(shape[0]) if len(shape) == 1 else None
    if dim is None:
        raise EmbodimentMismatch(f"'{key}' has shape {shape}; actions and states must be vectors")
    names = feature.get("names")
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if isinstance(names, list) and len(names) == dim and all(isinstance(n, str) for n in names):
        return tuple(names)
    return tuple(f"{key}[{i}]" for i in range(dim))


def dataset_embodiment(entry, ds, where: str) -> DataEmbodiment:
    """entry: a DatasetEntry; ds: the dataset (LeRobotV3); where: how the error names the entry."""
    keys = entry.keys
    for key in (keys.action, keys.state):
        if key not in ds.features:
            raise EmbodimentMismatch(f"{where} ({entry.path}): no feature '{key}' (map the dataset's names in keys)")
    actions, states = _names(ds.features[keys.action], keys.action), _names(ds.features[keys.state], keys.state)
    robot_type = str(ds.info.get("robot_type") or "").strip()
    if entry.embodiment == GENERIC:
        return DataEmbodiment((robot_type or GENERIC).replace("/", "_"), actions, states, None)
    wanted = entry.embodiment or robot_type
    if not wanted:
        raise EmbodimentMismatch(f"{where} ({entry.path}): the dataset names no robot_type; set {where}.embodiment "
                                 "(x2w, an embodiment YAML, or 'generic')")
    try:
        emb = load_embodiment(wanted)
    except (EmbodimentError, FileNotFoundError, OSError) as e:
        if entry.embodiment is None:
            raise EmbodimentMismatch(
                f"{where} ({entry.path}): its robot_type {robot_type!r} is not an embodiment umi2robot knows; set "
                f"{where}.embodiment to an embodiment YAML, or to 'generic' (its own {len(actions)}-D actions and "
                f"{len(states)}-D states; absolute actions only)") from None
        raise EmbodimentMismatch(f"{where}.embodiment {wanted!r}: {e}") from None
    for kind, ours, theirs, key in (("action", emb.action.dim, len(actions), keys.action),
                                    ("state", emb.state.dim, len(states), keys.state)):
        if ours != theirs:
            raise EmbodimentMismatch(f"{where} ({entry.path}): embodiment {emb.name!r} has a {ours}-D {kind}, the "
                                     f"dataset's '{key}' is {theirs}-D (another robot? set {where}.embodiment)")
    layout = str(Path(wanted).resolve()) if Path(wanted).suffix in (".yaml", ".yml") else wanted
    return DataEmbodiment(emb.name, tuple(emb.action.names), tuple(emb.state.names), layout)


def check_consistent(embodiments: list[DataEmbodiment]) -> dict[str, DataEmbodiment]:
    """One embodiment per name across the run's datasets, else an error naming the clash."""
    by_name: dict[str, DataEmbodiment] = {}
    for emb in embodiments:
        seen = by_name.setdefault(emb.name, emb)
        if seen != emb:
            raise EmbodimentMismatch(f"two datasets call their robot {emb.name!r} but differ ({seen.action_dim}/"
                                     f"{seen.state_dim}-D vs {emb.action_dim}/{emb.state_dim}-D actions/states, or their "
                                     "layouts); name one of them apart with datasets[].embodiment")
    return dict(sorted(by_name.items()))
