"""Helpers the tests share (none of them a test).

- :mod:`support.reference`: the paper's steps computed independently of the sensor
  (the low-pass filter by scipy, backward derivatives, ramps and bumps, the motion FSM
  by the table of Section 3.2), for the equation-level tests;
- :mod:`support.fmu_traces`: traces to run back to back, FMUs built once per session;
- :mod:`support.elf`: a reader of ELF shared objects (symbols, versions, RPATH).
"""
