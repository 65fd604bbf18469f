"""The FMU call-sequence fuzzer (tools/fmu_fuzz.py), a fixed-seed run of 15 s per FMI
version: random sequences of FMI calls against the binary built with AddressSanitizer and
UndefinedBehaviorSanitizer. Every call returns a status the standard defines, a forbidden
call or bad argument never returns OK, nothing crashes or trips a sanitizer, and no memory is
left once every instance is freed. Longer runs: ``python tools/fmu_fuzz.py --seconds 1800``."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from fmu_build.build import find_c_compiler

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_random_fmi_call_sequences_find_nothing(fmi_version, tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "tools" / "fmu_fuzz.py"), "--fmi-version",
                          fmi_version, "--seconds", "15", "--seed", "7", "--out",
                          str(tmp_path)], capture_output=True, text=True, timeout=600)
    summary = run.stdout
    m = re.search(r"(\d+) sequences \((\d+) calls\) in \d+ s, (\d+) failures", summary)
    assert m, summary + run.stderr[-3000:]
    sequences, calls, failures = map(int, m.groups())
    assert failures == 0 and run.returncode == 0, summary
    assert sequences >= 100 and calls >= 5000, summary
    ok = int(re.search(r"statuses: OK (\d+)", summary).group(1))
    assert ok >= calls // 20, summary          # the stepping paths were reached, not only errors
    assert not list(tmp_path.glob("reproducer-*.json"))
