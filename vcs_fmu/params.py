"""Parameters of the virtual collision sensor, in one validated dataclass.

Every number the paper gives is used as published (T_s = 0.2 s, delta = 0.5,
alpha slightly above 1, a 10-20 Hz low-pass filter, three learning cycles;
alpha = 1 is the basic sensor of Remark 4).
Every number it does not give (derivative limits, noise statistics, buffer
length, filter order) is a named field here, with its default and the reason
for it in the docstring of :class:`SensorParams`.

Per-joint fields accept a scalar (the same value on every joint) or a
sequence of length ``n_joints``; they are stored as tuples of floats.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "BASIC_SENSOR",
    "PAPER_SENSOR",
    "PER_JOINT_FIELDS",
    "PRESETS",
    "SensorParams",
]

#: What makes the sensor the paper's, exactly as published, wherever "paper" is named
#: (:meth:`SensorParams.paper`, ``preset = "paper"`` in a parameter file or a scenario's
#: ``[sensor]`` table, the evaluation, campaigns): none of the additions beyond the
#: paper. No cycle envelope, no start-up hold, every flagged episode teaches the
#: bias block (eq. 13, ``recurrence_cycles`` 1), no steady rebase of eq. (7), the
#: unsafe states tested with the held model error alone (``unsafe_model_ratio`` 0).
#: The readings of ``docs/design/paper-readings.md`` that the text needs (the unsafe
#: states tested with the model error from before the episode, the FSM's hysteresis,
#: learning ending on a reliable estimate) stay.
PAPER_SENSOR = {"cycle_envelope": False, "startup_hold_s": 0.0, "recurrence_cycles": 1,
                "steady_rebase_s": 0.0, "unsafe_model_ratio": 0.0}

#: What makes the sensor the paper's *basic* one wherever "basic" is named
#: (:meth:`SensorParams.basic`, ``preset = "basic"``, the evaluation, campaigns,
#: ``result.json``): the paper's sensor with alpha = 1, and no adaptation request
#: (Remark 4: the basic version of [15] is S = m_err + Coll_bias0, without alpha).
BASIC_SENSOR = {**PAPER_SENSOR, "alpha": 1.0}

#: The named presets a parameter file or a scenario's ``[sensor]`` table selects with
#: ``preset = "NAME"`` (its other keys apply on top).
PRESETS = {"paper": PAPER_SENSOR, "basic": BASIC_SENSOR}

#: Fields that hold one value per joint.
PER_JOINT_FIELDS = (
    "steady_rate_limit",
    "steady_accel_limit",
    "noise_floor",
    "coll_bias0",
    "coll_bias_min",
    "envelope_match_tol",
)


@dataclasses.dataclass(frozen=True)
class SensorParams:
    """Every parameter of the virtual collision sensor.

    Parameters
    ----------
    n_joints : int
        Number of joints n (default 6, an industrial arm).
    dt : float
        Sample period in s (default 0.001: the 1 kHz current loop of an
        industrial controller).
    filter_cutoff_hz : float
        Cut-off of the low-pass filter applied to both currents, in Hz
        (default 15: the middle of the 10-20 Hz band of Section 3.2). Must be
        below the Nyquist frequency 1 / (2 dt).
    filter_order : int
        Order of the Butterworth low-pass (default 2: -40 dB/decade removes
        the current-sensor noise while its group delay at 15 Hz, about 15 ms,
        stays well inside the tens of ms detection budget). 1 to 8.
    steady_rate_limit : float or sequence
        |dI_DM/dt| below which I_DM counts as constant, in A/s (default 1.0:
        a 12 kg class arm moving at constant speed changes its gravity current
        by well under 1 A/s, while an acceleration ramp changes it by tens of
        A/s). Steady state needs this and `steady_accel_limit` (Section 3.2).
    steady_accel_limit : float or sequence
        |d2I_DM/dt2| below which I_DM counts as constant, in A/s^2 (default
        50: the second derivative of a filtered constant-speed current stays
        far below this, the start of a jerk-limited ramp exceeds it).
    noise_tau_s : float
        Time constant of the on-line mean and variance of the derivative error
        e = dI/dt - dI_DM/dt that give the noise limits Th_max / Th_min
        (Section 3.2.1), in s (default 0.5: long enough to average many noise
        samples at 1 kHz, short enough to follow a change of the motion).
        The statistics learn in the steady and moving states only, never on a
        sample whose residue is over the collision threshold, and each sample
        enters them clipped to the noise limits: a contact's derivative
        widens the limits by at most about 0.8 % per sample (dt /
        `noise_tau_s` of 8 variances), so a contact that stays under the
        collision threshold does widen them while it lasts, about 2.2 times
        per 100 ms with the defaults, and they narrow back with
        `noise_tau_s` once it is gone.
    noise_k : float
        Th_max / Th_min = mean(e) +/- noise_k * std(e) (default 3: 99.7 % of
        Gaussian noise inside the limits).
    impulse_k : float
        The "much higher bound" of the impulse state, in the same standard
        deviations (default 12: four times the noise limits).
    noise_floor : float or sequence
        Lower bound of std(e), in A/s (default 0.05: a true floor, well under
        the noise it guards: 20 mA rms of sensor noise gives about 0.33 A/s
        of derivative noise after the 15 Hz filter, 5 mA about 0.08 A/s, so
        the limits follow the learned noise; the floor only keeps them from
        collapsing on noise-free data).
    steady_entry_ratio : float
        Hysteresis of the steady state, in (0, 1] (default 0.5): the steady
        state is left (for the moving state, Section 3.2) when |dI_DM/dt| >
        `steady_rate_limit` or |d2I_DM/dt2| > `steady_accel_limit`, and
        entered only when both are within `steady_entry_ratio` times their
        limits. A slow motion whose gravity current changes at about the limit
        would otherwise flip the state, restart eq. (7) and reset err_us every
        sample; 0.5 asks the derivative to halve before the steady state
        starts again, so it starts once the deceleration has died out rather
        than on its tail (1: no hysteresis).
    unsafe_min_dwell_s : float
        Minimum time in the unsafe states (reversing, reversing_dm, impulse)
        before the FSM may go back to the moving state, in s (default 0.02:
        about the rise time of the 15 Hz filter, so one trend change of the
        filtered currents is one unsafe episode; the dwell only prolongs
        testing, it never delays it). 0 disables it. The steady state is
        entered at once whenever I_DM is steady.
    unsafe_model_ratio : float
        Relative error of the internal model the unsafe states allow for:
        during an unsafe episode the model error the test uses, held from
        the samples before the episode, grows by this fraction of the
        change of the filtered I_DM since the episode began (default 0.05).
        An error of the model's inertia or masses scales the current it
        predicts (Section 3.1), so the residue of an ordinary move grows
        with I_DM's excursion: a move faster than any the estimator has seen
        (a first cycle from home, a higher speed override) would otherwise
        be tested against the model error of a slower one and flagged.
        0.05 is the current error of an identified industrial model (a few
        percent in masses, more in inertias, errors of mixed signs) and
        costs a collision that holds the joint back while I_DM changes at
        half its rate 5 % of alpha's margin; a collision raises the residue
        without I_DM and is still flagged. 0: the held model error alone.
    ts_steady_s : float
        Sampling time T_s of the steady-state model error, eq. (8), in s
        (default 0.2, the paper's value).
    delta : float
        Weight delta of eq. (9), in [0, 1] (default 0.5, the paper's value).
    us_buffer_len : int
        Number of unsteady samples kept for eqs. (10) and (11) (default 200:
        0.2 s at 1 kHz, the same span as T_s).
    alpha : float
        Factor of eq. (17), S_coll = alpha * S, at least 1 (default 1.1:
        "slightly greater than one"; it is also the margin by which a slowly
        growing residue can exceed the learned sensitivity before the
        adaptation of eq. (14) has followed it). alpha = 1 is the basic
        sensor of [15] (Remark 4), run without an adaptation request: with an
        adaptation, S_coll and S_Ident would coincide (Section 5), so a
        request with alpha = 1 is ignored (the C core logs a warning).
    coll_bias0 : float or sequence
        Coll_bias0, the sensitivity used until adaptation is requested
        (Remark 3), in A, must be positive (default 1.0 A: with the drives of
        our 12 kg class testbed, about 5 % of the rated current, a heuristic
        constant as in [15]).
    coll_bias_min : float or sequence
        Smallest sensitivity the Set service may apply, in A (default 0.05:
        a joint that never produced a virtual collision during learning would
        otherwise get Coll_bias = 0 and flag every noise peak).
    noise_bias_k : float
        Noise floor of the applied sensitivity, in standard deviations of the
        residue's noise (default 8): the Set service and every new estimate
        apply at least ``noise_bias_k * sigma_R`` besides `coll_bias_min`,
        with sigma_R the residue noise the sensor measures on-line (the
        steady-state spread of dR/dt, scaled by the low-pass filter's own
        ratio of output to derivative noise). In the steady state m_err is
        held for T_s from a value taken at the entry sample (eqs. 7, 8), so
        Coll_bias must cover the noise moving the residue from one sample to
        a later one: up to 4 sigma each way, 8 peak to peak. 0 disables it.
    tau_a_s : float
        Time constant tau_a of the adaptation law, eq. (14), in s (default
        300: a rise time of about 11 minutes, "some minutes or tens of
        minutes" of Section 4).
    learning_time_s : float
        Minimum learning time, in s (default 10). Used when
        `learning_cycles` is 0.
    learning_cycles : int
        When positive, the learning time is `learning_cycles` *
        `cycle_period_s` (the paper uses 3 cycles). Default 0: use
        `learning_time_s`.
    cycle_period_s : float
        Period of the cyclic program, in s; required when `learning_cycles`
        is positive (default 0: unknown).
    learning_growth_tol : float
        Reliability of the learned estimate (Section 4: LEARNING lasts "until
        the imposed learning time has passed and a reliable Coll_Ident vector
        has been determined"), as a fraction (default 0.05): an update of
        Coll_Ident that raises the value Set would apply, max(Coll_Ident,
        `coll_bias_min`), by more than this fraction of its value at the
        joint's previous growth (at first `coll_bias_min`) counts as growth;
        the Set service waits, after the learning time, until no joint has
        grown for `learning_stable_s`. Learning on a program whose extremes have not
        all been seen keeps Coll_bias0, the safe side.
    learning_stable_s : float
        The window of that test, in s (default 0: one cycle,
        `cycle_period_s`, when known, else the learning duration; with no cycle
        period that is `learning_time_s`, which is a whole cycle only when the
        learning time covers one: every point of the cycle has been seen once
        more without teaching anything new).
    learning_max_s : float
        Upper bound of the learning phase, in s (default 0: three times the
        learning time, `learning_duration_s`). The Set service waits for a
        reliable estimate (`learning_stable_s` without growth); an estimate
        that still grows after three learning times grows from something the
        program does every cycle (a drift, a contact repeated on purpose)
        rather than from extremes not yet seen, so waiting longer teaches
        nothing new: Set applies what was learned, and its record says the
        bound ended learning. A value below the learning time counts as the
        learning time.
    recurrence_cycles : int
        After the Set service, the samples of a flagged episode (from a
        collision flag until abs(R) has been back under S_Ident for
        `ts_steady_s`, the step at which m_err and S_Ident move, eq. 8) do
        not teach Coll_Ident (eq. 13): once Set, a flag may be a real
        collision, and learning from it would numb the sensor. An episode
        that starts at the same point of the program as the previous one of
        the joint (its filtered I_DM within `recurrence_match`, the joint's
        I_DM having left that point in between: a later pass, not the
        release of the same contact) for this many consecutive episodes is
        a model change, not a collision: it teaches, and its
        estimate applies at once (as the Set service applies the learned
        one) instead of through the slow law of eq. (14) (default 3: the
        paper learns in three cycles; a real collision repeated at the same
        point of three consecutive cycles is rare, and stopping the robot
        twice is what makes an operator look). At least 1 (1: every episode
        teaches, the paper's reading).
    recurrence_match : float
        How close, as a fraction of `coll_bias0` of the joint, the filtered
        I_DM at the start of an episode must be to that at the start of the
        joint's previous episode for it to count as the same point of the
        program (default 0.1: 0.1 A with the default 1 A; I_DM repeats to
        rounding from cycle to cycle, while the first flagged sample jitters
        by a few samples with the noise, about 5 ms at 20 A/s of I_DM).
        Positive.
    startup_hold_s : float
        Start-up hold, in s (default 0.3): for this long after the first
        sample the sensor only watches. Its filters, motion FSM and
        derivatives run, but nothing is tested and nothing learned (the
        model error estimators, the noise statistics, Coll_Ident, the
        envelope), as with `supervision_scale` 0. The first samples of a
        cell that starts are those of drives that have not settled (a zero
        actuation before the first torque command, an arm settling on its
        brakes or gearboxes: residues of amperes for tens of ms) and would
        lock the model error, or teach the sensitivity, for the whole first
        dwell. 0.3 s covers a current loop, the 15 Hz filter and a settling
        arm several times over, and no cell moves in its first 0.3 s.
        0 disables it.
    steady_rebase_s : float
        In the steady state, a residue flagged on every sample for this long,
        in s (default 1.0), restarts eq. (7) from the current sample, as on
        entering the steady state. Eq. (7) averages the running maximum of
        abs(R) over the whole steady interval: on a joint the program never
        moves (a wrist held still, an axis of a 7-axis arm parked) that
        interval is the whole run, and a step in the residue that stays (a
        dress pack or a tool changed, which the internal model does not know)
        would be flagged for as long as the average takes to follow it: for
        minutes. A collision is stopped by the reaction within tens of ms; a
        residue flagged without a break for a second on a still joint is a
        changed model, or a contact the robot is already stopped in, so the
        estimate takes it from there. 0 disables it (the paper's eq. 7 alone).
    stat_start_samples : int
        Samples over which the noise statistics of the motion FSM start as a
        plain mean and variance before the exponential weight of
        `noise_tau_s` takes over (default 50: about +/- 20 % on a standard
        deviation; from a zero variance the limits would sit at the floor,
        and flag impulses on noise, for hundreds of samples). At least 1.
    cycle_envelope : bool
        Beyond the paper: the cycle envelope, a second collision test that
        runs in every state, moving included (default True: the paper's test
        is off in the moving state, eq. 3, where a joint of a cell spends
        most of its cycle; :meth:`paper` switches it off with the other
        additions). From an adaptation request on it learns the band of the
        residue at each point of the program (located by the model current,
        not by a period) and arms at the first full repetition after the
        learning time; it flags `envelope_collision` when the residue leaves
        the band; `collision` is the OR of both tests. When the program
        changes it stands down and re-learns on its own. See "Beyond the
        paper: cycle envelope" in `vcs_fmu.sensor`.
    envelope_bin_s : float
        Width of one envelope bin along a move, in s (default 0.01: ten
        samples at 1 kHz, shorter than the fastest residue change the 10-20
        Hz filter passes, about 20 ms; each test also uses the neighbouring
        bins, so one bin of timing jitter costs no false alarm). At least dt.
    envelope_bins : int
        Bins the envelope can record during learning, all learned cycles
        together (default 8192: 82 s of motion with 10 ms bins, 3 cycles of
        27 s of motion; dwells and waits use no bins beyond
        `envelope_quiet_s`). The C core allocates them at instantiation: 32
        bytes per bin and joint plus 8 bytes per bin (1.6 MB for 6 joints).
        A recording that fills before the learning time ends stops there
        and is folded at its end, which is enough when it holds every segment
        of the cycle twice; a recording that fills with no repetition starts
        again. 1 to 1e6.
    envelope_quiet_s : float
        Time the model current must stay steady on every joint (as row 1 of
        the motion FSM) before the envelope stops opening bins: the rest of
        the dwell, however long the robot waits, shares the last bin, in s
        (default 0.05: the residue has settled by then, the current loop lag
        being a few ms, and a wait costs no memory). At least dt.
    envelope_match_tol : float or sequence
        How far the filtered I_DM may be from the learned one at the same
        point of the program, in A (default 0.05: I_DM comes from the
        reference trajectory and repeats to rounding from cycle to cycle, so
        any real change of the program moves it far more; 5 % of the default
        `coll_bias0`). Further away, the envelope stands down. Positive.
    envelope_margin : float
        Margin beyond the learned band, as a fraction of `coll_bias0` of the
        joint (default 0.2: 0.2 A with the default 1 A, scaled with the
        sensitivity the user sets for the robot). What it must cover is the
        band's lag behind a drift: the band closes bin_s / tau of its gap to
        R at every visit (`envelope_tau_s`), so it trails a drift of d per
        visit by d * tau / bin_s (about 20 d by default), and the margin
        0.2 x coll_bias0 tolerates a drift of 0.01 x coll_bias0 per visit of
        each point of the program; the noise of R beyond the learned band
        (about 10 mA rms filtered, for 50 mA rms sensor noise) is a small part
        of it. Measured: the hour soak of the evaluation (friction falling
        30 %, worst drift 4.7 mA per cycle) needs 0.08; it passes with its
        drift made 2.5 times larger. Positive.
    envelope_tau_s : float
        Time constant of the slow adaptation of the band (like eq. 14), in s
        of bin time: at the end of each visit of a bin, the bin's band moves
        towards the range R took over the visit by envelope_bin_s / tau of
        the gap (default 0.2: 5 % per visit, so the band follows a friction
        warm-up of 20 % over 20 minutes a few hundredths of an A behind, while
        a collision grows through the margin in milliseconds). Once per
        visit, whatever its length: a bin visited for one sample (the end of
        a segment) follows a drift as closely as one visited for ten, and a
        long wait (the frozen bin of a dwell is one visit) does not speed it
        up. A visit in which a sample was flagged as a collision (either
        test, any joint) never moves it. At least dt (a step above 1 is 1).
    blind_check_s : float
        Beyond the paper: the ``cannot_see`` output says, per joint, that the
        sensor cannot see there. It judges the filtered currents of the
        learning phase (from an adaptation request to the Set service, at
        supervision scale 1: the samples the paper asks to be collision-free)
        once there are `blind_check_s` of them, in s (default 1.0: the rms of a
        second of a program is its scale to a few percent, long before a
        learning phase of cycles ends), and holds the verdict after Set. A
        joint flagged in more of those samples than not cannot see either. A
        sensor never asked to adapt is not judged. At least dt.
    blind_scale_limit : float
        ``cannot_see`` is raised when the measured and the model current of a
        joint are of another scale: the rms of one above `blind_scale_limit`
        times that of the other (or `blind_floor_a`, the larger), default 3.0:
        a model that errs by tens of percent is a factor of 1.1-1.5; the
        current in N m instead of A, or a gear ratio on one side only, is a
        factor of 10-100. Above 1.
    blind_floor_a : float
        Currents whose rms is below it are taken as noise when the scales are
        compared, in A (default 0.1: five times the 20 mA rms of a drive's
        current sensor; a joint the program holds still is not judged). Positive.
    blind_sensitivity_limit : float
        ``cannot_see`` is also raised, once an adaptation set the learned
        sensitivity, when Coll_bias of a joint exceeds `blind_sensitivity_limit`
        times the rms of its currents (the larger of the measured and model
        current, at least `blind_floor_a`): a collision would have to change
        the current by ten times its usual size to be seen (default 10.0).
        Positive.

    Examples
    --------
    >>> from vcs_fmu import SensorParams
    >>> p = SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=8.0)
    >>> p.learning_duration_s
    24.0
    >>> p.basic().alpha                  # the paper's basic sensor (Remark 4)
    1.0
    >>> SensorParams(n_joints=2, filter_cutoff_hz=900.0)
    Traceback (most recent call last):
    ValueError: filter_cutoff_hz: ...
    """

    n_joints: int = 6
    dt: float = 0.001
    filter_cutoff_hz: float = 15.0
    filter_order: int = 2
    steady_rate_limit: Any = 1.0
    steady_accel_limit: Any = 50.0
    noise_tau_s: float = 0.5
    noise_k: float = 3.0
    impulse_k: float = 12.0
    noise_floor: Any = 0.05
    steady_entry_ratio: float = 0.5
    unsafe_min_dwell_s: float = 0.02
    unsafe_model_ratio: float = 0.05
    ts_steady_s: float = 0.2
    delta: float = 0.5
    us_buffer_len: int = 200
    alpha: float = 1.1
    coll_bias0: Any = 1.0
    coll_bias_min: Any = 0.05
    noise_bias_k: float = 8.0
    tau_a_s: float = 300.0
    learning_time_s: float = 10.0
    learning_cycles: int = 0
    cycle_period_s: float = 0.0
    learning_growth_tol: float = 0.05
    learning_stable_s: float = 0.0
    learning_max_s: float = 0.0
    recurrence_cycles: int = 3
    recurrence_match: float = 0.1
    startup_hold_s: float = 0.3
    steady_rebase_s: float = 1.0
    stat_start_samples: int = 50
    cycle_envelope: bool = True
    envelope_bin_s: float = 0.01
    envelope_bins: int = 8192
    envelope_quiet_s: float = 0.05
    envelope_match_tol: Any = 0.05
    envelope_margin: float = 0.2
    envelope_tau_s: float = 0.2
    blind_check_s: float = 1.0
    blind_scale_limit: float = 3.0
    blind_floor_a: float = 0.1
    blind_sensitivity_limit: float = 10.0

    def __post_init__(self) -> None:
        n = self.n_joints
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
            raise ValueError(f"n_joints: must be a positive integer, got {_shown(n)}")
        n = int(n)
        object.__setattr__(self, "n_joints", n)
        for name in PER_JOINT_FIELDS:
            object.__setattr__(self, name, _per_joint(name, getattr(self, name), n))
        for f in dataclasses.fields(self):
            if f.name in PER_JOINT_FIELDS or f.name == "n_joints":
                continue
            value = getattr(self, f.name)
            if f.type == "bool":
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"{f.name}: must be true or false, got {value!r}")
                object.__setattr__(self, f.name, bool(value))
            elif f.type == "int":
                if isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"{f.name}: must be an integer, got {_shown(value)}")
                if not isinstance(value, numbers.Integral):
                    if isinstance(value, numbers.Real) and float(value).is_integer():
                        value = int(value)
                    else:
                        raise ValueError(f"{f.name}: must be an integer, got {_shown(value)}")
                object.__setattr__(self, f.name, int(value))
            else:
                value = _finite(f.name, value)
                object.__setattr__(self, f.name, value)
        self._validate()

    def _validate(self) -> None:
        def need(cond: bool, name: str, what: str) -> None:
            if not cond:
                raise ValueError(f"{name}: {what}, got {_shown(getattr(self, name))}")

        need(self.dt > 0, "dt", "must be positive (s)")
        nyquist = 0.5 / self.dt
        need(0 < self.filter_cutoff_hz < nyquist, "filter_cutoff_hz",
             f"must be in (0, {nyquist:g}) Hz, below the Nyquist frequency")
        need(1 <= self.filter_order <= 8, "filter_order", "must be 1 to 8")
        for name in ("steady_rate_limit", "steady_accel_limit", "noise_floor", "coll_bias0"):
            need(all(v > 0 for v in getattr(self, name)), name, "must be positive on every joint")
        need(all(v >= 0 for v in self.coll_bias_min), "coll_bias_min", "must be >= 0")
        need(self.noise_tau_s >= self.dt, "noise_tau_s", "must be at least dt")
        need(self.noise_k > 0, "noise_k", "must be positive")
        need(self.impulse_k > self.noise_k, "impulse_k", "must be above noise_k")
        need(self.ts_steady_s >= self.dt, "ts_steady_s", "must be at least dt")
        need(0.0 <= self.delta <= 1.0, "delta", "must be in [0, 1]")
        need(1 <= self.us_buffer_len <= 1_000_000, "us_buffer_len", "must be 1 to 1e6 samples")
        need(self.alpha >= 1.0, "alpha", "must be at least 1 (eq. 17; 1: the basic sensor)")
        need(self.tau_a_s > 0, "tau_a_s", "must be positive (s)")
        need(self.learning_time_s >= 0, "learning_time_s", "must be >= 0 (s)")
        need(self.learning_cycles >= 0, "learning_cycles", "must be >= 0")
        need(self.cycle_period_s >= 0, "cycle_period_s", "must be >= 0 (s)")
        if self.learning_cycles > 0:
            need(self.cycle_period_s > 0, "cycle_period_s",
                 "must be positive when learning_cycles is set")
        need(0 < self.steady_entry_ratio <= 1.0, "steady_entry_ratio", "must be in (0, 1]")
        need(self.unsafe_min_dwell_s >= 0, "unsafe_min_dwell_s", "must be >= 0 (s)")
        need(0 <= self.unsafe_model_ratio <= 10, "unsafe_model_ratio", "must be 0 to 10")
        need(self.learning_growth_tol >= 0, "learning_growth_tol", "must be >= 0")
        need(self.noise_bias_k >= 0, "noise_bias_k", "must be >= 0")
        need(self.learning_stable_s >= 0, "learning_stable_s", "must be >= 0 (s)")
        need(self.learning_max_s >= 0, "learning_max_s", "must be >= 0 (s)")
        need(1 <= self.recurrence_cycles <= 1_000_000, "recurrence_cycles", "must be 1 to 1e6")
        need(self.recurrence_match > 0, "recurrence_match", "must be positive")
        need(self.startup_hold_s >= 0, "startup_hold_s", "must be >= 0 (s)")
        need(self.steady_rebase_s >= 0, "steady_rebase_s", "must be >= 0 (s; 0: off)")
        need(1 <= self.stat_start_samples <= 1_000_000, "stat_start_samples",
             "must be 1 to 1e6 samples")
        # the cycle envelope (checked also when off: a file that switches it on stays valid)
        need(self.envelope_bin_s >= self.dt, "envelope_bin_s",
             "must be at least dt (a bin holds one sample or more)")
        need(1 <= self.envelope_bins <= 1_000_000, "envelope_bins",
             "must be 1 to 1e6 bins (memory: 32 bytes per bin and joint)")
        need(self.envelope_quiet_s >= self.dt, "envelope_quiet_s",
             "must be at least dt (a move starts after one steady sample or more)")
        need(all(v > 0 for v in self.envelope_match_tol), "envelope_match_tol",
             "must be positive on every joint (I_DM repeats only to rounding)")
        need(self.envelope_margin > 0, "envelope_margin",
             "must be positive (the learned band alone flags every new noise peak)")
        need(self.envelope_tau_s >= self.dt, "envelope_tau_s",
             "must be at least dt (s; the step of a visit, bin_s / tau, is capped at 1)")
        need(self.blind_check_s >= self.dt, "blind_check_s", "must be at least dt (s)")
        need(self.blind_scale_limit > 1, "blind_scale_limit",
             "must be above 1 (currents of one scale have a ratio of 1)")
        need(self.blind_floor_a > 0, "blind_floor_a", "must be positive (A)")
        need(self.blind_sensitivity_limit > 0, "blind_sensitivity_limit", "must be positive")

    # -- derived quantities -------------------------------------------------
    @property
    def blind_check_samples(self) -> int:
        """`blind_check_s` in samples, at least 1."""
        return max(1, int(round(self.blind_check_s / self.dt)))

    @property
    def learning_duration_s(self) -> float:
        """Learning time in s: cycles times period, or `learning_time_s`."""
        if self.learning_cycles > 0:
            return self.learning_cycles * self.cycle_period_s
        return self.learning_time_s

    @property
    def learning_samples(self) -> int:
        """Learning time in samples (rounded to the nearest sample)."""
        return int(round(self.learning_duration_s / self.dt))

    @property
    def learning_stable_samples(self) -> int:
        """Window of the reliability test of the Set service, in samples (>= 1)."""
        w = self.learning_stable_s
        if w <= 0:
            w = self.cycle_period_s if self.cycle_period_s > 0 else self.learning_time_s
        return max(1, int(round(w / self.dt)))

    @property
    def learning_max_samples(self) -> int:
        """Upper bound of the learning phase in samples: `learning_max_s` (0: three
        learning durations), never below `learning_samples`."""
        w = self.learning_max_s
        if w <= 0:
            w = 3.0 * self.learning_duration_s
        return max(self.learning_samples, int(round(w / self.dt)))

    @property
    def startup_hold_samples(self) -> int:
        """`startup_hold_s` in samples (0: no hold)."""
        return int(round(self.startup_hold_s / self.dt))

    @property
    def unsafe_min_dwell_samples(self) -> int:
        """`unsafe_min_dwell_s` in samples (0: no dwell)."""
        return int(round(self.unsafe_min_dwell_s / self.dt))

    @property
    def envelope_bin_samples(self) -> int:
        """`envelope_bin_s` in samples (rounded), at least 1."""
        return max(1, int(round(self.envelope_bin_s / self.dt)))

    @property
    def envelope_quiet_samples(self) -> int:
        """`envelope_quiet_s` in samples (rounded), at least 1."""
        return max(1, int(round(self.envelope_quiet_s / self.dt)))

    @property
    def steady_rebase_samples(self) -> int:
        """`steady_rebase_s` in samples, at least 1 (0: no rebase)."""
        if self.steady_rebase_s <= 0:
            return 0
        return max(1, int(round(self.steady_rebase_s / self.dt)))

    @property
    def ts_steady_samples(self) -> int:
        """T_s of eq. (8) in samples, at least 1."""
        return max(1, int(round(self.ts_steady_s / self.dt)))

    # -- I/O -----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain dict (per-joint fields as lists), suitable for TOML or JSON."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], **overrides: Any) -> SensorParams:
        """Build from a dict; unknown keys raise ``ValueError`` naming them.

        A key ``preset`` names one of :data:`PRESETS` (``"paper"``, ``"basic"``): its
        field changes apply first, the dict's other keys on top of them.
        """
        data = {**data, **overrides}
        if "preset" in data:
            name = data.pop("preset")
            if not isinstance(name, str) or name not in PRESETS:
                raise ValueError(f"preset: unknown sensor preset {name!r} "
                                 f"(known: {', '.join(PRESETS)})")
            data = {**PRESETS[name], **data}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown sensor parameter "
                             f"(known: preset, {', '.join(sorted(known))})")
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> SensorParams:
        """Read a TOML file: keys at top level or in a ``[sensor]`` table.

        Every error message starts with the file's name.
        """
        data = cls.read_toml_dict(path)
        try:
            return cls.from_dict(data, **overrides)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @staticmethod
    def read_toml_dict(path: str | Path) -> dict[str, Any]:
        """The parameter table of a TOML file (top level or ``[sensor]``), unvalidated."""
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"{path}: is a directory, expected a parameter file (TOML)")
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"{path}: parameter file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: cannot read it ({getattr(exc, 'strerror', exc)})") \
                from None
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None
        if "sensor" in data and isinstance(data["sensor"], dict):
            data = data["sensor"]
        return data

    def to_toml(self, path: str | Path) -> None:
        """Write every field to a TOML file readable by :meth:`from_toml`."""
        import tomli_w

        Path(path).write_text(tomli_w.dumps({"sensor": self.to_dict()}))

    def paper(self) -> SensorParams:
        """These parameters as the paper's sensor exactly as published:
        :data:`PAPER_SENSOR` (none of the additions beyond the paper)."""
        return self.replace(**PAPER_SENSOR)

    def basic(self) -> SensorParams:
        """These parameters as the basic sensor of [15] (Remark 4): :data:`BASIC_SENSOR`,
        the paper's sensor with alpha = 1.

        Run it without an adaptation request (Remark 3: Coll_bias0 throughout),
        so S = m_err + Coll_bias0 is the threshold of the collision test.
        """
        return self.replace(**BASIC_SENSOR)

    def replace(self, **changes: Any) -> SensorParams:
        """Copy with some fields changed (validated again).

        When ``n_joints`` changes, per-joint fields that hold the same value
        on every joint carry over as that value; others must be given anew.
        """
        if "n_joints" in changes and changes["n_joints"] != self.n_joints:
            for name in PER_JOINT_FIELDS:
                values = getattr(self, name)
                if name not in changes and len(set(values)) == 1:
                    changes[name] = values[0]
        return dataclasses.replace(self, **changes)


def _shown(value: Any) -> str:
    """``repr`` for a message, numpy scalars and arrays as plain numbers (``1.198``, not
    ``np.float64(1.198)``)."""
    if isinstance(value, np.generic):
        value = value.item()
    elif isinstance(value, np.ndarray):
        value = value.tolist()
    return repr(value)


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name}: must be a number, got {_shown(value)}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {_shown(value)}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {_shown(value)}")
    return v


def _per_joint(name: str, value: Any, n: int) -> tuple[float, ...]:
    if getattr(value, "ndim", None) == 0:      # a 0-d numpy array is a scalar
        value = value.item()
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name}: must be a number or a sequence of {n} numbers, "
                         f"got {_shown(value)}")
    if isinstance(value, Sequence) or hasattr(value, "__len__"):
        values = list(value)
        if len(values) != n:
            raise ValueError(f"{name}: needs {n} values (one per joint), got {len(values)}")
        return tuple(_finite(f"{name}[{i + 1}]", v) for i, v in enumerate(values))
    v = _finite(name, value)
    return (v,) * n
