"""Obstacles: boxes, cylinders and spheres of real materials, fixed or free.

Each obstacle is a body with a floating joint. Until its placement time it is
parked far from the cell, locked; at placement it is moved to its pose in the
path: a fixed obstacle stays locked (welded in effect), a free one (with mass,
e.g. the paper's 15 kg cardboard box) is unlocked and rests on its support
(a fixed table of the support's material, under it). Obstacle geometry is
compliant hydroelastic (modulus, Hunt-Crossley dissipation and friction from
the material table) unless declared ``contact = "point"``; the arm's geometry
is rigid hydroelastic, so arm/obstacle pairs give hydroelastic contact and a
free body rests on its table (no hydroelastic properties on the table) on
point contacts at small pads: spheres at the eight corners of a box, or on the
two rims of a cylinder, standing :data:`PAD_RADIUS_M` proud of its faces. A
single box/box point contact (what the fallback gives without pads) flips
between two corners every step, so the box rocks for ever by about 0.002 deg
and costs the contact solver 0.1-0.4 ms per step; on its pads it settles
within a few ms. The pads touch only supports, the floor and other
obstacles; the arm touches the obstacle's own (hydroelastic) geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    Cylinder,
    ProximityProperties,
    Role,
    RoleAssign,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia

from drake_plant.plant.materials import Material, arm_friction, geometry_friction, get_material
from drake_plant.scenario import Obstacle

PARK_X_M = 60.0
ARM_RESOLUTION_HINT_M = 0.04
OBSTACLE_RESOLUTION_HINT_M = 0.02
#: Supports without hydroelastic properties: a box on its table is in point contact
#: (cheap). True gives the table rigid hydroelastic properties and a pressure patch
#: under the box; measured 1.4-1.6 x the wall time of a run with the box placed.
SUPPORT_RIGID_HYDROELASTIC = False
#: Radius of the contact pads of a free body (how far they stand out of its faces).
PAD_RADIUS_M = 0.002
#: Pads on each rim of a free cylinder.
CYLINDER_RIM_PADS = 8


@dataclass
class PlacedObstacle:
    """Bodies and poses of one obstacle of the scenario."""

    spec: Obstacle
    material: Material
    body: object
    X_place: RigidTransform
    support_body: object | None = None
    X_support: RigidTransform | None = None
    place_time_s: float = 0.0
    pad_ids: list = field(default_factory=list)

    @property
    def bodies(self) -> list:
        """The obstacle body and its support, if any."""
        return [self.body] + ([self.support_body] if self.support_body is not None else [])


def _shape(spec: Obstacle):
    if spec.shape == "box":
        return Box(*spec.size_m)
    if spec.shape == "cylinder":
        return Cylinder(spec.radius_m, spec.length_m)
    return Sphere(spec.radius_m)


def _half_height(spec: Obstacle) -> float:
    if spec.shape == "box":
        return spec.size_m[2] / 2
    if spec.shape == "cylinder":
        return spec.length_m / 2
    return spec.radius_m


def _inertia(spec: Obstacle, mass: float) -> SpatialInertia:
    if spec.shape == "box":
        return SpatialInertia.SolidBoxWithMass(mass, *spec.size_m)
    if spec.shape == "cylinder":
        return SpatialInertia.SolidCylinderWithMass(mass, spec.radius_m, spec.length_m,
                                                    [0, 0, 1])
    return SpatialInertia.SolidSphereWithMass(mass, spec.radius_m)


def _pad_centres(spec: Obstacle) -> list[np.ndarray]:
    """Pad centres of a free body in its frame: the corners of a box, points on the
    rims of a cylinder; none for a sphere (one point contact is its true support)."""
    if spec.shape == "box":
        half = np.array(spec.size_m) / 2
        return [half * np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1)
                for sz in (-1, 1)]
    if spec.shape == "cylinder":
        angles = 2 * math.pi * np.arange(CYLINDER_RIM_PADS) / CYLINDER_RIM_PADS
        return [np.array([spec.radius_m * math.cos(a), spec.radius_m * math.sin(a),
                          sz * spec.length_m / 2]) for sz in (-1, 1) for a in angles]
    return []


def _props(material: Material, compliant: bool, arm_mu: tuple[float, float],
           rigid: bool = False):
    props = ProximityProperties()
    friction = CoulombFriction(geometry_friction(material.friction_static, arm_mu[0]),
                               geometry_friction(material.friction_dynamic, arm_mu[1]))
    AddContactMaterial(material.hunt_crossley_dissipation_s_m, material.point_stiffness_n_m,
                       friction, props)
    if compliant:
        AddCompliantHydroelasticProperties(OBSTACLE_RESOLUTION_HINT_M,
                                           material.hydroelastic_modulus_pa, props)
    elif rigid:
        AddRigidHydroelasticProperties(OBSTACLE_RESOLUTION_HINT_M * 5, props)
    return props


def make_arm_rigid_hydroelastic(plant: MultibodyPlant, scene_graph, instance) -> list:
    """Give every collision geometry of the arm rigid hydroelastic properties.

    Works on any arm file (before ``Finalize``). Returns the geometry ids.
    """
    inspector = scene_graph.model_inspector()
    mu_s, mu_d = arm_friction()
    ids = []
    for b in plant.GetBodyIndices(instance):
        for gid in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
            old = inspector.GetProximityProperties(gid)
            props = ProximityProperties(old) if old is not None else ProximityProperties()
            for group, name in (("material", "coulomb_friction"),
                                ("material", "hunt_crossley_dissipation"),
                                ("material", "point_contact_stiffness"),
                                ("hydroelastic", "compliance_type"),
                                ("hydroelastic", "resolution_hint")):
                if props.HasProperty(group, name):
                    props.RemoveProperty(group, name)
            AddContactMaterial(1.0, 1e6, CoulombFriction(mu_s, mu_d), props)
            AddRigidHydroelasticProperties(ARM_RESOLUTION_HINT_M, props)
            scene_graph.AssignRole(plant.get_source_id(), gid, props, RoleAssign.kReplace)
            ids.append(gid)
    return ids


def add_obstacles(plant: MultibodyPlant, obstacles: list[Obstacle], cycle_period_s: float,
                  where: str) -> list[PlacedObstacle]:
    """Add the scenario's obstacles (parked) to ``plant`` before ``Finalize``."""
    arm_mu = arm_friction()
    placed = []
    for spec in obstacles:
        w = f"{where} [[obstacles]] {spec.name!r}"
        mat = get_material(spec.material, w)
        instance = plant.AddModelInstance(f"obstacle_{spec.name}")
        mass = spec.mass_kg if spec.mass_kg is not None else 100.0
        body = plant.AddRigidBody(spec.name, instance, _inertia(spec, mass))
        shape = _shape(spec)
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"{spec.name}_collision",
                                        _props(mat, spec.contact == "hydroelastic", arm_mu))
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, f"{spec.name}_visual",
                                     np.array(mat.color))
        pad_ids = []
        if spec.is_free:
            pad_props = _props(mat, False, arm_mu)
            for k, p in enumerate(_pad_centres(spec)):
                pad_ids.append(plant.RegisterCollisionGeometry(
                    body, RigidTransform(p), Sphere(PAD_RADIUS_M), f"{spec.name}_pad{k}",
                    pad_props))
        lift = PAD_RADIUS_M if pad_ids else 0.0
        rpy = RollPitchYaw(*[math.radians(a) for a in spec.rpy_deg])
        X_place = RigidTransform(rpy, np.array(spec.position_m))
        support_body = X_support = None
        if spec.support is not None:
            smat = get_material(spec.support.material, f"{w} support")
            sx, sy, sz = spec.support.size_m
            support_body = plant.AddRigidBody(f"{spec.name}_support", instance,
                                              SpatialInertia.SolidBoxWithMass(50.0, sx, sy, sz))
            sbox = Box(sx, sy, sz)
            plant.RegisterCollisionGeometry(support_body, RigidTransform(), sbox,
                                            f"{spec.name}_support_collision",
                                            _props(smat, False, arm_mu,
                                                   rigid=SUPPORT_RIGID_HYDROELASTIC))
            plant.RegisterVisualGeometry(support_body, RigidTransform(), sbox,
                                         f"{spec.name}_support_visual", np.array(smat.color))
            top = spec.position_m[2] - _half_height(spec)
            if spec.rpy_deg != [0.0, 0.0, 0.0] and spec.is_free:
                raise ValueError(f"{w} rpy_deg: a free obstacle on a support must stand upright")
            X_support = RigidTransform(np.array([spec.position_m[0], spec.position_m[1],
                                                 top - sz / 2]))
            # Rest the free body (on its pads) 0.5 mm above the table; it settles in a
            # few ms.
            if spec.is_free:
                X_place = RigidTransform(rpy, np.array(spec.position_m) + [0, 0, lift + 5e-4])
        if spec.place_cycle is not None:
            t_place = (spec.place_cycle - 1) * cycle_period_s + spec.place_time_s
        else:
            t_place = spec.place_time_s
        placed.append(PlacedObstacle(spec, mat, body, X_place, support_body, X_support, t_place,
                                     pad_ids))
    return placed


def park_pose(i: int, j: int = 0) -> RigidTransform:
    """Parking pose of body j of obstacle i, far from the cell and from each other."""
    return RigidTransform(np.array([PARK_X_M + 5.0 * i, 5.0 * j, 10.0]))


#: Name of the floor body (a locked free body, see :func:`add_floor`).
FLOOR_BODY = "cell_floor"
FLOOR_POSE = RigidTransform([0.0, 0.0, -0.5])


def add_floor(plant: MultibodyPlant):
    """The floor at z = 0 (a 40 m x 40 m slab, point contact): where a box knocked off
    its table lands. Returns its geometry id; only free obstacles collide with it
    (see :func:`floor_filter`).

    The slab is a free body that :func:`park_all` locks at :data:`FLOOR_POSE`, not
    geometry on the world body: with any joint locked (parked obstacles, resting
    ones, see :mod:`drake_plant.plant.resting`), Drake 1.51 crashes in
    ``CalcGeometryContactData`` on a contact with world-body geometry
    (RobotLocomotion/drake#24773)."""
    props = ProximityProperties()
    # Concrete floor: stiff, little rebound, friction about 0.6 against cardboard/wood.
    AddContactMaterial(1.0, 1.0e7, CoulombFriction(0.6, 0.5), props)
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([0, 0, -0.005]),
                                 Box(6.0, 6.0, 0.01), "floor_visual",
                                 np.array([0.75, 0.75, 0.72, 1.0]))
    body = plant.AddRigidBody(FLOOR_BODY, plant.AddModelInstance(FLOOR_BODY),
                              SpatialInertia.SolidBoxWithMass(1e5, 40.0, 40.0, 1.0))
    plant.SetDefaultFloatingBaseBodyPose(body, FLOOR_POSE)
    return plant.RegisterCollisionGeometry(body, RigidTransform(), Box(40.0, 40.0, 1.0),
                                           "floor_collision", props)


def floor_filter(plant: MultibodyPlant, floor_id, arm_geometry_ids, placed) -> object:
    """Geometry set the floor must not collide with: the arm and fixed obstacle bodies."""
    from pydrake.geometry import GeometrySet

    ids = list(arm_geometry_ids)
    for ob in placed:
        bodies = [] if ob.spec.is_free else [ob.body]
        if ob.support_body is not None:
            bodies.append(ob.support_body)
        for b in bodies:
            ids += plant.GetCollisionGeometriesForBody(b)
    return GeometrySet(ids)


def park_all(plant: MultibodyPlant, plant_context, placed: list[PlacedObstacle]) -> None:
    """Park and lock every obstacle not placed at t = 0; place the others; lock the
    floor (if any) in place."""
    if plant.HasBodyNamed(FLOOR_BODY):
        floor = plant.GetBodyByName(FLOOR_BODY)
        plant.SetFreeBodyPose(plant_context, floor, FLOOR_POSE)
        plant.SetFreeBodySpatialVelocity(plant_context, floor, _zero_velocity())
        floor.Lock(plant_context)
    for i, ob in enumerate(placed):
        if ob.place_time_s <= 0:
            place(plant, plant_context, ob)
            continue
        for j, b in enumerate(ob.bodies):
            plant.SetFreeBodyPose(plant_context, b, park_pose(i, j))
            plant.SetFreeBodySpatialVelocity(plant_context, b, _zero_velocity())
            b.Lock(plant_context)


def place(plant: MultibodyPlant, plant_context, ob: PlacedObstacle) -> None:
    """Move an obstacle (and its support) into the cell; unlock it if free."""
    if ob.support_body is not None:
        plant.SetFreeBodyPose(plant_context, ob.support_body, ob.X_support)
        plant.SetFreeBodySpatialVelocity(plant_context, ob.support_body, _zero_velocity())
        ob.support_body.Lock(plant_context)
    plant.SetFreeBodyPose(plant_context, ob.body, ob.X_place)
    plant.SetFreeBodySpatialVelocity(plant_context, ob.body, _zero_velocity())
    if ob.spec.is_free:
        ob.body.Unlock(plant_context)
    else:
        ob.body.Lock(plant_context)


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))


def intersections(plant: MultibodyPlant, scene_graph, plant_context, sg_context,
                  arm_geometry_ids, obstacle_bodies) -> list[tuple[str, str, float]]:
    """Arm/obstacle geometry pairs that overlap now: (arm body, obstacle body, depth m)."""
    query = scene_graph.get_query_output_port().Eval(sg_context)
    inspector = query.inspector()
    arm_ids = set(arm_geometry_ids)
    obstacle_ids = {}
    for b in obstacle_bodies:
        for gid in plant.GetCollisionGeometriesForBody(b):
            obstacle_ids[gid] = b.name()
    hits = []
    for pair in query.ComputePointPairPenetration():
        a, b = pair.id_A, pair.id_B
        if a in obstacle_ids and b in arm_ids:
            a, b = b, a
        if a in arm_ids and b in obstacle_ids:
            arm_body = plant.GetBodyFromFrameId(inspector.GetFrameId(a)).name()
            hits.append((arm_body, obstacle_ids[b], pair.depth))
    return hits


__all__ = ["PlacedObstacle", "add_floor", "add_obstacles", "floor_filter", "intersections",
           "make_arm_rigid_hydroelastic", "park_all", "place", "Role"]
