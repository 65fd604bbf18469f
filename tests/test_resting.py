"""Free obstacles at rest: stable support on pads, sleep and wake, the floor."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, HalfSpace, Sphere
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from drake_plant.plant import obstacles as obs
from drake_plant.plant.resting import RestingObstacles, shape_radius
from drake_plant.scenario import load_scenario
from drake_plant.simulate import simulate_scenario
from drake_plant.testbed import build_testbed, run_testbed

SCEN = Path(__file__).resolve().parent.parent / "scenarios"


def _default_in_cycle_1(**run):
    """The default scenario with its box placed in cycle 1: one cycle, the collision
    about 3.7 s in."""
    sc = load_scenario(SCEN / "default.toml")
    sc.obstacles[0].place_cycle = 1
    sc.run.update(dict(cycles=1.0), **run)
    return sc


def test_shape_radius_bounds_each_shape():
    assert shape_radius(Box(0.2, 0.4, 0.4)) == pytest.approx(0.3)
    assert shape_radius(Cylinder(0.3, 0.8)) == pytest.approx(0.5)
    assert shape_radius(Sphere(0.1)) == pytest.approx(0.1)
    assert shape_radius(Capsule(0.1, 0.4)) == pytest.approx(0.3)
    assert shape_radius(Ellipsoid(0.1, 0.3, 0.2)) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="HalfSpace"):
        shape_radius(HalfSpace())


def test_free_box_gets_eight_corner_pads_and_a_fixed_one_none():
    sc = _default_in_cycle_1()
    fixed = load_scenario(SCEN / "post_steel.toml").obstacles[0]
    fixed.name, fixed.place_cycle = "post", None
    sc.obstacles.append(fixed)
    tb = build_testbed(sc)
    box, post = tb.placed
    assert len(box.pad_ids) == 8 and post.pad_ids == []
    inspector = tb.scene_graph.model_inspector()
    corners = sorted(tuple(np.round(inspector.GetPoseInFrame(g).translation(), 6))
                     for g in box.pad_ids)
    half = np.array(sc.obstacles[0].size_m) / 2
    assert corners == sorted(tuple(np.round(half * [x, y, z], 6))
                             for x in (-1, 1) for y in (-1, 1) for z in (-1, 1))


def test_box_placed_on_its_table_comes_to_rest():
    # A box in one box/box point contact with its table rocks from corner to
    # corner for ever (the fallback's single contact point flips each step);
    # on its pads it settles.
    sc = _default_in_cycle_1()
    sc.obstacles[0].place_time_s = 0.0
    tb = build_testbed(sc)
    sim = Simulator(tb.diagram)
    context = sim.get_mutable_context()
    pc = tb.plant.GetMyMutableContextFromRoot(context)
    tb.plant.SetPositions(pc, tb.arm_instance, tb.reference.q[0])
    obs.park_all(tb.plant, pc, tb.placed)
    sim.AdvanceTo(0.3)
    box = tb.placed[0].body
    V = tb.plant.EvalBodySpatialVelocityInWorld(pc, box)
    assert np.linalg.norm(V.translational()) < 1e-5
    assert np.linalg.norm(V.rotational()) < 1e-4
    rpy = RollPitchYaw(tb.plant.EvalBodyPoseInWorld(pc, box).rotation()).vector()
    assert np.max(np.abs(rpy)) < 1e-6
    contacts = tb.plant.get_contact_results_output_port().Eval(pc)
    assert contacts.num_point_pair_contacts() == 4      # the four bottom pads


def test_parked_obstacles_are_never_managed():
    tb = build_testbed(_default_in_cycle_1())
    resting = RestingObstacles(tb.plant, tb.scene_graph, tb.arm_instance,
                                tb.arm_geometry_ids, tb.placed)
    context = tb.diagram.CreateDefaultContext()
    pc = tb.plant.GetMyMutableContextFromRoot(context)
    obs.park_all(tb.plant, pc, tb.placed)
    resting.update(context, 0.0, set())
    resting.update(context, 1.0, set())
    assert resting.log == [] and not resting.bodies[0].asleep


@pytest.mark.slow
def test_sleeping_box_wakes_before_the_arm_reaches_it_and_changes_nothing():
    runs = {}
    for sleep in (True, False):
        result, res, _tb = simulate_scenario(_default_in_cycle_1(sleep_resting_obstacles=sleep),
                                             sensor="c", out_dir=None, plots=False,
                                             write_trace=False)
        runs[sleep] = (result, res)
    (col,) = runs[True][0]["collisions"]
    (ref,) = runs[False][0]["collisions"]
    changes = [(e["time"], e["change"]) for e in runs[True][1].extra["sleep_wake"]]
    assert runs[False][1].extra["sleep_wake"] == []
    assert runs[True][0]["testbed"]["obstacle_sleep_wake"] == runs[True][1].extra["sleep_wake"]
    # asleep on the table, woken before the first contact; asleep again at the end only
    # if the stopped arm has left it (the carton, a soft shell since issue 11, stays
    # pressed against the stopped arm)
    kinds = [c for _, c in changes]
    assert kinds[:2] == ["sleep", "wake"] and kinds[2:] in ([], ["sleep"])
    assert changes[0][0] < changes[1][0] < col["onset_time"]
    assert all(t > col["onset_time"] for t, _ in changes[2:])
    for key in ("onset_time", "detection_time", "axes_detected"):
        assert col[key] == ref[key]
    assert col["peak_contact_force"] == pytest.approx(ref["peak_contact_force"], rel=1e-6)
    # Equal currents up to the detection; after it, while the stopped arm stays pressed
    # into the soft carton, within the current sensor's noise (20 mA rms; measured: at
    # most two 5 mA quantisation steps, in 5 of 24666 samples).
    k = int(round(col["detection_time"] / runs[True][0]["dt"]))
    a, b = runs[True][1].signals["measured_current"], runs[False][1].signals["measured_current"]
    np.testing.assert_allclose(a[:k], b[:k], atol=1e-6)
    np.testing.assert_allclose(a[k:], b[k:], atol=0.02)


@pytest.mark.slow
def test_box_knocked_off_its_table_lands_on_the_floor():
    # No reaction: the arm pushes the box off the table; it falls to the floor,
    # whose contact crashed Drake 1.51 with any body locked while the floor was
    # world geometry (drake#24773).
    result, res, tb = simulate_scenario(_default_in_cycle_1(), sensor="none", out_dir=None,
                                        plots=False, write_trace=False)
    final = res.extra["final_obstacle_position_m"]["cardboard_box"]
    half = tb.scenario.obstacles[0].size_m[2] / 2
    assert final[2] == pytest.approx(half + obs.PAD_RADIUS_M, abs=0.01)
    assert "sleep" in [e["change"] for e in res.extra["sleep_wake"]]


@pytest.mark.parametrize("name", ["default.toml", "test_arm.toml"])
def test_arm_speed_bound_holds_for_every_point_of_the_arm(name):
    tb = build_testbed(load_scenario(SCEN / name))
    resting = RestingObstacles(tb.plant, tb.scene_graph, tb.arm_instance,
                                tb.arm_geometry_ids, tb.placed)
    assert resting.lever is not None          # both arms are revolute chains
    context = tb.diagram.CreateDefaultContext()
    pc = tb.plant.GetMyMutableContextFromRoot(context)
    inspector = tb.scene_graph.model_inspector()
    rng = np.random.default_rng(1)
    n = tb.n_joints
    for _ in range(50):
        tb.plant.SetPositions(pc, tb.arm_instance, rng.uniform(-2.5, 2.5, n))
        tb.plant.SetVelocities(pc, tb.arm_instance, rng.uniform(-3.0, 3.0, n))
        bound = resting._arm_speed(pc)
        # true speed of the corners/ends of every collision geometry's bounding points
        for body, _radius in resting.arm:
            V = tb.plant.EvalBodySpatialVelocityInWorld(pc, body)
            R = tb.plant.EvalBodyPoseInWorld(pc, body).rotation()
            for g in tb.plant.GetCollisionGeometriesForBody(body):
                p_B = inspector.GetPoseInFrame(g).translation()
                r = shape_radius(inspector.GetShape(g))
                for d in np.vstack([np.eye(3), -np.eye(3)]):
                    v = V.Shift(R @ (p_B + r * d)).translational()
                    assert np.linalg.norm(v) <= bound + 1e-9


def test_a_falling_box_wakes_the_sleeping_box_it_lands_on():
    sc = _default_in_cycle_1(cycles=None, duration_s=1.5)
    lower = sc.obstacles[0]
    lower.place_time_s = 0.0
    upper = copy.deepcopy(lower)
    upper.name, upper.support, upper.mass_kg = "upper_box", None, 2.0
    upper.size_m = [0.2, 0.2, 0.2]
    upper.position_m = [lower.position_m[0], lower.position_m[1], lower.position_m[2] + 0.4]
    upper.place_cycle, upper.place_time_s = None, 0.6
    sc.obstacles.append(upper)
    tb = build_testbed(sc)
    res = run_testbed(tb)
    log = [(e["time"], e["obstacle"], e["change"]) for e in res.extra["sleep_wake"]]
    slept = [t for t, name, c in log if name == "cardboard_box" and c == "sleep"]
    woke = [t for t, name, c in log if name == "cardboard_box" and c == "wake"]
    assert slept and slept[0] < 0.6            # asleep before the upper box appears
    assert woke and 0.6 < woke[0] < 0.75       # woken by the falling box (0.1 m: 0.14 s)
    final = res.extra["final_obstacle_position_m"]
    top = lower.position_m[2] + lower.size_m[2] / 2 + obs.PAD_RADIUS_M
    assert final["upper_box"][2] == pytest.approx(top + 0.1 + obs.PAD_RADIUS_M, abs=0.01)


def test_no_collision_geometry_on_the_world_body():
    # Drake 1.51 segfaults on a contact with world-body collision geometry while any
    # body is locked (drake#24773); parked and sleeping obstacles are locked, so the
    # floor is a locked free body and nothing else may collide as world geometry.
    from pydrake.geometry import Role

    tb = build_testbed(_default_in_cycle_1())
    inspector = tb.scene_graph.model_inspector()
    world_frame = tb.plant.GetBodyFrameIdOrThrow(tb.plant.world_body().index())
    on_world = inspector.GetGeometries(world_frame, Role.kProximity)
    assert on_world == []
    assert tb.plant.GetBodyByName(obs.FLOOR_BODY).is_floating_base_body()
