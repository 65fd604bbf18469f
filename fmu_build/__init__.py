"""Turns the C sources of the sensor into FMI 2.0 / 3.0 co-simulation FMUs.

:func:`fmu_build.build.build_fmu` generates the model description from
:class:`vcs_fmu.SensorParams`, compiles the C core and the FMI wrappers with
the machine's C compiler, packs binary and sources, and validates the result
with fmpy. ``vcs build-fmu`` is its command line.
"""
