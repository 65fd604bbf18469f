"""Ground truth from Drake's contact results: which obstacle, when, how hard.

:class:`ContactForceMonitor` turns the plant's contact results into one
contact-force magnitude per obstacle (arm/obstacle pairs only: a box pressing
on its own table does not count), sampled with the control period. After the
run, :func:`contact_events` finds each real contact (onset = first sample
above ``contact_threshold_n``; the contact ends when the force stays below it
for ``contact_gap_s``) and its peak force, and
:func:`vcs_fmu.results.score_detections` matches the sensor's flags against
them. The sensor never sees any of this.

Drake reports no contact between two locked bodies: an obstacle put to sleep
against an arm held by its brakes (:mod:`drake_plant.plant.resting`,
:func:`drake_plant.testbed.advance`) would seem to let go. Nothing moves
while both are locked, so the loop *holds* that obstacle's force at its
last value (:meth:`ContactForceMonitor.hold`) until it wakes.

.. pydrake_system::

    name: ContactForceMonitor
    input_ports:
    - contact_results
    - arm_contact_forces
    output_ports:
    - contact_force
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["ContactEvent", "ContactForceMonitor", "contact_events"]


class ContactForceMonitor(LeafSystem):
    """Per-obstacle magnitude of the arm's contact force, in N.

    Parameters
    ----------
    plant : MultibodyPlant
        The finalized plant.
    arm_instance : ModelInstanceIndex
        The arm.
    obstacle_bodies : list of list of RigidBody
        Bodies of each obstacle (body and support).
    """

    def __init__(self, plant, arm_instance, obstacle_bodies):
        super().__init__()
        self.m = len(obstacle_bodies)
        self.arm_bodies = {int(b) for b in plant.GetBodyIndices(arm_instance)}
        self.body_to_obstacle = {}
        self.geom_to_obstacle = {}
        self.arm_geoms = set()
        for b in plant.GetBodyIndices(arm_instance):
            self.arm_geoms.update(plant.GetCollisionGeometriesForBody(plant.get_body(b)))
        for i, bodies in enumerate(obstacle_bodies):
            for b in bodies:
                self.body_to_obstacle[int(b.index())] = i
                for g in plant.GetCollisionGeometriesForBody(b):
                    self.geom_to_obstacle[g] = i
        self.port = self.DeclareAbstractInputPort("contact_results",
                                                  AbstractValue.Make(ContactResults()))
        # The arm's generalized contact forces (plant port): all zero means no
        # contact on the arm, and the contact results need not be searched.
        self.arm_forces = self.DeclareVectorInputPort("arm_contact_forces",
                                                      plant.num_velocities(arm_instance))
        # Every (arm, obstacle) pair in both orders -> the obstacle: one lookup per contact.
        self._body_pair = {}
        self._geom_pair = {}
        for a in self.arm_bodies:
            for b, i in self.body_to_obstacle.items():
                self._body_pair[(a, b)] = self._body_pair[(b, a)] = i
        for g in self.arm_geoms:
            for h, i in self.geom_to_obstacle.items():
                self._geom_pair[(g, h)] = self._geom_pair[(h, g)] = i
        # Held forces (a state set only between steps, by the loop): the value, then
        # 1 where held. No update event: the state never changes by itself.
        self._held_index = self.DeclareDiscreteState(2 * max(self.m, 1))
        # False until hold() is first called on any context: the held state is all
        # zeros then and need not be read at every step (an optimisation only; the
        # state stays the truth).
        self._may_hold = False
        self.DeclareVectorOutputPort("contact_force", max(self.m, 1), self._calc)

    def hold(self, context, i: int, force_n: float | None) -> None:
        """From now on, report ``force_n`` for obstacle ``i`` (this system's
        ``context``); None: report the contact results again."""
        x = context.get_discrete_state(self._held_index).get_value().copy()
        m = max(self.m, 1)
        x[i], x[m + i] = (0.0, 0.0) if force_n is None else (force_n, 1.0)
        context.SetDiscreteState(self._held_index, x)
        self._may_hold = True

    def _calc(self, context, output: BasicVector):
        # Every step: the common case (nothing touches the arm) costs one port
        # evaluation; the contact results are searched only when a contact exists.
        touch = not (self.arm_forces.HasValue(context) and not np.count_nonzero(
            self.arm_forces.Eval(context)))          # (ndarray.any costs 4 x more)
        if self._may_hold:
            held = context.get_discrete_state(self._held_index).get_value()
            m = max(self.m, 1)
            if np.count_nonzero(held[m:]):
                f = self._forces(context) if touch else np.zeros(m)
                output.SetFromVector(np.where(held[m:] > 0.5, held[:m], f))
                return
        if touch:
            output.SetFromVector(self._forces(context))
        else:
            output.SetZero()

    def _forces(self, context) -> list[float]:
        # The sums in the order of the contact results; |F| = sqrt(F . F), which is
        # what np.linalg.norm computes for a vector (same bits), without its overhead.
        f = [0.0] * max(self.m, 1)
        results: ContactResults = self.port.Eval(context)
        body_pair = self._body_pair
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            i = body_pair.get((int(info.bodyA_index()), int(info.bodyB_index())))
            if i is not None:
                force = info.contact_force()
                f[i] += math.sqrt(force.dot(force))
        geom_pair = self._geom_pair
        for k in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(k)
            surf = info.contact_surface()
            i = geom_pair.get((surf.id_M(), surf.id_N()))
            if i is not None:
                force = info.F_Ac_W().translational()
                f[i] += math.sqrt(force.dot(force))
        return f


@dataclass
class ContactEvent:
    """One real contact: obstacle, onset and end time (s), peak force (N)."""

    obstacle: str
    onset_index: int
    end_index: int
    onset_time: float
    end_time: float
    peak_contact_force: float


def contact_events(time: np.ndarray, force: np.ndarray, names: list[str], threshold_n: float,
                   gap_s: float) -> list[ContactEvent]:
    """Contact events per obstacle from sampled force magnitudes (T, m)."""
    events = []
    if force.size == 0:
        return events
    dt = float(time[1] - time[0]) if len(time) > 1 else 1e-3
    gap = max(1, int(round(gap_s / dt)))
    for i, name in enumerate(names):
        above = np.flatnonzero(force[:, i] > threshold_n)
        if above.size == 0:
            continue
        splits = np.flatnonzero(np.diff(above) > gap)
        starts = np.concatenate([[above[0]], above[splits + 1]])
        ends = np.concatenate([above[splits], [above[-1]]])
        for s, e in zip(starts, ends, strict=True):
            events.append(ContactEvent(name, int(s), int(e), float(time[s]), float(time[e]),
                                       float(np.max(force[s:e + 1, i]))))
    events.sort(key=lambda ev: ev.onset_time)
    return events
