"""Self-collision distances: the broad phase never changes a distance, hulls are true convex hulls."""

from __future__ import annotations

import numpy as np
import pytest

from umi2robot.collision import min_collision_distance, min_distances
from umi2robot.embodiment import load_embodiment
from umi2robot.robot_model import load_robot_model


def _brute_force(robot, joints):
    """Every pair, exact, on a fresh GeometryData per configuration (no state carried between queries)."""
    import pinocchio as pin

    data, out = robot.model.createData(), []
    for q in robot.q_from_joints(joints):
        geometry_data = pin.GeometryData(robot.collision_model)
        pin.computeDistances(robot.model, data, robot.collision_model, geometry_data, q)
        out.append(min(r.min_distance for r in geometry_data.distanceResults))
    return np.array(out)


@pytest.mark.parametrize("name", ["x2w", "dualarm"])
def test_broad_phase_distances_equal_every_pair_measured(name):
    robot = load_robot_model(load_embodiment(name))
    lower, upper = robot.lower_upper()
    joints = np.random.default_rng(0).uniform(lower, upper, (150, len(lower)))
    truth = _brute_force(robot, joints)
    assert (truth < 0.05).any() and (truth > 0.05).any()  # near and far configurations both
    np.testing.assert_allclose(min_distances(robot, joints), truth, atol=1e-5)
    np.testing.assert_allclose(min_distances(robot, joints, cap=0.05), np.minimum(truth, 0.05), atol=1e-5)
    distance, pair = min_collision_distance(robot, robot.q_from_joints(joints[0]))
    assert distance == pytest.approx(truth[0], abs=1e-5) and all(pair)


def _c_shape_stl(path, per_edge: int = 8):
    """The sides of a C-shaped prism (z 0..1) opening to +x, its lower arm shorter (x to 1.5) than
    its upper one (x to 2): not convex, and looking along +x from the lower arm's tip every mesh
    neighbour lies behind it, a local maximum a hill-climbing support search stops at. Edges are
    subdivided so the mesh has enough vertices (128) for coal to climb rather than scan."""
    corners = [(0, 0), (1.5, 0), (1.5, 0.5), (0.5, 0.5), (0.5, 1.5), (2, 1.5), (2, 2), (0, 2)]
    outline = [tuple(np.array(a) + (np.array(b) - a) * k / per_edge) for a, b in zip(corners, corners[1:] + corners[:1])
               for k in range(per_edge)]
    lines = ["solid c"]
    for a, b in zip(outline, outline[1:] + outline[:1]):
        for tri in (((*a, 0), (*b, 0), (*b, 1)), ((*a, 0), (*b, 1), (*a, 1))):
            lines += ["facet normal 0 0 0", "outer loop", *(f"vertex {x} {y} {z}" for x, y, z in tri), "endloop", "endfacet"]
    path.write_text("\n".join(lines + ["endsolid c"]) + "\n")


HULL = [(0, 0), (1.5, 0), (2, 1.5), (2, 2), (0, 2)]  # the C's convex hull, seen from above


def _distance_to_hull(x: float, y: float) -> float:
    """From a point outside the hull polygon (in its plane) to it: the nearest of its edges."""
    p, best = np.array([x, y]), np.inf
    for a, b in zip(HULL, HULL[1:] + HULL[:1]):
        a, b = np.array(a, float), np.array(b, float)
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        best = min(best, float(np.linalg.norm(p - a - t * (b - a))))
    return best


def test_meshes_become_their_convex_hull(tmp_path):
    """A ball beside the C, measured in turn near its short arm and its long one on one
    GeometryData (the previous query's support vertex is GJK's next start): every distance is to
    the hull. The mesh-as-convex shortcut (coal's buildConvexRepresentation) answered from the short
    arm's tip when the long one was nearer: 18 cm off on TIAGo Pro."""
    import pinocchio as pin

    from umi2robot.robot_model import meshes_as_convex_hulls

    _c_shape_stl(tmp_path / "c.stl")
    urdf = tmp_path / "c.urdf"
    urdf.write_text("""<robot name="c"><link name="base"><collision><geometry><mesh filename="c.stl"/></geometry></collision></link>
<joint name="x" type="floating"><parent link="base"/><child link="ball"/></joint>
<link name="ball"><collision><geometry><sphere radius="0.1"/></geometry></collision></link></robot>""")
    model = pin.buildModelFromUrdf(str(urdf))
    geometry = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(tmp_path)])
    meshes_as_convex_hulls(geometry)
    geometry.addCollisionPair(pin.CollisionPair(0, 1))
    data, geometry_data = model.createData(), pin.GeometryData(geometry)
    for x, y in [(1.9, 0.2), (2.6, 1.7), (1.9, 0.2), (2.3, 0.9), (1.8, 0.1), (2.5, 1.2), (-0.5, 1.0)]:
        q = np.array([x, y, 0.5, 0, 0, 0, 1.0])  # the ball's centre, mid-height
        pin.computeDistances(model, data, geometry, geometry_data, q)
        assert geometry_data.distanceResults[0].min_distance == pytest.approx(_distance_to_hull(x, y) - 0.1, abs=1e-4), (x, y)
