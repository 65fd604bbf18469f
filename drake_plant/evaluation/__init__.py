"""``vcs evaluate`` (the paper's experiments, Section 6, Tables 1-4) and ``vcs campaign``.

Modules, each importing only those listed before it (and the testbed below):

- :mod:`~drake_plant.evaluation.plan`: the plan, ``evaluation.toml``;
- :mod:`~drake_plant.evaluation.momentum_observer`: the baseline, a generalized
  momentum observer;
- :mod:`~drake_plant.evaluation.runs`: recording a scenario with disturbances
  (a stuck electrode, a payload left in the gripper);
- :mod:`~drake_plant.evaluation.engine`: the Dask engine the tasks (and the
  campaigns' cases) run on;
- :mod:`~drake_plant.evaluation.tasks`: one worker task per run: record,
  replay, score;
- :mod:`~drake_plant.evaluation.checks`: numbers derived from the results and
  the pass/fail checks;
- :mod:`~drake_plant.evaluation.report`: ``report.md``, the figures and
  ``evaluation.json``;
- :mod:`~drake_plant.evaluation.evaluate`: :func:`evaluate` runs a plan and
  assembles the results; ``vcs evaluate``;
- :mod:`~drake_plant.evaluation.campaign_report`: the ``report.md`` of a
  campaign, with the exact bounds (it takes the campaign as an argument);
- :mod:`~drake_plant.evaluation.campaign_file`: the campaign file (factors,
  the case table); :mod:`~drake_plant.evaluation.detectors`: what a campaign
  scores; :mod:`~drake_plant.evaluation.campaign_store`: ``cases.parquet`` and
  ``cases/<case>/``;
- :mod:`~drake_plant.evaluation.campaign`: ``vcs campaign``, many variants of
  a scenario scored for several detectors.
"""
