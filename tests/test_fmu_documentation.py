"""The FMU's documentation: its ``documentation/index.html`` is generated from the variables
it is built with (every input, output and parameter, with units), its fmpy example runs as
printed and agrees with the Python reference, and the README and guides name every input
and call fmpy as it samples every dt."""

from __future__ import annotations

import dataclasses
import html
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from support.fmu_traces import built_fmu, synthetic_trace

from fmu_build.build import find_c_compiler
from fmu_build.variables import PARAM_UNITS
from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.signals import FMU_OUTPUTS, INPUTS

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
VERSIONS = ["2", "3"]
JOINTS = [1, 6, 7]


def _page(fmu) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return zf.read("documentation/index.html").decode()


def _table_rows(page: str) -> dict[str, list[str]]:
    """Rows of every table of the page, by the name in their first cell."""
    rows = {}
    for row in re.findall(r"<tr>(.*?)</tr>", page, flags=re.S):
        cells = [html.unescape(c) for c in re.findall(r"<td>(.*?)</td>", row, flags=re.S)]
        if cells:
            rows[re.split(r"[\[ ]", cells[0])[0]] = cells
    return rows


def _code(page: str, heading: str) -> str:
    block = re.search(rf"<h2>{heading}</h2>\s*<pre>(.*?)</pre>", page, flags=re.S)
    assert block, heading
    return html.unescape(block.group(1))


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_the_page_lists_every_input_output_and_parameter_with_its_unit(
        tmp_path_factory, fmi_version, n_joints):
    page = _page(built_fmu(tmp_path_factory, fmi_version, n_joints))
    rows = _table_rows(page)
    for sig in (*INPUTS, *FMU_OUTPUTS):
        assert sig.name in rows, sig.name
        assert rows[sig.name][2] == sig.unit, sig.name
    params = SensorParams(n_joints=n_joints)
    for f in dataclasses.fields(SensorParams):
        if f.name == "n_joints":
            assert rows["n_joints"][3] == str(n_joints)
            continue
        assert f.name in rows, f.name
        assert rows[f.name][2] == PARAM_UNITS[f.name], f.name
        value = getattr(params, f.name)
        first = value[0] if isinstance(value, tuple | list) else value
        assert rows[f.name][3].split(" ")[0].rstrip(",") in (repr(first), str(first),
                                                             str(first).lower()), f.name
    assert rows["supervision_scale"][3] == "1.0"
    assert "whole multiple of dt" in page and "[t, t + h)" in page     # the sample rule
    assert ("fixedInternalStepSize" in page) and f"{n_joints} joints" in page
    assert "fmusim --interface-type cs" in _code(page, "fmusim")


@pytest.mark.parametrize("n_joints", [1, 6])
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_the_pages_fmpy_example_runs_as_printed_and_equals_the_reference(
        tmp_path, tmp_path_factory, capsys, monkeypatch, fmi_version, n_joints):
    fmu = built_fmu(tmp_path_factory, fmi_version, n_joints)
    code = _code(_page(fmu), "fmpy")
    assert "step_size" not in code.split("#")[0]
    trace = synthetic_trace(n_joints=n_joints, duration_s=4.0, collision_time_s=3.1,
                            collision_joints=(0,))
    (tmp_path / "VirtualCollisionSensor.fmu").write_bytes(Path(fmu).read_bytes())
    monkeypatch.chdir(tmp_path)
    scope = {"measured": trace.measured_current, "model": trace.model_current}
    exec(compile(code, "index.html", "exec"), scope)           # noqa: S102 - the page's code
    assert "missing input" not in capsys.readouterr().out
    result = scope["result"]
    ref = VirtualCollisionSensor(SensorParams(n_joints=n_joints)).run(
        trace.measured_current, trace.model_current)
    assert ref.collision_any.any()
    np.testing.assert_allclose(np.diff(result["time"]), trace.dt, rtol=1e-9)
    np.testing.assert_array_equal(result["collision_any"][1:], ref.collision_any)
    np.testing.assert_array_equal(result["adapt_state"][1:], ref.adapt_state)


def test_the_readme_and_guides_name_every_input_and_sample_every_dt_in_fmpy():
    texts = {name: (ROOT / name).read_text() for name in
             ("README.md", "docs/guide/fmu.md", "fmu_build/README.md",
              "docs/tutorials/fmu-other-tool.md")}
    for name, text in texts.items():
        for sig in INPUTS:
            assert sig.name in text, (name, sig.name)
        for call in re.findall(r"simulate_fmu\((.*?)\)", text, flags=re.S):
            assert "step_size" not in call, name               # fmpy ignores it for CS
    assert "output_interval=0.001" in texts["README.md"]
