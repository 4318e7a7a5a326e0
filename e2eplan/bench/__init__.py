"""The benchmark (stage ``bench``, DESIGN §9): the paper's two tables, recomputable from files.

:mod:`ablation` (Table 1: the test split through both models → predictions.h5), :mod:`closed_loop`
(Table 2: seeded episodes of every planner over :func:`e2eplan.parallel.run_shards` → rollouts.h5,
with the attribution of every contact and near miss), :mod:`metrics` (everything of metrics.json,
from those two files alone), :mod:`report` (report.md beside the paper's figures), :mod:`plot`
(PNG), :mod:`io` (schemas ``e2eplan/predictions`` and ``e2eplan/rollouts``), :mod:`stage`.
"""
