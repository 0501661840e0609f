"""The registry of experiments: one entry per thesis figure or table that learn2drive reproduces.

An :class:`Experiment` names what it reproduces, the data it needs (nothing: the simulator alone;
or folders under the data root, in the layout of ``../shared/data``; or ``DRIVE``: the data root is
itself one log, KITTI raw or a ROS bag), the Python modules of the part it calls, the thesis's
numbers to set beside ours, and ``run(data, out_dir, seed, quick) -> Outcome``. The experiments
reach the parts through their lazy faces, so the part modules are imported only when an experiment
is checked or runs, and a part whose code cannot be imported (a missing library, a broken module)
makes its experiments *unsupported* (with the reason) instead of breaking the report. The
experiments themselves register in :mod:`learn2drive.report.experiments`, which imports this module
(never the reverse).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

from learn2drive import io
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.jsonable import to_jsonable

#: ``needs`` token: the data root is itself one log (KITTI raw drive, ROS 1 / ROS 2 bag, MCAP, ...).
DRIVE = "<drive log>"


@dataclasses.dataclass(frozen=True)
class Reference:
    """One number from the thesis (or its claim in words, such as "own beats other domain's"),
    with where it stands there."""

    label: str
    value: float | str
    unit: str
    where: str  # "Table 5.1", "sec. 2.4.3", "Fig. 2.7"


@dataclasses.dataclass
class Table:
    """A small table of our own (rows of cells) shown as is."""

    title: str
    columns: list[str]
    rows: list[list[Any]]

    def as_dict(self) -> dict:
        return {
            "title": self.title,
            "columns": list(self.columns),
            "rows": [to_jsonable(list(r)) for r in self.rows],
        }


@dataclasses.dataclass
class Outcome:
    """What one experiment produced.

    ``metrics`` holds our numbers under the same keys as the experiment's :class:`Reference` s (and
    any further ones); ``figures`` are PNG paths relative to the experiment's folder with captions;
    ``data`` names the data actually used (files, drives, simulator settings).
    """

    metrics: dict[str, float]
    figures: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    tables: list[Table] = dataclasses.field(default_factory=list)
    data: list[str] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)
    details: dict[str, Any] = dataclasses.field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "metrics": {k: to_jsonable(v) for k, v in self.metrics.items()},
            "figures": [[p, c] for p, c in self.figures],
            "tables": [t.as_dict() for t in self.tables],
            "data": list(self.data),
            "notes": list(self.notes),
            "details": to_jsonable(self.details),
        }


RunFn = Callable[[Path | None, Path, int, bool], Outcome]


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One reproducible experiment; see the module docstring."""

    name: str  # "<part>.<thesis id>_<what>", e.g. "speed.fig2_7_tradeoff"
    title: str
    thesis: str  # the thesis figure or table it is the counterpart of
    run: RunFn
    thesis_data: str = ""  # what the thesis ran it on
    modules: tuple[str, ...] = ()  # "package.module" or "package.module:attribute" the run calls
    needs: tuple[str, ...] = ()  # data folders under the root, or DRIVE; () = simulator only
    references: dict[str, Reference] = dataclasses.field(default_factory=dict)
    params: Callable[[bool], dict] = lambda quick: {}
    full_only: bool = False  # too long for --quick: listed there as not run, with the reason

    @property
    def part(self) -> str:
        return self.name.split(".", 1)[0]

    def missing_code(self) -> str | None:
        """Why the part's code cannot be used (a module that fails to import, a name it lacks), or
        None."""
        for spec in self.modules:
            mod, _, attr = spec.partition(":")
            try:  # a lazy face imports the attribute's module here: it too may fail to import
                module = importlib.import_module(mod)
                if attr and not hasattr(module, attr):
                    return f"{mod} has no {attr}"
            except ImportError as exc:
                return f"cannot import {spec}: {exc}"
        return None

    def missing_data(self, data: Path | None) -> str | None:
        """Why ``data`` (None: simulator only) cannot feed this experiment, or None."""
        if not self.needs:
            return None
        if data is None:
            return f"needs real data: {', '.join(self.needs)} (give --data DIR)"
        if DRIVE in self.needs and resolve_need(data, DRIVE) is None:
            return (
                "needs --data to be one log (KITTI raw drive, ROS 1/2 "
                f"bag, MCAP, comma2k19 segment, ...); {data} is not one"
            )
        missing = [n for n in self.needs if resolve_need(data, n) is None]
        if missing:
            return f"data root {data} has no {', '.join(missing)}"
        return None

    def unsupported(self, data: Path | None, quick: bool = False) -> str | None:
        """Why this run cannot make it (data, code, or --quick for a full-only experiment)."""
        if quick and self.full_only:
            return "runs in the full setting only (too long for --quick)"
        return self.missing_data(data) or self.missing_code()


def resolve_need(data: Path, need: str) -> Path | None:
    """The path that satisfies ``need`` under ``data``, or None."""
    if need == DRIVE:
        try:
            io.detect_format(data)
        except DataFormatError:
            return None
        return data
    path = data / need
    return path if path.exists() else None


#: Every experiment, in report order (filled by :mod:`learn2drive.report.experiments`).
REGISTRY: dict[str, Experiment] = {}


def register(exp: Experiment) -> Experiment:
    if exp.name in REGISTRY:
        raise ParameterError(f"experiment {exp.name!r} registered twice")
    REGISTRY[exp.name] = exp
    return exp


def match(patterns: list[str] | None, experiments: list[Experiment]) -> list[Experiment]:
    """Those of ``experiments`` whose names match any of the glob ``patterns`` (all when None or
    empty); a pattern that matches none is refused, naming the known experiments."""
    if not patterns:
        return list(experiments)
    chosen = [e for e in experiments if any(fnmatchcase(e.name, p) for p in patterns)]
    unmatched = [p for p in patterns if not any(fnmatchcase(e.name, p) for e in experiments)]
    if unmatched:
        raise ParameterError(
            f"no experiment matches {', '.join(unmatched)}; known: "
            f"{', '.join(e.name for e in experiments)}"
        )
    return chosen
