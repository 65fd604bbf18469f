"""Numbers derived from the assembled evaluation and its pass/fail checks."""

from __future__ import annotations

__all__ = ["all_detected_no_false_alarm", "reduction_pct"]


def reduction_pct(dt_basic: float | None, dt_adapt: float | None) -> float | None:
    """Reduction of the detection time, in percent of the basic one (Table 1)."""
    if dt_basic is None or dt_adapt is None or dt_basic <= 0:
        return None
    return 100.0 * (dt_basic - dt_adapt) / dt_basic


def all_detected_no_false_alarm(ev: dict) -> list[str]:
    """Problems found (empty when every collision was detected without a false alarm).

    Checked: every contact of every test and the electrode by every sensor
    mode (basic, adaptive, envelope: those the evaluation ran), the largest
    payload error by the adaptive and the envelope sensor, no false alarm of
    the adaptive or the envelope sensor anywhere (soak included), none of the
    basic sensor in the tests.
    """
    problems = []
    for t in ev["tests"]:
        for mode in ("basic", "adaptive", "envelope"):
            if mode not in t:
                continue
            for c in t[mode]["collisions"]:
                if not c["detected"]:
                    problems.append(f"{t['name']}: {mode} missed the contact at "
                                    f"{c['onset_time']:.3f} s")
            if t[mode]["false_alarms"]:
                problems.append(f"{t['name']}: {mode}: {len(t[mode]['false_alarms'])} "
                                f"false alarms")
    if "electrode" in ev:
        for mode in ("basic", "adaptive", "envelope"):
            if mode not in ev["electrode"]:
                continue
            for c in ev["electrode"][mode]["collisions"]:
                if not c["detected"]:
                    problems.append(f"electrode: {mode} missed it")
    if ev.get("payload_left"):
        big = ev["payload_left"][-1]
        for mode in ("adaptive", "envelope"):
            if mode in big and not any(c["detected"] for c in big[mode]["collisions"]):
                problems.append(f"payload +{big['added_kg']:g} kg not flagged by the {mode} "
                                f"sensor")
    soak = ev.get("soak", {})
    for mode in ("adaptive", "envelope"):
        if mode in soak and soak[mode]["false_alarms"]:
            problems.append(f"soak: {len(soak[mode]['false_alarms'])} false alarms of the "
                            f"{mode} sensor")
    return problems
