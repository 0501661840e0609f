"""One command reproduces the thesis: the registry of experiments, a resumable runner, and a
self-contained HTML report with each thesis figure and table beside learn2drive's.

``reproduce(data, out, seed=1, quick=False)`` runs every experiment the data supports (``None``:
the simulator alone), skipping those already finished in ``out``; ``learn2drive reproduce`` and
``learn2drive demo`` are its command-line faces.
"""

import importlib

#: Where each public name lives; imported on first use (PEP 562), so that building the ``learn2drive``
#: parser (which imports ``learn2drive.report.cli``) does not import the runner, its HTML and Pillow.
_HOMES = {**dict.fromkeys(("results_table", "update_readme"), "readme"),
          **dict.fromkeys(("DRIVE", "REGISTRY", "Experiment", "Outcome", "Reference", "Table", "select"), "registry"),
          "reproduce": "runner"}

__all__ = ["DRIVE", "REGISTRY", "Experiment", "Outcome", "Reference", "Table", "reproduce", "results_table",
           "select", "update_readme"]


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(importlib.import_module(f"learn2drive.report.{_HOMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
