"""Baseline: the generalised-momentum residual observer (De Luca and Mattone).

A. De Luca, R. Mattone, "Sensorless robot collision detection and hybrid
force/motion control", IEEE ICRA 2005; S. Haddadin, A. De Luca, A.
Albu-Schaeffer, "Robot collisions: a survey on detection, isolation, and
identification", IEEE Trans. Robotics 33(6), 2017, Section IV.

With the generalised momentum p = M(q) q', the robot dynamics
M q'' + C q' + g + tau_f = tau + tau_ext give p' = tau + tau_ext - tau_f
+ C^T q' - g. The residual

    r(t) = K_O [ p(t) - p(0) - int_0^t (tau - tau_f - n(q, q') + M'(q) q' + r) ds ]

with n = C q' + g (so that C^T q' - g = M' q' - n) obeys r' = K_O (tau_ext - r):
a first-order low-pass image of the external joint torque, needing no
acceleration. Here it is fed by the *same imperfect internal model* the
controller uses (its masses, inertias, friction and torque constants), with
the joint positions and velocities the drives have, never the plant's exact
state: the motor-side encoder reading (quantised to ``[drives]
encoder_counts_per_rev``) and the drive's velocity estimate (its backward
difference through a first-order filter), as recorded by
:func:`drake_plant.evaluation.runs.record`; the torque from the measured
currents, tau = K_I^ I; M' q' is the backward difference of M over one sample.
With elastic joints the encoder reads the motor side, so the observer's rigid
model sees the gearbox twist in its residual, as a robot's does. A collision is
|r_i| above a constant per-joint threshold.

This is post-processing on a recorded run (the observer is not in the loop):
enough to compare detection times and false alarms with the virtual sensor.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import MultibodyForces

__all__ = ["MomentumObserver", "detect", "thresholds_from_soak"]


class MomentumObserver:
    """Generalised-momentum residual of a model plant.

    Parameters
    ----------
    plant : MultibodyPlant
        Finalized plant whose joints are the observed ones (n velocities).
    context : Context
        Its context holding the *model's* parameters (may differ from the true
        arm's, as in the controller).
    torque_constant_nm_a : array_like, shape (n,)
        Model torque constants K_I^, joint-side Nm per A.
    friction : callable, optional
        ``friction(qd) -> (n,)`` model friction torque, Nm (default none).
    gain : float or array_like
        Observer gain K_O, 1/s (default 50: a 8 Hz residual bandwidth).
    """

    def __init__(self, plant, context, torque_constant_nm_a, friction=None, gain=50.0):
        self.plant = plant
        self.context = context
        self.n = plant.num_velocities()
        self.k_i = np.broadcast_to(np.asarray(torque_constant_nm_a, float), (self.n,)).copy()
        self.friction = friction
        self.gain = np.broadcast_to(np.asarray(gain, float), (self.n,)).copy()
        self._forces = MultibodyForces(plant)

    def _mass_and_bias(self, q, qd):
        self.plant.SetPositionsAndVelocities(self.context, np.concatenate([q, qd]))
        M = self.plant.CalcMassMatrix(self.context)
        self.plant.CalcForceElementsContribution(self.context, self._forces)
        n = self.plant.CalcInverseDynamics(self.context, np.zeros(self.n), self._forces)
        if self.friction is not None:
            n = n + self.friction(qd)
        return M, n

    def residual(self, q, qd, current, dt: float, progress=None) -> np.ndarray:
        """Residual r (T, n), Nm, of a recorded run.

        Parameters
        ----------
        q, qd : (T, n) measured joint positions (rad) and velocities (rad/s).
        current : (T, n) measured motor currents, A.
        dt : sample period, s.
        """
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        tau = np.asarray(current, float) * self.k_i
        T = q.shape[0]
        r = np.zeros((T, self.n))
        M_prev, _ = self._mass_and_bias(q[0], qd[0])
        p0 = M_prev @ qd[0]
        integral = np.zeros(self.n)
        r_k = np.zeros(self.n)
        for k in range(T):
            M, n = self._mass_and_bias(q[k], qd[k])
            m_dot_qd = (M - M_prev) @ qd[k] / dt
            integral += (tau[k] - n + m_dot_qd + r_k) * dt
            r_k = self.gain * (M @ qd[k] - p0 - integral)
            r[k] = r_k
            M_prev = M
            if progress is not None and k % 10_000 == 0:
                progress(k, T)
        return r


def detect(residual: np.ndarray, threshold) -> np.ndarray:
    """Per-joint collision flags |r_i| > threshold_i, (T, n) bool."""
    return np.abs(residual) > np.asarray(threshold, float)


def thresholds_from_soak(residual: np.ndarray, margin: float = 1.1) -> np.ndarray:
    """Lowest constant thresholds without a false alarm on a collision-free run.

    ``margin`` times the largest |r_i| of the run, per joint (10 % above by
    default, the same head-room as the sensor's alpha).
    """
    return margin * np.abs(residual).max(axis=0)
