"""The thesis campaign: its run cases, their records, the figure map and the carried state.

* :mod:`drivers.thesis.cases` — the groups (one fill and its orifices), budgets and records;
* :mod:`drivers.thesis.driver` — the command line (``python3 -m drivers.thesis run|plan|map|records|restate``);
* :mod:`drivers.thesis.figure_map` — the figure map (``docs/thesis/README.md``) from the records alone,
  with :mod:`drivers.thesis.causes` (each disagreement's cause), :mod:`drivers.thesis.cost` and
  :mod:`drivers.thesis.figures`;
* :mod:`drivers.thesis.carry` — state carried between machines, outside git.
"""
