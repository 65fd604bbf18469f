"""The Drake testbed of the virtual collision sensor.

Layers, each importing only those below it:

- :mod:`drake_plant.scenario`: the typed TOML scenario format, validated strictly
  (imports nothing of ours);
- :mod:`drake_plant.plant`: the arm, drives, controller, internal model,
  obstacles and ground truth;
- :mod:`drake_plant.testbed`: :func:`~drake_plant.testbed.build_testbed` and
  :func:`~drake_plant.testbed.run_testbed`;
- :mod:`drake_plant.sensors`: the sensor modes the evaluation and campaigns compare
  (``basic``, ``adaptive``, ...);
- :mod:`drake_plant.simulate`: ``vcs simulate``;
- :mod:`drake_plant.evaluation`: ``vcs evaluate``, the paper's experiments.

The sensor systems and the helpers of a user's own Drake diagram belong to the sensor
package (:mod:`vcs_fmu.drake`); the testbed builds its sensor with them.
"""
