"""`umi2robot embodiment init URDF`: a starting embodiment YAML for any URDF.

    spec, notes = init_embodiment(Path("tiago_pro.urdf"), {"left": "gripper_left_grasping_frame",
                                                           "right": "gripper_right_grasping_frame"})

What it finds, from the URDF alone: the arms (the joints on the chain from the root to each TCP
link; the joints both chains share are the waist), each hand's gripper joint (under the arm's last
link, the one the fingers' <mimic> joints follow), the head (joints above a camera link off the
arms), the cameras, the wheels and the base kind from where they sit, the TCP's approach axis
(UMI's z), a home pose by IK to a comfortable bimanual workspace in front of the robot, and the
collision pairs by sampling (MoveIt's setup assistant's rule: adjacent links and pairs in contact
at home are left out, pairs that never come within NEAR in any sample too). What it cannot know is
written and marked ASSUMED in `notes`: the grippers' finger opening at their joint limits.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget.solver import SolverConfig, WholeBodyIK
from umi2robot.embodiment import _joint_positions, _urdf_summary, load_embodiment
from umi2robot.robot_model import frame_poses, load_robot_model

NEAR = 0.05  # m: a pair that comes this close in some sample can meet in practice


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    kind: str
    parent: str
    child: str
    mimic: str | None  # the joint it follows


def _joints(summary: dict[str, dict]) -> dict[str, UrdfJoint]:
    return {n: UrdfJoint(n, j["type"], j["parent"], j["child"], j["mimic"][0] if j["mimic"] else None)
            for n, j in summary.items()}


def _chain(joints: dict[str, UrdfJoint], link: str) -> list[str]:
    """Joint names from the root down to `link`."""
    by_child = {j.child: j for j in joints.values()}
    out = []
    while link in by_child and len(out) < 500:
        out.append(by_child[link].name)
        link = by_child[link].parent
    return out[::-1]


def _below(joints: dict[str, UrdfJoint], link: str) -> set[str]:
    """Every joint in the subtree under `link`."""
    children: dict[str, list[UrdfJoint]] = {}
    for j in joints.values():
        children.setdefault(j.parent, []).append(j)
    out, todo = set(), [link]
    while todo:
        for j in children.get(todo.pop(), []):
            out.add(j.name)
            todo.append(j.child)
    return out


def init_embodiment(urdf: Path, tcp: dict[str, str], name: str | None = None, samples: int = 3000,
                    seed: int = 0) -> tuple[dict, list[str]]:
    """(the embodiment YAML as a dict, notes for the user). Raises ValueError for what it cannot find."""
    urdf = Path(urdf).resolve()
    try:
        summary, links = _urdf_summary(urdf)
    except (ET.ParseError, AttributeError) as e:  # not XML, or a <joint> without parent/child
        raise ValueError(f"{urdf}: not a readable URDF ({e})") from None
    joints = _joints(summary)
    for side, link in tcp.items():
        if link not in links:
            raise ValueError(f"{urdf.name}: no link {link!r} for the {side} TCP (give a link of the URDF)")
    notes: list[str] = []
    movable = {n for n, j in joints.items() if j.kind in ("revolute", "prismatic", "continuous") and not j.mimic}
    wheels = sorted(n for n in movable if joints[n].kind == "continuous" and "wheel" in n.lower())
    passive = sorted(n for n in movable if joints[n].kind == "continuous" and n not in wheels)
    actuated = movable - set(wheels) - set(passive)
    chains = {s: [j for j in _chain(joints, link) if j in actuated] for s, link in tcp.items()}
    shared = [j for j in chains[next(iter(chains))] if all(j in c for c in chains.values())] if len(chains) > 1 else []
    arms = {s: [j for j in c if j not in shared] for s, c in chains.items()}
    grippers = {}
    for side, arm in arms.items():
        if not arm:
            raise ValueError(f"{urdf.name}: the {side} TCP {tcp[side]!r} has no joint of its own above it")
        under = _below(joints, joints[arm[-1]].child) & actuated - set(arm)
        led = {j: sum(1 for f in joints.values() if f.mimic == j) for j in under}
        if not under:
            raise ValueError(f"{urdf.name}: no gripper joint under {joints[arm[-1]].child!r} for the {side} hand")
        grippers[side] = max(sorted(under), key=lambda j: (led[j], joints[j].kind == "prismatic"))
    cameras = sorted(link for link in links if "camera" in link.lower())
    hand_links = {s: {joints[j].child for j in _below(joints, joints[arm[-1]].child)} | {joints[arm[-1]].child}
                  for s, arm in arms.items()}
    camera_of = {}
    for side in arms:
        mine = [c for c in cameras if c in hand_links[side]]
        if mine:
            camera_of[f"{side}_wrist"] = min(mine, key=len)
    off_arms = [c for c in cameras if not any(c in h for h in hand_links.values())]
    head: list[str] = []
    if off_arms:
        camera_of["head"] = min(off_arms, key=len)
        head = [j for j in _chain(joints, camera_of["head"]) if j in actuated and j not in shared
                and not any(j in a for a in arms.values())]
    used = set(shared) | set(head) | {j for a in arms.values() for j in a} | set(grippers.values())
    other = sorted(actuated - used)
    order = [*shared, *head]
    for side in arms:
        order += [*arms[side], grippers[side]]
    order += other
    base, base_notes = _base(urdf, joints, wheels, _joint_positions(summary))
    notes += base_notes
    if base["type"] == "fixed":
        passive, wheels = sorted(passive + wheels), []
    groups = {"waist": shared, "head": head, **{f"{s}_arm": a for s, a in arms.items()},
              "grippers": list(grippers.values()), "wheels": list(wheels), "other": other}
    spec = {
        "name": name or urdf.stem,
        "urdf": str(urdf),
        "base": base,
        "joints": order,
        "wheels": wheels,
        "passive": passive,
        "groups": {g: v for g, v in groups.items() if v},
        "tcp_frames": dict(tcp),
        "cameras": camera_of,
        "grippers": {s: {"joint": j, "aperture_range": [0.0, 0.09]} for s, j in grippers.items()},
        "umi_tcp_to_robot_tcp": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        "home": {},
        "collision_pairs": [],
        "action": [{"kind": "joint_position"}] + ([{"kind": "wheel_velocity"}] if wheels else []),
        "state": [{"kind": "joint_position"}, {"kind": "joint_velocity"}, {"kind": "joint_effort"},
                  *({"kind": "ee_pose", "side": s} for s in tcp),
                  *([{"kind": k} for k in ("wheel_position", "wheel_velocity", "wheel_effort")] if wheels else [])],
        "action_dim": len(order) + len(wheels),
        "state_dim": 3 * len(order) + 7 * len(tcp) + 3 * len(wheels),
    }
    notes.append("ASSUMED grippers.*.aperture_range [0.0, 0.09]: the finger opening (m) at the gripper joint's lower "
                 "and upper limit is not in a URDF; measure yours")
    side = next(iter(arms))
    tips = sorted(link for link in hand_links[side] if "tip" in link.lower())
    spec["umi_tcp_to_robot_tcp"], tcp_notes = _umi_to_robot(urdf, spec, arms, tips)
    notes += tcp_notes
    spec["home"], home_notes = _home(urdf, spec, arms)
    notes += home_notes
    spec["collision_pairs"], pair_notes = _collision_pairs(urdf, spec, joints, samples, seed)
    notes += pair_notes
    return spec, notes


def _base(urdf: Path, joints, wheels: list[str], where: dict) -> tuple[dict, list[str]]:
    if not wheels:
        return {"type": "fixed"}, []
    xy = np.array([where[w] for w in wheels])
    radius = _wheel_radius(urdf, [joints[w].child for w in wheels])
    if radius is None:
        return {"type": "fixed"}, [f"wheels {wheels}: no cylinder or sphere collision gives their radius, so the base is "
                                   "written fixed with the wheels passive; describe it in `base` to move it"]
    r = np.hypot(xy[:, 0], xy[:, 1])
    if len(wheels) == 2:
        return ({"type": "differential", "wheel_radius": radius, "track_width": round(float(abs(xy[0, 1] - xy[1, 1])), 4)},
                [f"base: differential from 2 wheels {wheels} (left, right: check the order)"])
    if len(wheels) == 4 and np.allclose(np.abs(xy), np.abs(xy[0]), atol=1e-3):
        order = sorted(wheels, key=lambda w: (-where[w][0], -where[w][1]))  # front-left, front-right, rear-left, rear-right
        wheels[:] = order
        lx, ly = np.abs(xy[0])
        return ({"type": "mecanum", "wheel_radius": radius, "half_length": round(float(lx), 4),
                 "half_width": round(float(ly), 4)},
                ["base: mecanum assumed from 4 wheels on a rectangle (ASSUMED: rollers in an X); an omni base with "
                 "4 wheels is `type: omni` with their angles"])
    if np.ptp(r) < 1e-3:
        angles = [round(math.atan2(y, x) % (2 * math.pi), 6) for x, y in xy]
        return {"type": "omni" if len(wheels) != 3 else "omni3", "wheel_radius": radius,
                "base_radius": round(float(r.mean()), 4), "wheel_angles": angles}, []
    return {"type": "fixed"}, [f"wheels {wheels}: neither on a circle, a rectangle nor an axle; base written fixed"]


def _wheel_radius(urdf: Path, wheel_links: list[str]) -> float | None:
    radii = []
    for link in ET.parse(urdf).getroot().findall("link"):
        if link.get("name") in wheel_links:
            shape = link.find("collision/geometry/cylinder")
            shape = shape if shape is not None else link.find("collision/geometry/sphere")
            if shape is None:
                return None
            radii.append(float(shape.get("radius")))
    return round(float(np.mean(radii)), 4) if len(radii) == len(wheel_links) else None


def _provisional(spec: dict, folder: Path):
    """Load the spec as it stands (home inside the limits) from a private folder."""
    import yaml

    path = folder / "embodiment.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return load_embodiment(path)


def _umi_to_robot(urdf: Path, spec: dict, arms: dict[str, list[str]], tips: list[str]) -> tuple[list[float], list[str]]:
    """The robot TCP's pose in the UMI TCP frame. UMI's z is the approach axis (TCP link → the
    fingertips' midpoint when the hand has fingertip links, else wrist → TCP link); UMI's TCP sits
    between the fingertips, so a TCP link at the gripper's base is that far behind it."""
    from scipy.spatial.transform import Rotation

    side = next(iter(arms))
    tcp = spec["tcp_frames"][side]
    with tempfile.TemporaryDirectory(prefix="umi2robot-init-") as folder:
        emb = _provisional({**spec, "home": {}}, Path(folder))
        robot = load_robot_model(emb)
        q = robot.q_from_joints(np.clip(np.zeros(len(emb.joints)), *robot.lower_upper()))
        wrist = robot.model.names[robot.model.getJointId(arms[side][-1])]
        poses = frame_poses(robot, q, [tcp, wrist, *tips])
    T_tcp = poses[tcp]
    offset = np.zeros(3)
    if len(tips) >= 2:
        offset = T_tcp[:3, :3].T @ (np.mean([poses[t][:3, 3] for t in tips], axis=0) - T_tcp[:3, 3])
        approach = offset
        notes = [f"umi_tcp_to_robot_tcp: UMI's TCP put between the {side} fingertips ({', '.join(tips)}), "
                 f"{np.linalg.norm(offset) * 1000:.0f} mm from {tcp}"]
    else:
        approach = T_tcp[:3, :3].T @ (T_tcp[:3, 3] - poses[wrist][:3, 3])
        notes = [f"ASSUMED umi_tcp_to_robot_tcp: {tcp} is between the fingertips (no fingertip links found), its "
                 "approach axis from the wrist"]
    if np.linalg.norm(approach) < 1e-6:
        return [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], notes
    rotation, _ = Rotation.align_vectors([[0, 0, 1]], [approach / np.linalg.norm(approach)])  # R a = UMI z
    translation = -rotation.apply(offset) if len(tips) >= 2 else np.zeros(3)
    return [*np.round(translation, 5).tolist(), *np.round(rotation.as_quat(), 6).tolist()], notes


def _home(urdf: Path, spec: dict, arms: dict[str, list[str]]) -> tuple[dict, list[str]]:
    """IK to hands in front of the robot a hand's breadth above the table (the placement's table
    height over the base frame's floor), approach pointing forward and down; a waist joint whose zero
    is a limit (a torso lift at its bottom) starts mid-range, so it is free to go either way."""
    from retarget.placement import PlacementConfig

    with tempfile.TemporaryDirectory(prefix="umi2robot-init-") as folder:
        emb = _provisional(spec, Path(folder))
        robot = load_robot_model(emb)
        lower, upper = robot.lower_upper()
        start = np.clip(np.zeros(len(emb.joints)), lower, upper)
        waist = np.array([emb.joints.index(j) for j in spec["groups"].get("waist", [])], int)
        at_limit = waist[(start[waist] <= lower[waist]) | (start[waist] >= upper[waist])]
        start[at_limit] = (lower[at_limit] + upper[at_limit]) / 2  # a torso lift whose zero is its bottom
        work_height = PlacementConfig.table_height + 0.1
        rng = np.random.default_rng(0)
        targets = {}
        for side, arm in arms.items():
            shoulder_frame = robot.model.names[robot.model.getJointId(arm[0])]
            tcp = spec["tcp_frames"][side]
            reach = []
            for _ in range(100):
                q = robot.q_from_joints(rng.uniform(lower, upper))
                p = frame_poses(robot, q, [shoulder_frame, tcp])
                reach.append(np.linalg.norm(p[tcp][:3, 3] - p[shoulder_frame][:3, 3]))
            zero = frame_poses(robot, robot.q_from_joints(start), [shoulder_frame, tcp])
            shoulder, T = zero[shoulder_frame][:3, 3], zero[tcp].copy()
            length = float(np.percentile(reach, 95))
            T[:3, 3] = shoulder + length * np.array([0.55, 0.0, -0.35])
            T[2, 3] = max(T[2, 3], work_height)  # never below the table: long arms on a short torso reach down
            # in front of its shoulder, at least 15 cm off the middle: the hands must not meet at home
            T[1, 3] = math.copysign(max(0.15, 0.8 * abs(shoulder[1])), shoulder[1] if shoulder[1] else
                                    (1.0 if side == "left" else -1.0))
            umi = _quat_to_matrix(spec["umi_tcp_to_robot_tcp"][3:])
            approach_now = T[:3, :3] @ umi.T @ np.array([0.0, 0.0, 1.0])
            want = np.array([1.0, 0.0, -1.0]) / math.sqrt(2)
            T[:3, :3] = _align(approach_now, want) @ T[:3, :3]
            targets[side] = T
        # a posture search: the waist's speed is no reason to keep it still (waist_speed 0)
        ik = WholeBodyIK(emb, SolverConfig(self_collisions=False, waist_speed=0.0), tuple(arms))
        joints, miss = _comfortable(ik, targets, start, lower, upper, rng)
    # off the limits by the solver's limit zone (where the range allows), so rounding cannot leave them
    zone = np.minimum(SolverConfig.limit_zone, (upper - lower) / 4)
    home = {j: round(float(v), 4) for j, v in zip(emb.joints, np.clip(joints, lower + zone, upper - zone))}
    for side, j in ((s, spec["grippers"][s]["joint"]) for s in arms):
        i = emb.joints.index(j)
        home[j] = round(float((lower[i] + upper[i]) / 2), 4)  # half open
    notes = [f"home: the {s} hand misses its comfortable target by {m:.0f} mm" for s, m in miss.items() if m > 10]
    return home, notes


def _comfortable(ik, targets: dict[str, np.ndarray], start: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 rng: np.random.Generator, starts: int = 12) -> tuple[np.ndarray, dict[str, float]]:
    """The IK solution for the home targets that tracks best from there. A 7-DoF arm with joint
    limits reaches one pose in several branches (elbow up or down, wrist flipped); tracking from a
    branch against its limits sticks in local minima (TIAGo Pro: 30–200 mm off targets that another
    branch reaches exactly). So several starts are solved, and each solution is scored by how many
    probe poses around the home targets (±12 cm, hands raised, steeper) it reaches in a few steps."""
    probes = [targets]
    for shift in ([0.12, 0, 0], [-0.12, 0, 0], [0, 0.12, 0], [0, -0.12, 0], [0, 0, 0.1]):
        probes.append({s: _shifted(T, np.array(shift, float)) for s, T in targets.items()})
    probes.append({s: _tilted(T) for s, T in targets.items()})
    best = None
    for k in range(starts):
        guess = start if k == 0 else np.where(np.isfinite(lower) & np.isfinite(upper),
                                              rng.uniform(np.maximum(lower, -np.pi), np.minimum(upper, np.pi)), start)
        ik.reset(guess, np.eye(4))
        ik.converge(targets)
        joints = ik.joints()
        miss = {s: 1000 * float(np.linalg.norm(ik.tcp_pose(s)[:3, 3] - T[:3, 3])) for s, T in targets.items()}
        reached = 0
        ik.solver.enable_velocity_limits(False)
        for probe in probes:
            ik.reset(joints, np.eye(4))
            ik.step(probe, 100)
            reached += all(np.linalg.norm(ik.tcp_pose(s)[:3, 3] - T[:3, 3]) < 0.005 for s, T in probe.items())
        ik.solver.enable_velocity_limits(True)
        room = float(np.min(np.minimum(joints - lower, upper - joints) / np.maximum(upper - lower, 1e-9)))
        # reach the probes, then the target (5 mm steps); among equals the plain start (all joints at
        # zero or mid-range: the URDF's own neutral pose), then room to the joint limits
        key = (reached, -(max(miss.values()) // 5), k == 0, room)
        if best is None or key > best[0]:
            best = (key, joints, miss)
    return best[1], best[2]


def _shifted(T: np.ndarray, by: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, 3] += by
    return out


def _tilted(T: np.ndarray, angle: float = 0.35) -> np.ndarray:
    """The pose turned about the base's y axis: the approach steeper towards the table."""
    c, s = math.cos(angle), math.sin(angle)
    out = T.copy()
    out[:3, :3] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ T[:3, :3]
    return out


def _quat_to_matrix(q) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q).as_matrix()


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rotation, _ = Rotation.align_vectors([b], [a])
    return rotation.as_matrix()


def _non_adjacent(link_of: list[str], joints: dict[str, UrdfJoint]) -> list[tuple[int, int]]:
    """Geometry index pairs (a < b) on different rigid bodies (links joined by fixed joints are one)
    that no joint connects directly."""
    fixed_parent = {j.child: j.parent for j in joints.values() if j.kind == "fixed"}

    def rigid(link: str) -> str:
        while link in fixed_parent:
            link = fixed_parent[link]
        return link

    body = [rigid(link) for link in link_of]
    adjacent = {frozenset((rigid(j.parent), rigid(j.child))) for j in joints.values()}
    return [(a, b) for a in range(len(link_of)) for b in range(a + 1, len(link_of))
            if body[a] != body[b] and frozenset((body[a], body[b])) not in adjacent]


def with_every_non_adjacent_pair(robot):
    """The robot model with every non-adjacent geometry pair in its collision model, not only the
    curated ones: what a check of 'no contact anywhere' measures."""
    import pinocchio as pin

    geometry = robot.collision_model.copy()
    link_of = [robot.model.frames[g.parentFrame].name for g in geometry.geometryObjects]
    geometry.removeAllCollisionPairs()
    for a, b in _non_adjacent(link_of, _joints(_urdf_summary(robot.embodiment.urdf_path)[0])):
        geometry.addCollisionPair(pin.CollisionPair(a, b))
    return dataclasses.replace(robot, collision_model=geometry)


def _collision_pairs(urdf: Path, spec: dict, joints: dict[str, UrdfJoint], samples: int, seed: int
                     ) -> tuple[list[list[str]], list[str]]:
    """Link pairs that come within NEAR in some random configuration, apart at home, not adjacent."""
    import pinocchio as pin

    with tempfile.TemporaryDirectory(prefix="umi2robot-init-") as folder:
        emb = _provisional(spec, Path(folder))
        robot = load_robot_model(emb)
    model = robot.model
    geometry = robot.collision_model.copy()  # every geometry of every link, meshes as convex hulls
    link_of = [model.frames[g.parentFrame].name for g in geometry.geometryObjects]
    pairs = _non_adjacent(link_of, joints)
    geometry.removeAllCollisionPairs()
    for a, b in pairs:
        geometry.addCollisionPair(pin.CollisionPair(a, b))
    data, gdata = model.createData(), pin.GeometryData(geometry)
    lower, upper = robot.lower_upper()
    rng = np.random.default_rng(seed)
    home = emb.home_vector()
    configs = [home] + [rng.uniform(lower, upper) for _ in range(samples)]
    d = np.empty((len(configs), len(pairs)))
    for k, joints_k in enumerate(configs):
        pin.computeDistances(model, data, geometry, gdata, robot.q_from_joints(joints_k))
        d[k] = [r.min_distance for r in gdata.distanceResults]
    columns: dict[tuple[str, str], list[int]] = {}  # link pair → its geometry pairs
    for p, (a, b) in enumerate(pairs):
        columns.setdefault(tuple(sorted((link_of[a], link_of[b]))), []).append(p)
    link_d = {key: d[:, cols].min(axis=1) for key, cols in columns.items()}  # (1 + samples,) per link pair
    margin = SolverConfig.collision_margin  # what the QP keeps a pair apart by
    # a pair moved apart only by a gripper joint (and its mimics) is the gripper's own design: the
    # solver sets the gripper from the recorded aperture and cannot move the pair apart
    solved = set(spec["joints"]) - {g["joint"] for g in spec["grippers"].values()}
    chains = {link: set(_chain(joints, link)) for key in link_d for link in key}
    by_gripper = {k for k in link_d if not (chains[k[0]] ^ chains[k[1]]) & solved}
    # near in (almost) every sample yet never within the margin: kept apart by the design (a wrist's
    # links around its joint); as a QP constraint it would bind every step and block nothing
    by_design = {k for k, v in link_d.items() if (v[1:] < NEAR).mean() >= 0.95 and v[1:].min() >= margin}
    touching = sorted(k for k, v in link_d.items() if v[0] <= margin and k not in by_gripper)
    near = [k for k, v in link_d.items() if v[1:].min() < NEAR and v[0] > margin and k not in by_gripper | by_design]
    by_limits = _kept_apart_by_limits(urdf, robot, joints, chains, {k: [pairs[c] for c in columns[k]] for k in near})
    chosen = sorted(list(k) for k in near if k not in by_limits)
    notes = [f"collision pairs: {len(chosen)} of {len(link_d)} non-adjacent link pairs come within {NEAR * 100:.0f} cm "
             f"in {samples} random configurations and are apart at home; left out: {len(by_gripper)} that only a "
             f"gripper joint moves (within one gripper), {len(by_design)} within {NEAR * 100:.0f} cm in 95 % of the "
             f"samples but never within {margin * 100:.1f} cm (kept apart by design), {len(by_limits)} whose meshes "
             "never touch over a grid of the one or two joints between them (their hulls do)"]
    if touching:
        notes.append(f"left out, closer than {margin * 100:.1f} cm at home: {', '.join('/'.join(k) for k in touching[:8])}"
                     + (f" and {len(touching) - 8} more" if len(touching) > 8 else ""))
    return chosen, notes


def _kept_apart_by_limits(urdf: Path, robot, joints: dict[str, UrdfJoint], chains: dict[str, set[str]],
                          candidates: dict[tuple[str, str], list[tuple[int, int]]], steps: int = 25) -> set:
    """The link pairs with one or two joints between them (a wrist's links around its joint) whose
    meshes never touch over a grid of those joints' ranges: the joint limits keep them apart. Their
    convex hulls may still overlap (a hollow housing's hull), and as a hard constraint on the hulls
    they would hold the wrist off poses the robot can take (TIAGo Pro: 5 % of a session's frames).
    The pair's relative pose depends on those joints alone, so the grid samples every configuration
    it can take (at `steps` per joint range; a contact narrower than a step could slip through)."""
    import pinocchio as pin

    emb = robot.embodiment
    lower, upper = robot.lower_upper()
    meshes = None
    kept_apart = set()
    for key, geometry_pairs in candidates.items():
        between = [j for j in chains[key[0]] ^ chains[key[1]] if joints[j].kind != "fixed"]
        if not 1 <= len(between) <= 2 or any(j not in emb.joints for j in between):
            continue
        if meshes is None:  # the URDF's own geometry, not the hulls
            meshes = pin.buildGeomFromUrdf(robot.model, str(urdf), pin.GeometryType.COLLISION)
            data = robot.model.createData()
        meshes.removeAllCollisionPairs()
        for a, b in geometry_pairs:
            meshes.addCollisionPair(pin.CollisionPair(a, b))
        geometry_data = pin.GeometryData(meshes)
        index = [emb.joints.index(j) for j in between]
        axes = [np.linspace(max(lower[i], -np.pi), min(upper[i], np.pi), steps) for i in index]
        closest = np.inf
        for values in np.array(np.meshgrid(*axes)).reshape(len(index), -1).T:
            q = emb.home_vector()
            q[index] = values
            pin.computeDistances(robot.model, data, meshes, geometry_data, robot.q_from_joints(q))
            closest = min(closest, min(r.min_distance for r in geometry_data.distanceResults))
        if closest > 0:
            kept_apart.add(key)
    return kept_apart


def write_embodiment_yaml(spec: dict, notes: list[str], out: Path, source: Path) -> Path:
    """The YAML with its URDF path relative to it and the notes as a header; refuses an existing file
    (nothing the toolkit did not write is overwritten)."""
    import yaml

    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists; give another --out (an embodiment YAML is yours to edit, never replaced)")
    out.parent.mkdir(parents=True, exist_ok=True)
    spec = {**spec, "urdf": os.path.relpath(Path(spec["urdf"]), out.parent.resolve())}
    header = [f"# Written by `umi2robot embodiment init {source}`: a starting point, check it (docs/embodiment_format.md).",
              *(f"# {n}" for n in notes), ""]
    class Plain(yaml.SafeDumper):  # no &anchors for lists that happen to be equal
        def ignore_aliases(self, data):
            return True

    out.write_text("\n".join(header) + yaml.dump(spec, Dumper=Plain, sort_keys=False, width=120))
    return out
