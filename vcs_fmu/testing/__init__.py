"""Test programs for the sensor: synthetic currents of a cyclic program, collisions to inject.

Not needed to run the sensor: what the test suite, the benchmarks and users' own
verification scripts feed it (:mod:`vcs_fmu.testing.synthetic`).
"""
