"""``jamshear reproduce``: the paper's figures from batched, cached runs (docs/reproduce.md).

Three layers, imported in this order and never backwards:

- :mod:`~jamshear.reproduce.recipes`: the scales, the runs each one plans, their cost
  model, running/caching one run and reading its file back;
- :mod:`~jamshear.reproduce.report`: tables, sample statistics and ``report.md``;
- :mod:`~jamshear.reproduce.figures`: the arrays behind each figure, drawn with
  :mod:`jamshear.plot`, and its section of the report;

and :mod:`~jamshear.reproduce.pipeline`, the driver (:func:`reproduce`, :func:`context`).
"""

from jamshear.reproduce.pipeline import context, reproduce
from jamshear.reproduce.recipes import (CPU_COST, FIGURES, PHIS, PUBLISHED_PHI_J, RECIPES,
                                        Job, Recipe, Run, cached, estimate, needed_jobs, plan,
                                        resolve_figures)

__all__ = ["CPU_COST", "FIGURES", "PHIS", "PUBLISHED_PHI_J", "RECIPES", "Job", "Recipe", "Run",
           "cached", "context", "estimate", "needed_jobs", "plan", "reproduce",
           "resolve_figures"]
