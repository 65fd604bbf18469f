"""examples/panda_diagram.py: a 7-axis published arm prepared in one call in a user's diagram
(the example-robot-data Panda, Drake's InverseDynamicsController, a box) detects the hit
without a false alarm; its sensor glue is about 10 lines."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "panda_diagram.py"


def test_the_example_s_sensor_glue_is_at_most_about_10_lines_and_the_arm_one_call():
    text = EXAMPLE.read_text()
    lines = text.splitlines()
    start = next(i for i, s in enumerate(lines) if "--- the sensor glue ---" in s)
    end = next(i for i, s in enumerate(lines) if "--- end of the sensor glue ---" in s)
    glue = [s for s in lines[start + 1:end] if s.strip() and not s.strip().startswith("#")]
    assert 0 < len(glue) <= 10, glue
    assert text.count("add_published_arm(") == 1 and "AddModels(" not in text


@pytest.mark.slow
def test_the_example_runs_and_detects_the_box_hit_without_false_alarm():
    run = subprocess.run([sys.executable, str(EXAMPLE)], capture_output=True, text=True,
                         cwd=ROOT, timeout=900)
    assert run.returncode == 0, run.stderr
    assert "collision detected at" in run.stdout, run.stdout
    assert "false alarm samples before the contact: 0" in run.stdout, run.stdout
    delay_ms = float(run.stdout.split(" ms after the first contact")[0].rsplit(",", 1)[1])
    assert delay_ms <= 60.0
