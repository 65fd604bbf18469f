"""The plant: the arm, its drives and controller, the obstacles and the ground truth.

Modules, in the order a scenario flows through them (each imports only
:mod:`drake_plant.scenario` and modules of this package, never the testbed,
the runner or the evaluation above it):

- :mod:`~drake_plant.plant.arm`, :mod:`~drake_plant.plant.arm_models`: the arm
  model files (``models/ns12_like.urdf``, ``models/test_arm_4dof.urdf``) and
  drive data;
- :mod:`~drake_plant.plant.trajectory`: the cyclic program as reference tables;
- :mod:`~drake_plant.plant.internal_model`: the controller's wrong model, I_DM (eq. 2);
- :mod:`~drake_plant.plant.control_design`: PID gains and margins (python-control);
- :mod:`~drake_plant.plant.drives`: program, feedforward, PID, current loop,
  current sensor and friction in one vectorised Drake system;
- :mod:`~drake_plant.plant.materials`, :mod:`~drake_plant.plant.obstacles`: the
  material table (``data/materials.toml``) and the obstacles;
- :mod:`~drake_plant.plant.resting`: resting free obstacles locked until
  something comes near.

The ground truth (contact forces from Drake's contact results) is the sensor package's
:mod:`vcs_fmu.drake.contact`, shared with users' own verification diagrams.
"""
