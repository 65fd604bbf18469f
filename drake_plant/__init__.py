"""The Drake testbed of the virtual collision sensor.

Layers, each importing only those below it:

- :mod:`drake_plant.scenario`: the typed TOML scenario format, validated strictly
  (imports nothing of ours);
- :mod:`drake_plant.plant`: the arm, drives, controller, internal model,
  obstacles and ground truth;
- :mod:`drake_plant.testbed`: :func:`~drake_plant.testbed.build_testbed` and
  :func:`~drake_plant.testbed.run_testbed`;
- :mod:`drake_plant.sensors`: :func:`~drake_plant.sensors.make_sensor_system`,
  the sensor system of a name;
- :mod:`drake_plant.simulate`: ``vcs simulate``;
- :mod:`drake_plant.diagram`: the sensor in a user's own Drake diagram
  (:func:`~drake_plant.diagram.add_collision_sensor`, model and measured currents,
  the adaptation request, the ground-truth contact monitor);
- :mod:`drake_plant.evaluation`: ``vcs evaluate``, the paper's experiments.
"""
