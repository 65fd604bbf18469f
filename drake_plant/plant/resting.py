"""Resting free obstacles sleep (are locked) until the arm can reach them.

A free body at rest on its support, touched by nothing that moves, keeps its
pose exactly: locking its floating joint changes nothing in the physics. It
does change the cost: a free body in contact puts a contact problem in front
of Drake's solver (SAP) at every step, about 0.12 ms per 1 ms step on the
default scenario, with the 15 kg box still on its table. Physics engines
(Bullet, PhysX, ODE) put such bodies to sleep; :class:`RestingObstacles`
does the same between ``Simulator.AdvanceTo`` calls:

- **sleep**: a placed free obstacle whose speed stays below
  ``SLEEP_SPEED_M_S`` (every point of it, including ``|w| x radius``) for
  ``SLEEP_AFTER_S`` and that nothing moving is near (below) is locked;
- **wake**: it is unlocked as soon as an arm geometry comes within the wake
  distance ``2 * v_arm * check_s + WAKE_GAP_M``, where ``v_arm`` bounds the
  speed of every point of the arm's collision geometry at the check: for a
  chain of revolute joints ``sum_j |q'_j| * lever_j`` (``lever_j`` bounds the
  distance from joint j to any geometry it moves, in any configuration),
  otherwise the largest body-origin speed plus ``|w|`` times the geometry's
  radius. The arm cannot cover that distance before the next check unless
  it doubles its speed within ``check_s`` (5 ms: 200 m/s^2 at 1 m/s), so it
  never meets a locked obstacle. A moving (awake) obstacle wakes the
  sleeping ones the same way, with its own speed bound (a box pushed into
  another).

Once the arm is held by its brakes (:attr:`RestingObstacles.arm_braked`,
set by :func:`drake_plant.testbed.advance`) it cannot move: nearness to the arm
no longer keeps an obstacle awake, so an obstacle at rest against the braked
arm sleeps too. "At rest" is then ``BRAKED_SLEEP_SPEED_M_S``: a body that
static friction holds against the braked arm does not stop in Drake's SAP
solver, whose regularised friction lets a sticking contact creep (measured on
the default scenario's carton, pressed by the braked arm with 29 N, 44 % of
its friction limit on the table: 1.0e-4 m/s and 7e-5 rad/s, steady). Nothing
drives a real slide there (the push of a locked arm falls as the body moves
away), so the creep is the solver's, and locking the body is the static answer
(the ground truth holds its contact force,
:meth:`vcs_fmu.drake.contact.ContactForceMonitor.hold`).

The scenario key ``[run] sleep_resting_obstacles = false`` turns it off (a
test runs the default scenario both ways and compares the results).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["BRAKED_SLEEP_SPEED_M_S", "CHECK_S", "SLEEP_AFTER_S", "SLEEP_SPEED_M_S", "WAKE_GAP_M",
           "RestingObstacles", "shape_radius"]

#: Interval between sleep/wake checks, in s.
CHECK_S = 0.005
#: A body is at rest when no point of it moves faster than this, in m/s.
SLEEP_SPEED_M_S = 1e-4
#: ... once the arm is braked (the creep of a sticking contact in SAP, see above).
BRAKED_SLEEP_SPEED_M_S = 1e-3
#: ... for this long, in s.
SLEEP_AFTER_S = 0.02
#: Distance added to the wake distance (and the nearest arm geometry allowed for
#: sleep), in m.
WAKE_GAP_M = 0.01


def shape_radius(shape) -> float:
    """Radius of the smallest sphere about a shape's origin that holds it, in m."""
    name = type(shape).__name__
    if name == "Box":
        return 0.5 * math.sqrt(shape.width() ** 2 + shape.depth() ** 2 + shape.height() ** 2)
    if name == "Cylinder":
        return math.hypot(shape.radius(), shape.length() / 2)
    if name == "Sphere":
        return shape.radius()
    if name == "Capsule":
        return shape.radius() + shape.length() / 2
    if name == "Ellipsoid":
        return max(shape.a(), shape.b(), shape.c())
    if name in ("Mesh", "Convex"):         # arm files as vendors write them (OBJ meshes)
        hull = shape.GetConvexHull()
        v = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
        return float(np.max(np.linalg.norm(v, axis=1))) if len(v) else 0.0
    raise ValueError(f"resting obstacles: no bounding radius for a {name} collision shape")


@dataclass
class _Body:
    ob: object            # PlacedObstacle
    radius: float         # of its geometry about the body origin, m
    asleep: bool = False
    rest_since: float | None = None


class RestingObstacles:
    """Sleep and wake of the free obstacles of a testbed (see the module docstring).

    Parameters
    ----------
    plant, scene_graph : MultibodyPlant, SceneGraph
        Of the built diagram.
    arm_instance : ModelInstanceIndex
        The arm.
    arm_geometry_ids : iterable of GeometryId
        The arm's collision geometries.
    placed : sequence of PlacedObstacle
        The obstacles of the cell; the free ones are managed.
    check_s : float
        Interval at which :meth:`update` is called, in s.
    """

    def __init__(self, plant, scene_graph, arm_instance, arm_geometry_ids, placed,
                 check_s: float = CHECK_S):
        self.plant = plant
        self.scene_graph = scene_graph
        self.check_s = check_s
        inspector = scene_graph.model_inspector()
        self.arm = []                       # (body, its geometry radius about the origin)
        self.arm_geometry = set(arm_geometry_ids)
        for b in self.plant.GetBodyIndices(arm_instance):
            body = self.plant.get_body(b)
            gids = self.plant.GetCollisionGeometriesForBody(body)
            if gids:
                self.arm.append((body, max(_geometry_reach(inspector, g) for g in gids)))
        self.instance = arm_instance
        self.lever = _revolute_levers(self.plant, arm_instance, self.arm)
        self.bodies = []
        for ob in placed:
            if not ob.spec.is_free:
                continue
            gids = self.plant.GetCollisionGeometriesForBody(ob.body)
            self.bodies.append(_Body(ob, max(_geometry_reach(inspector, g) for g in gids)))
        #: obstacle name of every geometry of each managed obstacle (pads included:
        #: they touch other obstacles, never the arm)
        self.owner = {g: b.ob.spec.name for b in self.bodies
                      for g in self.plant.GetCollisionGeometriesForBody(b.ob.body)}
        #: (time s, obstacle name, "sleep" | "wake") of every change
        self.log: list[tuple[float, str, str]] = []
        #: True once the arm's joints are locked by its brakes
        self.arm_braked = False

    @property
    def active(self) -> bool:
        """True if the testbed has free obstacles (else :meth:`update` does nothing)."""
        return bool(self.bodies)

    def update(self, root_context, t: float, placed_names: set[str]) -> None:
        """Put resting obstacles to sleep and wake those the arm may reach by the next
        check. ``placed_names``: obstacles in the cell (parked ones are left alone)."""
        pc = self.plant.GetMyMutableContextFromRoot(root_context)
        todo = [b for b in self.bodies if b.ob.spec.name in placed_names]
        if not todo:
            return
        # A braked arm neither wakes an obstacle nor keeps one awake.
        wake_m = (-1.0 if self.arm_braked
                  else 2.0 * self._arm_speed(pc) * self.check_s + WAKE_GAP_M)
        # awake obstacles that move wake the sleeping ones they may reach, as the arm does
        speed = {b.ob.spec.name: self._body_speed(pc, b.ob.body, b.radius)
                 for b in todo if not b.asleep}
        at_rest = BRAKED_SLEEP_SPEED_M_S if self.arm_braked else SLEEP_SPEED_M_S
        reach = {name: 2.0 * v * self.check_s + WAKE_GAP_M for name, v in speed.items()
                 if v > at_rest}
        sg = self.scene_graph.GetMyContextFromRoot(root_context)
        query = self.scene_graph.get_query_output_port().Eval(sg)
        near = self._near(query, wake_m, reach)
        for b in todo:
            name = b.ob.spec.name
            if b.asleep:
                if name in near:
                    b.ob.body.Unlock(pc)
                    b.asleep = False
                    b.rest_since = None
                    self.log.append((t, name, "wake"))
                continue
            if name in near or speed[name] > at_rest:
                b.rest_since = None
                continue
            if b.rest_since is None:
                b.rest_since = t
            elif t - b.rest_since >= SLEEP_AFTER_S - 1e-9:
                b.ob.body.Lock(pc)
                b.asleep = True
                self.log.append((t, name, "sleep"))

    def settled(self, placed_names: set[str]) -> bool:
        """True when nothing in the cell can move until something is placed: the arm is
        braked and every managed obstacle of ``placed_names`` sleeps (:meth:`update`
        would change nothing)."""
        return self.arm_braked and all(b.asleep for b in self.bodies
                                       if b.ob.spec.name in placed_names)

    def placed(self, name: str) -> None:
        """An obstacle was (re)placed: it starts awake."""
        for b in self.bodies:
            if b.ob.spec.name == name:
                b.asleep = False
                b.rest_since = None

    def _arm_speed(self, pc) -> float:
        """An upper bound of the speed of every point of the arm's geometry, m/s."""
        if self.lever is not None:
            # revolute chain: |v_P| <= sum_j |q'_j| |P - O_j| <= sum_j |q'_j| lever_j
            return float(np.abs(self.plant.GetVelocities(pc, self.instance)) @ self.lever)
        v = 0.0
        for body, radius in self.arm:
            v = max(v, self._body_speed(pc, body, radius))
        return v

    def _body_speed(self, pc, body, radius: float) -> float:
        V = self.plant.EvalBodySpatialVelocityInWorld(pc, body)
        u, w = V.translational(), V.rotational()
        return (math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
                + math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * radius)

    def _near(self, query, arm_m: float, reach: dict[str, float]) -> set[str]:
        """Managed obstacles closer than ``arm_m`` to an arm geometry, or closer to a
        moving obstacle ``name`` than ``reach[name]``."""
        near = set()
        limit = max([arm_m, *reach.values()])
        if limit < 0:
            return near
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(limit):
            a, b = self.owner.get(pair.id_A), self.owner.get(pair.id_B)
            if pair.id_A in self.arm_geometry:
                a = _ARM
            if pair.id_B in self.arm_geometry:
                b = _ARM
            for x, y in ((a, b), (b, a)):
                if x is None or x is _ARM or y is None or x == y:
                    continue
                if (y is _ARM and pair.distance < arm_m) or pair.distance < reach.get(y, -1.0):
                    near.add(x)
        return near


_ARM = object()         # marks arm geometry in _near


def _revolute_levers(plant, instance, arm_bodies) -> np.ndarray | None:
    """Per joint of a serial chain of revolute joints, a bound of the distance from
    its origin to any point of the arm's geometry outboard of it, in any
    configuration: the distances between the following joint origins (fixed in
    their bodies) plus the largest geometry radius outboard. None for any other
    arm (the speed is then bounded from the body velocities)."""
    from pydrake.multibody.tree import RevoluteJoint

    joints = [plant.get_joint(j) for j in plant.GetJointIndices(instance)
              if plant.get_joint(j).num_velocities() > 0]
    if len(joints) != plant.num_velocities(instance):
        return None
    if not all(isinstance(j, RevoluteJoint) for j in joints):
        return None
    # bodies moving with each joint's child (welded to it: a tool, a payload)
    welded = [{int(b.index()) for b in plant.GetBodiesWeldedTo(j.child_body())} for j in joints]
    for k in range(len(joints) - 1):
        if int(joints[k + 1].parent_body().index()) not in welded[k]:
            return None                     # not one serial chain
    context = plant.CreateDefaultContext()
    origin = [j.frame_on_child().CalcPoseInWorld(context).translation() for j in joints]
    links = [float(np.linalg.norm(origin[k + 1] - origin[k])) for k in range(len(joints) - 1)]
    # largest distance from a joint's origin to geometry moving with its child
    outboard = []
    for k, bodies in enumerate(welded):
        far = 0.0
        for body, radius in arm_bodies:
            if int(body.index()) in bodies:
                p = body.EvalPoseInWorld(context).translation()
                far = max(far, float(np.linalg.norm(p - origin[k])) + radius)
        outboard.append(far)
    levers = [sum(links[k:]) + max(outboard[k:]) for k in range(len(joints))]
    return np.array(levers)


def _geometry_reach(inspector, gid) -> float:
    """Distance from the body origin that holds geometry ``gid``, in m."""
    X_BG = inspector.GetPoseInFrame(gid)
    return float(np.linalg.norm(X_BG.translation())) + shape_radius(inspector.GetShape(gid))
