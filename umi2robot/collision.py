"""Self-collision distances: bounding spheres as the broad phase, GJK on convex hulls as the narrow.

A robot of meshes has hundreds of geometry pairs (TIAGo Pro: 520 for 445 link pairs) and GJK on
each costs microseconds; most pairs are tens of centimetres apart, which a sphere around each
geometry proves for the price of a vector norm. Exact distances are computed only where the spheres
cannot rule a pair out, so every number here is a measured distance, never a bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umi2robot.robot_model import RobotModel


@dataclass(frozen=True)
class BoundingSpheres:
    """A sphere around each geometry of a collision model (centre in the geometry's own frame), and
    its collision pairs as index arrays: |c_a - c_b| - r_a - r_b never exceeds the pair's distance."""

    center: np.ndarray  # (G, 3)
    radius: np.ndarray  # (G,)
    first: np.ndarray  # (P,) geometry index of each pair's first object
    second: np.ndarray  # (P,)

    @classmethod
    def of(cls, geometry: "pinocchio.GeometryModel") -> "BoundingSpheres":  # noqa: F821
        """For the model's collision pairs as they are now."""
        center, radius = [], []
        for g in geometry.geometryObjects:
            g.geometry.computeLocalAABB()
            center.append(np.array(g.geometry.aabb_center, float))
            radius.append(float(g.geometry.aabb_radius))
        pairs = list(geometry.collisionPairs)
        return cls(np.array(center).reshape(-1, 3), np.array(radius), np.array([p.first for p in pairs], int),
                   np.array([p.second for p in pairs], int))

    def lower_bounds(self, geometry_data: "pinocchio.GeometryData") -> np.ndarray:  # noqa: F821
        """(P,) distance lower bounds at the placements in geometry_data.oMg (updated by the caller)."""
        placements = np.array([m.homogeneous for m in geometry_data.oMg])
        world = np.einsum("gij,gj->gi", placements[:, :3, :3], self.center) + placements[:, :3, 3]
        gap = np.linalg.norm(world[self.first] - world[self.second], axis=1)
        return gap - self.radius[self.first] - self.radius[self.second]


def _min_distance(robot: RobotModel, spheres: BoundingSpheres, data, geom_data, q: np.ndarray,
                  cap: float) -> tuple[float, int]:
    """The smallest exact distance over the pairs, and its pair index (-1 when every pair is at least
    `cap` apart: then `cap`). Branch and bound: pairs in order of their sphere bound, stopping once
    the bound passes the best distance found."""
    import pinocchio as pin

    pin.updateGeometryPlacements(robot.model, data, robot.collision_model, geom_data, q)
    bounds = spheres.lower_bounds(geom_data)
    best, best_k = cap, -1
    for k in np.argsort(bounds):
        if bounds[k] >= best:
            break
        d = pin.computeDistance(robot.collision_model, geom_data, int(k)).min_distance
        if d < best:
            best, best_k = d, int(k)
    return float(best), best_k


def min_distances(robot: RobotModel, joints: np.ndarray, cap: float = np.inf) -> np.ndarray:
    """Smallest distance (m) over the curated collision pairs for each row of joint positions (N, J);
    exact below `cap`, `cap` where every pair is at least that far apart."""
    import pinocchio as pin

    if not robot.collision_model.collisionPairs:
        return np.full(len(joints), np.inf)
    spheres = BoundingSpheres.of(robot.collision_model)
    data, geom_data = robot.model.createData(), pin.GeometryData(robot.collision_model)
    return np.array([_min_distance(robot, spheres, data, geom_data, q, cap)[0] for q in robot.q_from_joints(joints)])


def min_collision_distance(robot: RobotModel, q: np.ndarray) -> tuple[float, tuple[str, str]]:
    """Smallest signed distance (m) over the curated collision pairs at q, and which pair it is."""
    import pinocchio as pin

    spheres = BoundingSpheres.of(robot.collision_model)
    data, geom_data = robot.model.createData(), pin.GeometryData(robot.collision_model)
    distance, k = _min_distance(robot, spheres, data, geom_data, q, np.inf)
    pair = robot.collision_model.collisionPairs[k]
    names = robot.collision_model.geometryObjects
    return distance, (names[pair.first].name, names[pair.second].name)
