"""One command reproduces the thesis: the registry of experiments, a resumable runner, and a
self-contained HTML report with each thesis figure and table beside learn2drive's.

``reproduce(data, out, seed=1, quick=False)`` runs every experiment the data supports (``None``:
the simulator alone), skipping those already finished in ``out``; ``learn2drive reproduce`` and
``learn2drive demo`` are its command-line faces. :func:`learn2drive.report.experiments.select` lists the
registered experiments; it is not re-exported here because importing the experiments imports matplotlib.
"""

from learn2drive.report.readme import results_table, update_readme
from learn2drive.report.registry import DRIVE, REGISTRY, Experiment, Outcome, Reference, Table
from learn2drive.report.runner import reproduce

__all__ = ["DRIVE", "REGISTRY", "Experiment", "Outcome", "Reference", "Table", "reproduce", "results_table",
           "update_readme"]
