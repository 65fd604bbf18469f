"""PID gains of the joint regulators, designed with python-control.

Each joint, linearised about the home configuration, is a rotating inertia
J_i (the diagonal of M(q_home), reflected rotor inertia N^2 J_r included)
with viscous friction b_i, driven by the motor torque K_I,i I through the
current loop (a first-order lag of the drive's bandwidth) and one control
period of computation delay plus the half period of the zero-order hold
(a first-order Pade approximation of 1.5 dt):

    G_i(s) = K_I,i / (J_i s^2 + b_i s) * 1 / (tau_c s + 1) * e^{-1.5 dt s}

The regulator I_r = Kp e + Ki int(e) + Kd e' (e = q_d - q, in A) is placed
as a second-order loop of natural frequency w_n = 2 pi ``bandwidth_hz`` and
damping ``damping``: Kp = J w_n^2 / K_I, Kd = 2 zeta J w_n / K_I, and
Ki = ``integral_ratio`` w_n Kp. python-control then gives each joint's
crossover, phase margin, gain margins and closed-loop -3 dB bandwidth.

Two gain margins, because the loop is conditionally stable: L has a double
integrator (the PID's integral and the joint's 1/s), so its phase starts near
-270 deg, rises through -180 deg at a low phase crossover (about 2.7 Hz), peaks
near the gain crossover and falls through -180 deg again at a high one (about
130 Hz, from the current loop and the delay). Raising the gain by the
``gain_margin_db`` (about +20 dB, at the high phase crossover: the classical
gain margin, how far the gain may rise) makes the loop unstable; so does
*lowering* it by the ``gain_reduction_margin_db`` (about -19 dB, at the low
crossover). python-control's ``margin`` returns whichever of the two is nearer
0 dB (``stability_margins``: min abs(log gm)), the reduction margin here: the
-19 dB once reported without explanation.

With the defaults (8 Hz, zeta 0.9, Ki = 0.2 w_n Kp, 300 Hz current loop,
1 ms period) every joint of the NS12-class arm at its home pose gets a
crossover of 14.5-14.6 Hz, a phase margin of 62-65 deg and a closed-loop
bandwidth of 22-23 Hz (printed by ``vcs simulate`` and listed per joint in
``result.json``); the margins do not depend on J, which the gains scale out,
only on the lags. Away from home the inertia of axes 1-3 changes by up to a
factor of about 2, which moves the crossover by up to sqrt(2) either way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from drake_plant.scenario import per_joint

__all__ = ["JointDesign", "design_all", "design_joint", "gain_margins_db", "joint_loop"]


@dataclass
class JointDesign:
    """Gains and the margins they give for one joint (units in the names)."""

    kp_a_rad: float
    ki_a_rad_s: float
    kd_a_s_rad: float
    inertia_kg_m2: float
    crossover_hz: float
    phase_margin_deg: float
    gain_margin_db: float               # upper: gain increase to instability (> 0 dB)
    bandwidth_hz: float
    gain_reduction_margin_db: float = -math.inf   # lower: gain decrease to instability (< 0)


def joint_loop(inertia, viscous, torque_constant, current_bw_hz, dt, kp, ki, kd):
    """Open-loop transfer function L(s) = C(s) G(s) of one joint."""
    import control  # here: python-control takes about two seconds to import

    s = control.tf("s")
    tau_c = 1.0 / (2 * math.pi * current_bw_hz)
    num, den = control.pade(1.5 * dt, 1)
    delay = control.tf(num, den)
    plant = torque_constant / (inertia * s ** 2 + viscous * s) / (tau_c * s + 1) * delay
    pid = kp + ki / s + kd * s
    return pid * plant


def design_joint(inertia, viscous, torque_constant, current_bw_hz, dt,
                 bandwidth_hz=8.0, damping=0.9, integral_ratio=0.2,
                 kp=None, ki=None, kd=None) -> JointDesign:
    """Gains for one joint (explicit gains win) and their margins.

    Parameters
    ----------
    inertia : float
        J, in kg m^2.
    viscous : float
        b, in Nm s/rad.
    torque_constant : float
        K_I, in Nm/A.
    current_bw_hz : float
        Current loop bandwidth, in Hz.
    dt : float
        Control period, in s.
    bandwidth_hz, damping, integral_ratio : float
        Design targets (see module docstring).
    kp, ki, kd : float, optional
        Explicit gains in A/rad, A/(rad s), A s/rad.
    """
    wn = 2 * math.pi * bandwidth_hz
    kp = inertia * wn ** 2 / torque_constant if kp is None else kp
    kd = 2 * damping * inertia * wn / torque_constant if kd is None else kd
    ki = integral_ratio * wn * kp if ki is None else ki
    import control

    L = joint_loop(inertia, viscous, torque_constant, current_bw_hz, dt, kp, ki, kd)
    _gm, pm, _wcg, wcp = control.margin(L)
    upper_db, lower_db = gain_margins_db(L)
    T = control.feedback(L, 1)
    bw = control.bandwidth(T)
    return JointDesign(
        kp_a_rad=float(kp), ki_a_rad_s=float(ki), kd_a_s_rad=float(kd),
        inertia_kg_m2=float(inertia), crossover_hz=float(wcp) / (2 * math.pi),
        phase_margin_deg=float(pm), gain_margin_db=upper_db,
        bandwidth_hz=float(bw) / (2 * math.pi), gain_reduction_margin_db=lower_db)


def gain_margins_db(L) -> tuple[float, float]:
    """The upper and lower gain margins of the loop ``L``, in dB.

    Returns
    -------
    upper_db : float
        The smallest gain increase, over the phase crossovers, that makes the closed
        loop unstable: 20 log10(1 / abs(L(j w_pc))) > 0 (``inf`` if none).
    lower_db : float
        The smallest gain decrease that does, at a phase crossover where abs(L) > 1
        (a conditionally stable loop), < 0 (``-inf`` if none).
    """
    import control

    gms = np.atleast_1d(control.stability_margins(L, returnall=True)[0]).astype(float)
    gms = gms[np.isfinite(gms) & (gms > 0)]
    above, below = gms[gms > 1.0], gms[gms < 1.0]
    upper = float(20 * np.log10(above.min())) if above.size else math.inf
    lower = float(20 * np.log10(below.max())) if below.size else -math.inf
    return upper, lower


def design_all(inertias, viscous, torque_constants, current_bw_hz, dt, controller,
               n: int, where: str) -> list[JointDesign]:
    """Gains for every joint from the ``[controller]`` section.

    The designs are kept in the testbed's cache (``designs/`` in
    :func:`drake_plant.plant.arm_files.cache_root`), keyed by every input, the
    python-control version and this module's source: the same arm and controller give
    the stored designs, equal to the bit, without python-control being imported."""
    def opt(key):
        v = getattr(controller, key)
        return [None] * n if v is None else per_joint(f"{where} {key}", v, n)

    kps, kis, kds = opt("kp_a_rad"), opt("ki_a_rad_s"), opt("kd_a_s_rad")
    args = [[float(inertias[i]), float(viscous[i]), float(torque_constants[i]),
             float(current_bw_hz), float(dt), float(controller.bandwidth_hz),
             float(controller.damping), float(controller.integral_ratio),
             *(None if g is None else float(g) for g in (kps[i], kis[i], kds[i]))]
            for i in range(n)]
    path = _design_cache_file(args)
    cached = _read_designs(path, n)
    if cached is not None:
        return cached
    designs = [design_joint(*a) for a in args]
    _write_designs(path, designs)
    return designs


def _design_cache_file(args: list) -> Path:
    from drake_plant.plant.arm_files import cache_root

    key = json.dumps({"args": [[repr(v) for v in a] for a in args],
                      "control": metadata.version("control"),
                      "source": hashlib.sha256(Path(__file__).read_bytes()).hexdigest()})
    return cache_root() / "designs" / f"{hashlib.sha256(key.encode()).hexdigest()[:24]}.json"


def _read_designs(path: Path, n: int) -> list[JointDesign] | None:
    """The designs stored at ``path``, None if absent or unreadable (then designed anew)."""
    try:
        rows = json.loads(path.read_text())
        designs = [JointDesign(**row) for row in rows]
    except (OSError, ValueError, TypeError):
        return None
    return designs if len(designs) == n else None


def _write_designs(path: Path, designs: list[JointDesign]) -> None:
    """Store ``designs`` (floats as their repr: read back to the bit); a cache that cannot
    be written is skipped."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps([dataclasses.asdict(d) for d in designs]))
        os.replace(tmp, path)
    except OSError:
        pass
