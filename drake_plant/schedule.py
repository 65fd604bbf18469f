"""The events of a testbed run: placements, actions, sleeping obstacles and the brakes.

:class:`RunSchedule` owns every event the loop of :func:`drake_plant.testbed.advance`
acts on between two calls of ``Simulator.AdvanceTo``, on whole steps of ``dt`` (no drift
of summed float times):

- obstacles enter the cell at their placement times;
- ``actions`` (``(time_s, fn)``) run at the first step at or after their time;
- resting free obstacles are put to sleep and woken (:mod:`drake_plant.plant.resting`,
  unless ``[run] sleep_resting_obstacles`` is false), checked every ``check_s`` while
  anything in the cell can still move;
- after a reaction, at the step the drives'
  :meth:`~drake_plant.plant.drives.ArmDrivesAndController.brake_time_s` gives, the
  holding brakes lock every joint of the arm and of its rotors and the drives go off
  (``[reaction] brakes``); an obstacle that then sleeps against the braked arm keeps
  its contact force in the ground truth
  (:meth:`~vcs_fmu.drake.contact.ContactForceMonitor.hold`);
- a progress report every ``chunk_s`` of simulated time and at the end.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from drake_plant.plant import obstacles as obs
from drake_plant.plant.resting import RestingObstacles

__all__ = ["RunSchedule"]

#: An event's time within this of a step counts as that step (s).
_TIME_TOL_S = 1e-9


class RunSchedule:
    """The event calendar of one run of a testbed ``tb`` in the root ``context``.

    Use: ``while not s.finished: t = s.next_time(); simulator.AdvanceTo(t); s.act(t)``.

    Parameters
    ----------
    tb : drake_plant.testbed.Testbed
    context : Context
        The simulator's root context.
    chunk_s : float
        Simulated time between progress reports, in s.
    actions : list of (float, callable), optional
        ``fn()`` at the first step at or after ``time_s``.
    """

    def __init__(self, tb, context, chunk_s: float = 0.25,
                 actions: list[tuple[float, Callable[[], None]]] | None = None) -> None:
        self.tb = tb
        self.context = context
        self.plant_context = tb.plant.GetMyMutableContextFromRoot(context)
        self.dt = dt = tb.dt
        self.actions = list(actions or [])
        todo = [(ob.place_time_s, 0, i) for i, ob in enumerate(tb.placed) if ob.place_time_s > 0]
        todo += [(t_s, 1, i) for i, (t_s, _fn) in enumerate(self.actions)]
        todo.sort()
        self.todo = todo
        self.in_cell = {ob.spec.name for ob in tb.placed if ob.place_time_s <= 0}
        resting = (RestingObstacles(tb.plant, tb.scene_graph, tb.arm_instance,
                                   tb.arm_geometry_ids, tb.placed)
                   if tb.scenario.run.sleep_resting_obstacles else None)
        self.resting = resting if resting is not None and resting.active else None
        self.end_k = int(round(tb.duration_s / dt))
        self.report_k = max(1, int(round(chunk_s / dt)))
        self.check_k = (max(1, int(round(self.resting.check_s / dt)))
                        if self.resting is not None else self.end_k)
        self.drives = tb.drives_system
        self.drives_context = self.drives.GetMyMutableContextFromRoot(context)
        #: The brakes' record once they engaged (``time_s``, ``max_joint_speed_rad_s``).
        self.brakes: dict | None = None
        # The reaction must be seen before its brake step: steps no longer than the time
        # from a reaction's start to its brakes.
        brake_lead = self.drives.brake_time_s(0.0)   # the brakes' time after a reaction at 0
        self.brake_lead_k = None if brake_lead is None else max(1, int(round(brake_lead / dt)))
        self.braking_k: int | None = None          # the brake step, once a reaction is seen
        self.k = 0

    @property
    def finished(self) -> bool:
        """The run reached its duration."""
        return self.k >= self.end_k

    @property
    def report_due(self) -> bool:
        """The step just reached ends a progress chunk (or the run)."""
        return self.k % self.report_k == 0 or self.k == self.end_k

    def _watching(self) -> bool:
        """Something in the cell can still move: sleep and wake checks are due."""
        return (self.resting is not None and bool(self.in_cell)
                and not self.resting.settled(self.in_cell))

    def next_time(self) -> float:
        """The time of the next step the loop must stop at (s); advances the step count."""
        k = self.k
        step_k = self.check_k if self._watching() else self.report_k
        if self.brake_lead_k is not None and self.braking_k is None:
            step_k = min(step_k, self.brake_lead_k)
        k_next = min(self.end_k, k + step_k, (k // self.report_k + 1) * self.report_k)
        if self.braking_k is not None and self.brakes is None:
            k_next = min(k_next, self.braking_k)
        if self.todo:
            k_next = min(k_next, max(k + 1, math.ceil(self.todo[0][0] / self.dt - 1e-6)))
        self.k = k_next
        return k_next * self.dt

    def act(self, t: float) -> None:
        """Everything due at ``t``, the time :meth:`next_time` returned."""
        self._place_and_act(t)
        self._brake_if_due(t)
        if self._watching():
            if self.brakes is not None:
                self._sleep_holding_forces(t)
            else:
                self.resting.update(self.context, t, self.in_cell)

    def sleep_log(self) -> list[dict]:
        """The sleep/wake changes: ``time``, ``obstacle``, ``change``."""
        if self.resting is None:
            return []
        return [dict(time=t_, obstacle=name, change=what) for t_, name, what in self.resting.log]

    def _place_and_act(self, t: float) -> None:
        tb = self.tb
        while self.todo and self.todo[0][0] <= t + _TIME_TOL_S:
            _t, kind, i = self.todo.pop(0)
            if kind == 1:
                self.actions[i][1]()
                continue
            ob = tb.placed[i]
            obs.place(tb.plant, self.plant_context, ob)
            self.in_cell.add(ob.spec.name)
            if self.resting is not None:
                self.resting.placed(ob.spec.name)

    def _brake_if_due(self, t: float) -> None:
        if self.brake_lead_k is None or self.brakes is not None:
            return
        if self.braking_k is None:
            t_brake = self.drives.brake_time_s(self.drives.reaction_time_s(self.drives_context))
            if t_brake is not None:
                self.braking_k = int(round(t_brake / self.dt))
                if self.braking_k < self.k:
                    raise RuntimeError(f"advance: a reaction seen after its brake step "
                                       f"({self.k} > {self.braking_k})")
        if self.braking_k is not None and self.k == self.braking_k:
            self.brakes = self._engage_brakes(t)
            if self.resting is not None:
                self.resting.arm_braked = True

    def _engage_brakes(self, t: float) -> dict:
        """Lock every joint of the arm and of its rotors, switch the drives off."""
        tb, pc = self.tb, self.plant_context
        speed = float(np.max(np.abs(tb.plant.GetVelocities(pc, tb.arm_instance)), initial=0.0))
        # A fixed obstacle touching the arm: no moving body is left in the contact, which
        # Drake then leaves out of its results; the force stays what it was.
        mc = tb.monitor.GetMyMutableContextFromRoot(self.context)
        force = tb.monitor.GetOutputPort("contact_force").Eval(mc).copy()
        for i, ob in enumerate(tb.placed):
            if not ob.spec.is_free and force[i] > 0.0:
                tb.monitor.hold(mc, i, float(force[i]))
        instances = [tb.arm_instance] + ([tb.rotors.instance] if tb.rotors is not None else [])
        for instance in instances:
            for j in tb.plant.GetJointIndices(instance):
                joint = tb.plant.get_joint(j)
                if joint.num_velocities() > 0:
                    joint.Lock(pc)
        self.drives.engage_brakes(self.drives_context)
        return {"time_s": t, "max_joint_speed_rad_s": speed}

    def _sleep_holding_forces(self, t: float) -> None:
        """``resting.update`` with the arm braked: an obstacle that falls asleep keeps the
        contact force it had (Drake reports none between two locked bodies)."""
        tb, resting = self.tb, self.resting
        mc = tb.monitor.GetMyMutableContextFromRoot(self.context)
        before = tb.monitor.GetOutputPort("contact_force").Eval(mc).copy()
        seen = len(resting.log)
        resting.update(self.context, t, self.in_cell)
        index = {ob.spec.name: i for i, ob in enumerate(tb.placed)}
        for _t, name, change in resting.log[seen:]:
            i = index[name]
            tb.monitor.hold(mc, i, float(before[i]) if change == "sleep" else None)
