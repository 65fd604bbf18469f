"""Obstacles: boxes, cylinders and spheres of real materials, fixed or free.

Each obstacle is a body with a floating joint. Until its placement time it is
parked far from the cell, locked; at placement it is moved to its pose in the
path: a fixed obstacle stays locked (welded in effect), a free one (with mass,
e.g. the paper's 15 kg cardboard box) is unlocked and rests on its support
(a fixed table of the support's material, under it). Obstacle geometry is
compliant hydroelastic (modulus, Hunt-Crossley dissipation and friction from
the material table) unless declared ``contact = "point"``; the arm's geometry
is rigid hydroelastic, so arm/obstacle pairs give hydroelastic contact and a
box on its table (no hydroelastic properties on the table) falls back to
point contact, which is cheaper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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

from drake_plant.materials import Material, arm_friction, geometry_friction, get_material
from drake_plant.scenario import Obstacle

PARK_X_M = 60.0
ARM_RESOLUTION_HINT_M = 0.04
OBSTACLE_RESOLUTION_HINT_M = 0.02
#: Supports without hydroelastic properties: a box on its table is in point contact
#: (cheap). True gives the table rigid hydroelastic properties and a pressure patch
#: under the box; measured 1.4-1.6 x the wall time of a run with the box placed.
SUPPORT_RIGID_HYDROELASTIC = False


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
            # Rest the free body 0.5 mm above the table; it settles in a few ms.
            if spec.is_free:
                X_place = RigidTransform(rpy, np.array(spec.position_m) + [0, 0, 5e-4])
        if spec.place_cycle is not None:
            t_place = (spec.place_cycle - 1) * cycle_period_s + spec.place_time_s
        else:
            t_place = spec.place_time_s
        placed.append(PlacedObstacle(spec, mat, body, X_place, support_body, X_support, t_place))
    return placed


def park_pose(i: int, j: int = 0) -> RigidTransform:
    """Parking pose of body j of obstacle i, far from the cell and from each other."""
    return RigidTransform(np.array([PARK_X_M + 5.0 * i, 5.0 * j, 10.0]))


def add_floor(plant: MultibodyPlant):
    """The floor at z = 0 (a 40 m x 40 m slab, point contact): where a box knocked off
    its table lands. Returns its geometry id; only free obstacles collide with it
    (see :func:`floor_filter`)."""
    props = ProximityProperties()
    # Concrete floor: stiff, little rebound, friction about 0.6 against cardboard/wood.
    AddContactMaterial(1.0, 1.0e7, CoulombFriction(0.6, 0.5), props)
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([0, 0, -0.005]),
                                 Box(6.0, 6.0, 0.01), "floor_visual",
                                 np.array([0.75, 0.75, 0.72, 1.0]))
    return plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.5]),
                                           Box(40.0, 40.0, 1.0), "floor_collision", props)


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
    """Park and lock every obstacle not placed at t = 0; place the others."""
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
