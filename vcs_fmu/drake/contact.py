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

The testbed's monitor:

.. pydrake_system::

    name: ContactForceMonitor
    input_ports:
    - contact_results
    - arm_contact_forces
    output_ports:
    - contact_force

:class:`ContactMonitor` is the same ground truth for a user's own diagram and
verification tests: for every pair of a body of the watched model instance and
another body (the world body included: geometry welded to the world is the world
body's), the time of the first contact above a threshold, the force then and the
peak force, held in the context; :meth:`ContactMonitor.contacts` lists them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["BodyPairContact", "ContactEvent", "ContactForceMonitor", "ContactMonitor",
           "contact_events"]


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
        return _pair_forces(self.port.Eval(context), self._body_pair, self._geom_pair,
                            max(self.m, 1))


def _pair_forces(results: ContactResults, body_pair: dict, geom_pair: dict,
                 size: int) -> list[float]:
    """Contact force magnitudes (N) summed into ``size`` slots: a point contact by its
    (body index, body index) in ``body_pair``, a hydroelastic one by its geometry ids in
    ``geom_pair``; contacts of other pairs are left out."""
    # The sums in the order of the contact results; |F| = sqrt(F . F), which is
    # what np.linalg.norm computes for a vector (same bits), without its overhead.
    f = [0.0] * size
    for k in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(k)
        i = body_pair.get((int(info.bodyA_index()), int(info.bodyB_index())))
        if i is not None:
            force = info.contact_force()
            f[i] += math.sqrt(force.dot(force))
    for k in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(k)
        surf = info.contact_surface()
        i = geom_pair.get((surf.id_M(), surf.id_N()))
        if i is not None:
            force = info.F_Ac_W().translational()
            f[i] += math.sqrt(force.dot(force))
    return f


@dataclass(frozen=True)
class BodyPairContact:
    """The first contact of one body pair: the watched model instance's body, the other
    body, the first time the pair's contact force exceeded the threshold (s), the force
    then and the largest force seen (N)."""

    body: str
    other_body: str
    first_contact_time_s: float
    first_contact_force_n: float
    peak_force_n: float


class ContactMonitor(LeafSystem):
    """Ground truth for a user's diagram: first contact time and force per body pair.

    .. pydrake_system::

        name: ContactMonitor
        input_ports:
        - contact_results
        - generalized_contact_forces (optional)
        output_ports:
        - contact_force

    ``contact_force`` is the contact force magnitude of each body pair (N), from
    the plant's contact results (point and hydroelastic contact), in the order of
    :attr:`pairs`. A periodic discrete update every ``period_s`` records, per
    pair, the first time that force exceeds ``threshold_n``, the force then and
    the peak force since; the record is state in the context (a context can be
    cloned, reset and simulated twice with the same result), read with
    :meth:`contacts`. Connecting ``generalized_contact_forces`` (the plant's
    port of the watched model instance) lets the update skip the search of the
    contact results while nothing touches that instance. The sensor under test
    never sees any of this.

    Parameters
    ----------
    plant : MultibodyPlant
        The finalized plant.
    model_instance : ModelInstanceIndex
        The model instance watched (the arm).
    other_bodies : list of RigidBody, optional
        The bodies contacts with which count (default: every body of other model
        instances, the world body included). Contacts of the instance with itself
        never count.
    threshold_n : float
        A contact counts from this force on, N (default 1 N, as the testbed's
        ``[run] contact_threshold_n``).
    period_s : float, optional
        Recording period, s (default the plant's time step, else 1 ms).
    """

    def __init__(self, plant, model_instance, other_bodies=None, *, threshold_n: float = 1.0,
                 period_s: float | None = None) -> None:
        super().__init__()
        if not threshold_n >= 0:
            raise ValueError(f"threshold_n: must be >= 0, got {threshold_n}")
        period = period_s if period_s is not None else (plant.time_step() or 1e-3)
        if not period > 0:
            raise ValueError(f"period_s: must be > 0, got {period}")
        self.threshold_n = float(threshold_n)
        own = [plant.get_body(b) for b in plant.GetBodyIndices(model_instance)]
        own_index = {int(b.index()) for b in own}
        if other_bodies is None:
            other_bodies = [plant.get_body(b) for b in (
                BodyIndex(i) for i in range(plant.num_bodies())) if int(b) not in own_index]
        others = [b for b in other_bodies if int(b.index()) not in own_index]
        #: (body, other body) names, in the order of ``contact_force`` and the record.
        self.pairs: list[tuple[str, str]] = []
        self._body_pair: dict = {}
        self._geom_pair: dict = {}
        for a in own:
            for b in others:
                i = len(self.pairs)
                self.pairs.append((a.name(), b.name()))
                ia, ib = int(a.index()), int(b.index())
                self._body_pair[(ia, ib)] = self._body_pair[(ib, ia)] = i
                for g in plant.GetCollisionGeometriesForBody(a):
                    for h in plant.GetCollisionGeometriesForBody(b):
                        self._geom_pair[(g, h)] = self._geom_pair[(h, g)] = i
        m = max(len(self.pairs), 1)
        self._results = self.DeclareAbstractInputPort("contact_results",
                                                      AbstractValue.Make(ContactResults()))
        self._generalized = self.DeclareVectorInputPort(
            "generalized_contact_forces", plant.num_velocities(model_instance))
        self.DeclareVectorOutputPort("contact_force", m, self._calc_force)
        # The record: first contact time (NaN: none yet), force then, peak force.
        initial = np.concatenate([np.full(m, np.nan), np.zeros(2 * m)])
        self._record = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=0.0,
                                                update=self._update)

    def get_contact_results_input_port(self):
        """The ``contact_results`` input port (the plant's contact results)."""
        return self._results

    def get_generalized_contact_forces_input_port(self):
        """The ``generalized_contact_forces`` input port (optional)."""
        return self._generalized

    def get_contact_force_output_port(self):
        """The ``contact_force`` output port: force magnitude per body pair, N."""
        return self.get_output_port(0)

    def _forces(self, context) -> list[float]:
        m = max(len(self.pairs), 1)
        if self._generalized.HasValue(context) and not np.count_nonzero(
                self._generalized.Eval(context)):
            return [0.0] * m            # nothing touches the instance
        return _pair_forces(self._results.Eval(context), self._body_pair, self._geom_pair, m)

    def _calc_force(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._forces(context))

    def _update(self, context, discrete_state) -> None:
        m = max(len(self.pairs), 1)
        x = context.get_discrete_state(self._record).get_value().copy()
        f = np.asarray(self._forces(context))
        first = np.isnan(x[:m]) & (f > self.threshold_n)
        x[:m][first] = context.get_time()
        x[m:2 * m][first] = f[first]
        seen = ~np.isnan(x[:m])
        x[2 * m:][seen] = np.maximum(x[2 * m:][seen], f[seen])
        discrete_state.set_value(self._record, x)

    def contacts(self, context) -> list[BodyPairContact]:
        """The pairs that touched, in the order of their first contact (this system's
        ``context``, or the root context of its diagram)."""
        try:
            self.ValidateContext(context)
        except RuntimeError:
            context = self.GetMyContextFromRoot(context)
        m = max(len(self.pairs), 1)
        x = context.get_discrete_state(self._record).get_value()
        out = [BodyPairContact(a, b, float(x[i]), float(x[m + i]), float(x[2 * m + i]))
               for i, (a, b) in enumerate(self.pairs) if not math.isnan(x[i])]
        return sorted(out, key=lambda c: (c.first_contact_time_s, c.body, c.other_body))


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
