"""The speed part as ``learn2drive learn`` sees it: the planner's alpha and beta learned from the
human's speed and the shock felt (thesis 2.4.3, :func:`learn2drive.speed.fit_to_human`).

Each log reduces to its human trace (time, route position, the human's speed, shock, speed limit);
the fit learns on the first ``train_fraction`` of every trace's route and reports the loss on the
rest, against the best constant speed and against driving the limits alone. A log without speed
limits gets the human's own top speed in their place, and the summary says so. The traces stay in
the bundle (compact: five numbers a sample), so ``--update`` refits on every trace seen: the earlier
logs' traces whole (their tails were scored when they were learned), the new logs' split, their
tails scored by the refit and by the planner learned before.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np

from learn2drive import savefile
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import MPH, Drive, TimeSeries
from learn2drive.perception.logs import Prepared, streams_text
from learn2drive.perception.part import PartLearned, Progress

SPEED_PLANNER, SPEED_TRACES = savefile.SPEED_PLANNER, savefile.SPEED_TRACES
_TRACE_FIELDS = ("t", "position", "speed", "shock", "limit")
_TRACE_MEMBERS = {
    "t": savefile.Member("f", (None,)),
    **{f: savefile.Member("f", (None,), finite=False) for f in _TRACE_FIELDS[1:]},
    "trace": savefile.Member("iu", (None,)),
}


@dataclasses.dataclass
class SpeedModel:
    """The learned planner and the traces it learned from (what ``--update`` refits on)."""

    planner: object  # learn2drive.speed.VelocityPlanner
    traces: list  # learn2drive.speed.HumanTrace
    limit_logged: list[bool]
    logs: list[dict] = dataclasses.field(default_factory=list)  # each trace's log, digest, tail


def speed_source(drive: Drive) -> str | None:
    """The stream the human's speed comes from: a dedicated speed stream (wheels, CAN), else
    odometry with a ``speed`` field; None when the log has neither. The same choice whatever else a
    recorder logs, so one drive gives one trace from its MCAP and from a bag of standard
    messages."""
    series = {n: s for n, s in drive.streams.items() if isinstance(s, TimeSeries) and "speed" in s}
    for kind in ("speed", "odometry"):
        for name, s in series.items():
            if s.kind == kind:
                return name
    return None


class SpeedLearner:
    """Learns the planner's (alpha, beta) from logs with an IMU and the human's speed."""

    name = "speed"

    def __init__(self, *, preset: str = "thesis", train_fraction: float = 0.5, grid: int = 9):
        if not 0 < train_fraction < 1:
            raise ParameterError(f"train_fraction must be in (0, 1), got {train_fraction}")
        self.preset = preset
        self.train_fraction = float(train_fraction)
        self.grid = int(grid)

    def missing(self, drive: Drive) -> str | None:
        if not drive.of_kind("imu"):
            return f"no IMU stream; the log has {streams_text(drive)}"
        if speed_source(drive) is None:
            return (
                "no speed of the human (a speed stream, or odometry with speed); the log has "
                f"{streams_text(drive)}"
            )
        return None

    def prepare(self, drive: Drive) -> Prepared:
        """The human trace of ``drive`` (refused when too short to split into train and test)."""
        from learn2drive.shock import BandClippedWarning, extract_shock
        from learn2drive.speed import HumanTrace

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BandClippedWarning)  # the series' notes keep it
            series = extract_shock(drive, preset=self.preset, speed=speed_source(drive))
        trace = HumanTrace.from_shock(series)
        trace.source = drive.name
        trace.cut(self.train_fraction)
        meta = {
            "source": drive.name,
            "limit_logged": series.limit is not None,
            "top_speed_mph": float(np.nanmax(trace.speed) / MPH),
            "length_m": trace.length,
            "notes": list(series.notes),
        }
        return Prepared({f: getattr(trace, f) for f in _TRACE_FIELDS}, meta)

    # -- learning -------------------------------------------------------------------------------
    def learn(self, drives, *, random_state: int = 0, progress: Progress | None = None):
        return self.learn_prepared(
            [self.prepare(d) for d in drives], random_state=random_state, progress=progress
        )

    def update(self, previous, drives, *, random_state: int = 0, progress: Progress | None = None):
        return self.update_prepared(
            previous, [self.prepare(d) for d in drives], random_state=random_state
        )

    def learn_prepared(
        self, prepared: list[Prepared], *, random_state: int = 0, progress=None
    ) -> PartLearned:
        traces = [self._trace(p) for p in prepared]
        logged = [bool(p.meta.get("limit_logged")) for p in prepared]
        return self._fit([], traces, logged, [_log(p) for p in prepared], [])

    def update_prepared(
        self, previous: PartLearned, prepared: list[Prepared], *, random_state: int = 0, **_
    ) -> PartLearned:
        """Refit on every trace seen: the previous bundle's whole, the new logs' first
        ``train_fraction``; the new logs' tails are scored by the refit and by the previous
        planner."""
        from learn2drive.speed.learn import loss

        old: SpeedModel = previous.model
        traces = [self._trace(p) for p in prepared]
        logged = old.limit_logged + [bool(p.meta.get("limit_logged")) for p in prepared]
        logs = [{**e, "tail_held_out": False} for e in _old_logs(old)]
        logs += [_log(p) for p in prepared]
        note = (
            f"refit on {len(old.traces) + len(traces)} trace(s): {len(old.traces)} learned "
            f"before (whole), {len(prepared)} new (their tails held out)"
        )
        out = self._fit(old.traces, traces, logged, logs, [note])
        test = [tr.take(slice(tr.cut(self.train_fraction), None)) for tr in traces]
        out.metrics["previous_test_loss"] = float(sum(loss(test, old.planner)))
        return out

    @staticmethod
    def _trace(p: Prepared):
        from learn2drive.speed import HumanTrace

        return HumanTrace(
            *(np.asarray(p.arrays[f], np.float64) for f in _TRACE_FIELDS),
            source=str(p.meta.get("source", "")),
        )

    def _fit(self, learned, traces, limit_logged, logs, notes) -> PartLearned:
        """Fit on ``learned`` (whole) and the first part of ``traces``, scored on their tails."""
        from learn2drive.speed import fit_to_human

        res = fit_to_human(
            traces, train_fraction=self.train_fraction, grid=self.grid, learned=learned
        )
        for tr, logged in zip(learned + traces, limit_logged):
            if not logged:
                notes.append(
                    f"{tr.source}: no speed limits logged; the human's top speed "
                    f"({np.nanmax(tr.speed) / MPH:.1f} mph) stands in for them, so 'limits alone' "
                    "is driving at that speed"
                )
        if res.test_loss >= res.constant_test:
            notes.append(
                f"a constant {res.constant_speed_mph:.1f} mph matches the held-out tail better "
                f"({res.constant_test:.3f} against {res.test_loss:.3f}): the human's speed there "
                "hardly varies with the shock felt; learn from longer or more logs"
            )
        if res.test_loss >= res.limits_test:
            notes.append(
                f"limits alone match the held-out tail better ({res.limits_test:.3f} against "
                f"{res.test_loss:.3f}): this human hardly slows for the shock felt"
            )
        metrics = {
            "test_loss": res.test_loss,
            "constant_test_loss": res.constant_test,
            "limits_test_loss": res.limits_test,
            "race_test_loss": res.race_test,
            "train_loss": res.train_loss,
            "test_tracking_mph": res.test_tracking,
            "constant_speed_mph": res.constant_speed_mph,
            "beats_constant": bool(res.test_loss < res.constant_test),
            "beats_limits": bool(res.test_loss < res.limits_test),
            "train_length_m": float(sum(t.length for t in res.train)),
            "test_length_m": float(sum(t.length for t in res.test)),
            "traces": len(learned) + len(traces),
            "evaluations": res.evaluations,
            "learned_from": logs,
        }
        params = {
            "alpha_g": res.alpha_g,
            "beta_mph_s": res.beta_mph_s,
            "floor_mph": res.planner.floor / MPH,
            "train_fraction": self.train_fraction,
        }
        model = SpeedModel(
            res.planner,
            list(learned) + list(traces),
            list(limit_logged),
            logs,
        )
        return PartLearned(params, metrics, model, notes)

    def headline(self, learned: PartLearned) -> str:
        m, p = learned.metrics, learned.params
        return (
            f"alpha {p['alpha_g']:.3f} G, beta {p['beta_mph_s']:.3f} mph/s; held-out loss "
            f"{m['test_loss']:.3f} (constant speed {m['constant_test_loss']:.3f}, limits alone "
            f"{m['limits_test_loss']:.3f})"
        )

    # -- files ----------------------------------------------------------------------------------
    def save_model(self, model: SpeedModel, folder: Path) -> list[str]:
        folder = Path(folder)
        p = model.planner
        savefile.write_json(
            folder / "planner.json",
            SPEED_PLANNER,
            {"alpha_g": p.alpha_g, "beta_mph_s": p.beta_mph_s, "floor_mph": p.floor / MPH},
        )
        arrays = {f: np.concatenate([getattr(tr, f) for tr in model.traces]) for f in _TRACE_FIELDS}
        arrays["trace"] = np.concatenate(
            [np.full(len(tr), i, np.int32) for i, tr in enumerate(model.traces)]
        )
        savefile.write_npz(
            folder / "traces.npz",
            SPEED_TRACES,
            arrays,
            meta={
                "sources": [tr.source for tr in model.traces],
                "limit_logged": model.limit_logged,
                "logs": model.logs,
            },
            compressed=True,
        )
        return ["planner.json", "traces.npz"]

    def load_model(self, folder: Path) -> SpeedModel:
        from learn2drive.speed import HumanTrace, VelocityPlanner

        folder = Path(folder)
        path = folder / "planner.json"
        doc = savefile.read_json(path, SPEED_PLANNER)
        values = [doc.get(k) for k in ("alpha_g", "beta_mph_s", "floor_mph")]
        if not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
            for v in values
        ):
            raise DataFormatError(path, "alpha_g, beta_mph_s and floor_mph must be numbers > 0")
        planner = VelocityPlanner.from_thesis_units(values[0], values[1], floor=values[2] * MPH)
        path = folder / "traces.npz"
        arrays, meta = savefile.read_npz(path, SPEED_TRACES, _TRACE_MEMBERS)
        sources, logged = meta.get("sources"), meta.get("limit_logged")
        logs = meta.get("logs", [])
        n = len(arrays["t"])
        if any(len(arrays[f]) != n for f in (*_TRACE_FIELDS, "trace")):
            raise DataFormatError(path, "trace members of different lengths")
        k = int(arrays["trace"].max()) + 1 if n else 0
        if not (isinstance(sources, list) and isinstance(logged, list)) or not (
            len(sources) == len(logged) == k
        ):
            raise DataFormatError(path, f"header meta must name the source of each of {k} traces")
        if not (isinstance(logs, list) and all(isinstance(x, dict) for x in logs)):
            raise DataFormatError(path, "header meta 'logs' must be a list of objects")
        traces = []
        for i in range(k):
            at = arrays["trace"] == i
            traces.append(
                HumanTrace(*(arrays[f][at] for f in _TRACE_FIELDS), source=str(sources[i]))
            )
        return SpeedModel(
            planner,
            traces,
            [bool(x) for x in logged],
            logs,
        )


def _log(p: Prepared) -> dict:
    """Which log a prepared trace came from (``learn`` adds its name and content digest)."""
    return {
        "log": p.meta.get("log", p.meta.get("source")),
        "sha256": p.meta.get("sha256"),
        "tail_held_out": True,
    }


def _old_logs(model: SpeedModel) -> list[dict]:
    """The logs of an earlier bundle's traces (a format-1 bundle named only their sources)."""
    if len(model.logs) == len(model.traces):
        return list(model.logs)
    return [{"log": tr.source, "sha256": None} for tr in model.traces]
