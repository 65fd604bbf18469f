"""A move's ``supervision_scale`` key drives the sensor's supervision scale from the program.

The short box program (scenarios/quick_box.toml: one learning cycle, then the
arm runs into a 10 kg cardboard box on its left-to-right move) with that move
marked as an intended contact (scale 0, a pressing move) raises no flag and
teaches nothing while the move runs; the same program at the default scale 1
flags the hit. The drives' two backends output the same scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drake_plant.plant.drives import ArmDrivesAndController
from drake_plant.scenario import ScenarioError, load_scenario
from drake_plant.simulate import simulate_scenario
from drake_plant.testbed import build_testbed
from vcs_fmu.ccore import find_c_compiler

SCEN = Path(__file__).resolve().parent.parent / "scenarios"
MOVE = "left to right"          # quick_box's move into the box


def _box_program(tmp_path: Path, scale: float | None) -> Path:
    """quick_box.toml with ``supervision_scale`` on its move into the box (None: no key)."""
    text = (SCEN / "quick_box.toml").read_text().replace(
        'extends = "test_arm.toml"', f'extends = "{SCEN / "test_arm.toml"}"')
    if scale is not None:
        text = text.replace(f'name = "{MOVE}"', f'name = "{MOVE}"\nsupervision_scale = {scale}')
    path = tmp_path / f"box_scale_{scale}.toml"
    path.write_text(text)
    return path


def _run(path: Path):
    result, run, tb = simulate_scenario(path, plots=False, write_trace=False)
    return result, run, tb


@pytest.fixture(scope="module")
def muted(tmp_path_factory):
    return _run(_box_program(tmp_path_factory.mktemp("muted"), 0.0))


@pytest.fixture(scope="module")
def normal(tmp_path_factory):
    return _run(_box_program(tmp_path_factory.mktemp("normal"), None))


def _move_samples(run, tb, cycle: int) -> np.ndarray:
    """Mask of the logged samples of cycle ``cycle`` (from 1) in which MOVE and its
    dwell run."""
    ref = tb.reference
    period = ref.n_samples
    k = np.round(run.signals["time"] / ref.dt).astype(int)
    mask = np.zeros(k.shape, bool)
    for seg in ref.segments:
        if seg.name in (MOVE, f"{MOVE} dwell"):
            lo = (cycle - 1) * period + seg.start
            mask |= (k >= lo) & (k < lo + seg.end - seg.start)
    return mask


def test_intended_contact_at_scale_zero_is_not_flagged_and_teaches_nothing(muted):
    result, run, tb = muted
    sig = run.signals
    hit = [c for c in run.collisions if c["obstacle"] == "cardboard_box"]
    assert hit and hit[0]["peak_contact_force"] > 100.0      # the arm did press on the box
    assert not hit[0]["detected"]
    assert not np.any(sig["collision_any"] > 0.5)
    assert result["adaptation"]["set_time"] is not None
    during = _move_samples(run, tb, cycle=2)
    assert during.sum() > 1000
    assert result["adaptation"]["set_time"] < sig["time"][during][0]
    # the residue of the pressing move is far above any threshold (up to 9 A) ...
    assert np.max(np.abs(sig["residue"][during])) > 2.0
    # ... and nothing is learned from it: Coll_Ident (S_Ident - m_err, eq. 12) holds,
    # and Coll_bias only goes on with the eq. (14) law already under way (no new
    # estimate k, eq. 16: it does not rise)
    c_ident = sig["threshold_ident"][during] - sig["model_error"][during]
    assert np.all(np.abs(c_ident - c_ident[0]) < 1e-12)
    cb = sig["coll_bias"][during]
    assert np.all(np.diff(cb, axis=0) <= 0.0)
    assert np.all(cb[-1] > 0.99 * cb[0])


def test_the_same_contact_at_scale_one_is_flagged(normal):
    _result, run, _tb = normal
    hit = [c for c in run.collisions if c["obstacle"] == "cardboard_box"]
    assert hit and hit[0]["detected"]
    assert hit[0]["detection_delay"] < 0.05


def test_a_negative_scale_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="supervision_scale: must be >= 0"):
        load_scenario(_box_program(tmp_path, -1.0))


@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
def test_both_drive_backends_output_the_scale_of_the_reference_sample(tmp_path):
    sc = load_scenario(_box_program(tmp_path, 0.25))
    sc.obstacles = []
    sc.run.cycles = 1.0
    tb = build_testbed(sc, drives_backend="numpy")
    ref = tb.reference
    table = ref.supervision_scale()
    assert set(np.unique(table)) == {0.25, 1.0}
    first = next(s.start for s in ref.segments if s.name == MOVE)
    steps = first + 300
    outputs = {}
    for backend in ("numpy", "c"):
        ds = tb.drives_system
        system = ArmDrivesAndController(ref, tb.i_dm_table, tb.model, ds.drives, ds.settings,
                                        tb.designs, sc.reaction.model_copy(), 0.0,
                                        steps, backend=backend)
        context = system.CreateDefaultContext()
        system.set_initial_state(context, ref.q[0])
        update = system._update_c if backend == "c" else system._update
        values = system.AllocateDiscreteVariables()
        port = system.GetOutputPort("supervision_scale")
        seen = []
        for k in range(steps):
            system.GetInputPort("arm_state").FixValue(context, np.hstack([ref.q[k], ref.qd[k]]))
            system.GetInputPort("collision_any").FixValue(context, [0.0])
            update(context, values)
            for g in range(values.num_groups()):
                context.SetDiscreteState(g, values.get_vector(g).get_value())
            seen.append(port.Eval(context)[0])
        outputs[backend] = np.array(seen)
    assert np.array_equal(outputs["numpy"], outputs["c"])
    # step k outputs the scale of reference sample k, with the model current of that sample
    assert np.array_equal(outputs["c"], table[:steps])
