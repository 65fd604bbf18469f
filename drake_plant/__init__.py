"""The Drake testbed of the virtual collision sensor.

Modules, in the order a scenario flows through them:

- :mod:`drake_plant.scenario`: the TOML scenario file, validated strictly;
- :mod:`drake_plant.arm`, :mod:`drake_plant.arm_models`: the arm model files
  (``models/ns12_like.urdf``, ``models/test_arm_4dof.urdf``) and drive data;
- :mod:`drake_plant.trajectory`: the cyclic program as reference tables;
- :mod:`drake_plant.internal_model`: the controller's wrong model, I_DM (eq. 2);
- :mod:`drake_plant.control_design`: PID gains and margins (python-control);
- :mod:`drake_plant.drives`: program, feedforward, PID, current loop, current
  sensor and friction in one vectorised Drake system;
- :mod:`drake_plant.materials`, :mod:`drake_plant.obstacles`: the material
  table (``data/materials.toml``) and the obstacles;
- :mod:`drake_plant.ground_truth`: contact forces from Drake's contact results;
- :mod:`drake_plant.testbed`: :func:`~drake_plant.testbed.build_testbed` and
  :func:`~drake_plant.testbed.run_testbed`;
- :mod:`drake_plant.simulate`: ``vcs simulate``.
"""
