"""The terrain part as ``learn2drive learn`` sees it: laser patches labelled by the shock the rear
wheels felt later (thesis 3.6), the roughness classifier fitted on them (3.7) and scored against
both z-difference baselines on held-out events (fig. 3.5).

Each log reduces to its labelled patches (:func:`learn2drive.terrain.label_drive`, the thesis
experiment's settings :data:`learn2drive.terrain.settings.THESIS_EXPERIMENT`). The last
``holdout`` of every log's events (by route position) is held out, the cut moved as little as
needed for both sides to hold rugged and smooth events when the log has them
(:func:`holdout_cut`); the three models are fitted on the rest
(:func:`learn2drive.terrain.experiments.fit_models`) and scored on it
(:func:`~learn2drive.terrain.experiments.roc_experiment`). Labels take the distance driven from the
speed stream a recorder logs (:func:`learn2drive.perception.logs.standard_view`), so one drive
learns the same from its MCAP and from a bag of standard messages. ``--update`` refits warm-started
on every event seen (:class:`learn2drive.terrain.OnlineRoughnessLearner`), the patches kept in the
bundle; a search from scratch runs beside it and the one with the higher training objective is kept
(a weak first model held the warm search in its basin: benchmarks/README.md, learn). An update
trains on every event of the earlier logs, their held-out tails included (they were scored when
those logs were learned), and on the new logs' first part; the new logs' tails are held out and
scored by the refit and by the classifier learned before. (When those tails lack rugged or smooth
events, because the new logs lack them, the earlier tails stay held out with them, so there is
still a score.)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.io import Drive, FrameStream, TimeSeries
from learn2drive.jsonable import to_jsonable
from learn2drive.perception.logs import Prepared, streams_text
from learn2drive.perception.part import PartLearned, Progress
from learn2drive.terrain.dataset import ARRAY_FIELDS, THESIS_POSITIVE_THRESHOLD
from learn2drive.terrain.settings import THESIS_EXPERIMENT

#: The model files: the self-supervised classifier and the two baselines.
_MODEL_FILES = {
    "self-supervised": "classifier.json",
    "z-difference, all lasers": "z-difference-all.json",
    "z-difference, closest laser": "z-difference-closest.json",
}
#: False-positive rates at which the classifier must lie above both baselines (the issue's 5-20 %).
WIN_FPR = (0.05, 0.10, 0.15, 0.20)


@dataclasses.dataclass
class TerrainModel:
    """The three fitted models and the events they were fitted and scored on."""

    models: dict  # name -> fitted classifier (see _MODEL_FILES)
    train: object  # learn2drive.terrain.TerrainDataset
    test: object


class TerrainLearner:
    """Learns the roughness classifier from logs with laser points, an IMU and a pose."""

    name = "terrain"

    def __init__(
        self,
        *,
        holdout: float = 0.3,
        radius: float = THESIS_EXPERIMENT["radius"],
        event_length: float = 1.5,
        sweeps: int = THESIS_EXPERIMENT["sweeps"],
        restarts: int = THESIS_EXPERIMENT["restarts"],
    ):
        if not 0 < holdout < 1:
            raise ParameterError(f"holdout must be in (0, 1), got {holdout}")
        self.holdout = float(holdout)
        self.radius = float(radius)
        self.event_length = float(event_length)
        self.sweeps = int(sweeps)
        self.restarts = int(restarts)

    def missing(self, drive: Drive) -> str | None:
        if not any(
            isinstance(s, FrameStream) and s.kind == "points" for s in drive.streams.values()
        ):
            return f"no laser stream; the log has {streams_text(drive)}"
        if not drive.of_kind("imu"):
            return f"no IMU stream; the log has {streams_text(drive)}"
        if not any(
            isinstance(s, TimeSeries) and "position" in s and "rpy" in s
            for s in drive.of_kind("odometry").values()
        ):
            return f"no pose (odometry with position and rpy); the log has {streams_text(drive)}"
        return None

    def prepare(self, drive: Drive) -> Prepared:
        """The labelled patches of ``drive``."""
        from learn2drive.terrain.labelling import THESIS_LABELS, label_drive

        config = dataclasses.replace(
            THESIS_LABELS, radius=self.radius, event_length=self.event_length
        )
        data = label_drive(drive, config)
        meta = {
            "skipped": dict(data.skipped),
            "meta": to_jsonable(data.meta),
            "events": len(data),
            "positives": int(data.labels().sum()),
        }
        return Prepared({f: getattr(data, f) for f in ARRAY_FIELDS}, meta)

    # -- learning -------------------------------------------------------------------------------
    def learn(self, drives, *, random_state: int = 0, progress: Progress | None = None):
        return self.learn_prepared([self.prepare(d) for d in drives], random_state=random_state)

    def update(self, previous, drives, *, random_state: int = 0, progress: Progress | None = None):
        return self.update_prepared(
            previous, [self.prepare(d) for d in drives], random_state=random_state
        )

    def _split(self, prepared: list[Prepared], threshold: float = THESIS_POSITIVE_THRESHOLD):
        """Each log's events: the first ``1 - holdout`` by route position, the rest, which log they
        came from (with the counts) and a note for every log whose cut :func:`holdout_cut` moved
        so that both sides hold rugged and smooth events."""
        from learn2drive.terrain import TerrainDataset

        train, test, logs, notes = [], [], [], []
        for p in prepared:
            data = TerrainDataset(
                **{f: p.arrays[f] for f in ARRAY_FIELDS},
                skipped=dict(p.meta.get("skipped", {})),
                meta=dict(p.meta.get("meta", {})),
            )
            order = np.argsort(data.distance, kind="stable")
            nominal = int(round(len(data) * (1 - self.holdout)))
            cut = holdout_cut(data.labels(threshold)[order], nominal)
            if cut != nominal:
                notes.append(
                    f"{p.meta.get('log') or 'a log'}: its last {len(data) - cut} of "
                    f"{len(data)} events held out (not {len(data) - nominal}), so that the "
                    "held-out tail and the rest each hold rugged and smooth events"
                )
            train.append(data.take(order[:cut]))
            test.append(data.take(order[cut:]))
            logs.append(
                {
                    "log": p.meta.get("log"),
                    "sha256": p.meta.get("sha256"),
                    "events": len(data),
                    "held_out_events": len(data) - cut,
                }
            )
        return train, test, logs, notes

    def learn_prepared(
        self, prepared: list[Prepared], *, random_state: int = 0, progress=None
    ) -> PartLearned:
        from learn2drive.terrain import TerrainDataset
        from learn2drive.terrain.experiments import fit_models

        train, test, logs, notes = self._split(prepared)
        train, test = TerrainDataset.concat(train), TerrainDataset.concat(test)
        models = fit_models(train, seed=random_state, n_sweeps=self.sweeps, restarts=self.restarts)
        out = self._scored(models, train, test, notes)
        out.metrics["learned_from"] = logs
        return out

    def update_prepared(
        self, previous: PartLearned, prepared: list[Prepared], *, random_state: int = 0, **_
    ) -> PartLearned:
        """Warm-started refit on every event seen: all of the previous bundle's (its held-out
        events folded in) and the new logs' first part; scored on the new logs' tails."""
        from learn2drive.terrain import OnlineRoughnessLearner, TerrainDataset

        old: TerrainModel = previous.model
        threshold = old.models["self-supervised"].positive_threshold
        new_train, new_test, logs, cut_notes = self._split(prepared, threshold)
        before_logs = [dict(e) for e in previous.metrics.get("learned_from", [])]
        test = TerrainDataset.concat(new_test)
        truth = test.labels(threshold)
        fold = bool(truth.any() and not truth.all())
        if fold:
            learned = TerrainDataset.concat([old.train, old.test])
            for e in before_logs:
                e["held_out_events"] = 0
        else:
            learned, test = old.train, TerrainDataset.concat([old.test, test])
        train = TerrainDataset.concat([learned, *new_train])
        before = _auroc(old.models["self-supervised"], test)
        online = OnlineRoughnessLearner(
            old.models["self-supervised"], update_every=len(train), fresh=True
        )
        online.partial_fit(learned)
        online.partial_fit(TerrainDataset.concat(new_train))
        won = {"warm": "warm-started", "fresh": "from-scratch"}[online.updates_[-1][0]]
        models = {"self-supervised": online.classifier}
        for name, model in old.models.items():
            if name != "self-supervised":
                models[name] = model.fit(train, warm_start=True)
        note = (
            f"refit on {len(train)} events: {len(learned)} learned before"
            + (f" ({len(old.test)} of them held out until now)" if fold else "")
            + f", {len(train) - len(learned)} new; scored on "
            + (
                "the new logs' tails"
                if fold
                else "every log's tail (the new tails alone lack a class)"
            )
            + f"; of the warm-started and the from-scratch search, the {won} one kept (the "
            "higher training objective)"
        )
        out = self._scored(models, train, test, [note, *cut_notes])
        out.metrics["previous_auroc_on_this_test"] = before
        out.metrics["learned_from"] = before_logs + logs
        return out

    def _scored(self, models, train, test, notes) -> PartLearned:
        from learn2drive.terrain.experiments import RocResult, roc_experiment

        roc = roc_experiment(models, train, test, resamples=0)  # its band is not reported
        grid = RocResult.FPR_GRID
        at = {
            n: {f"{f:.2f}": float(v) for f, v in zip(grid[::5], roc.tpr_at_fpr[n][::5])}
            for n in models
        }
        mine = roc.tpr_at_fpr["self-supervised"]
        cols = [int(np.argmin(np.abs(grid - f))) for f in WIN_FPR]
        above = all(
            all(mine[c] > other[c] for c in cols)
            for n, other in roc.tpr_at_fpr.items()
            if n != "self-supervised"
        )
        metrics = {
            "auroc": roc.auroc,
            "tpr_at_fpr": at,
            "tp_minus_5fp_test": roc.tp_minus_5fp,
            "above_both_baselines_fpr_5_20": bool(above),
            "train_events": roc.n_train,
            "train_positives": roc.n_train_positive,
            "test_events": roc.n_test,
            "test_positives": roc.n_test_positive,
            "positive_threshold_g_per_mph": roc.threshold_g_per_mph,
        }
        if roc.n_test_positive < 10:
            notes.append(
                f"only {roc.n_test_positive} rugged event(s) held out: the ROC says little; "
                "learn from more miles"
            )
        params = models["self-supervised"].learned_parameters()
        return PartLearned(params, metrics, TerrainModel(models, train, test), notes)

    def headline(self, learned: PartLearned) -> str:
        a = learned.metrics["auroc"]
        return (
            f"held-out AUROC {a['self-supervised']:.3f} (z-difference all lasers "
            f"{a['z-difference, all lasers']:.3f}, closest laser "
            f"{a['z-difference, closest laser']:.3f}) on {learned.metrics['test_events']} events"
        )

    # -- files ----------------------------------------------------------------------------------
    def save_model(self, model: TerrainModel, folder: Path) -> list[str]:
        from learn2drive.terrain.modelfile import save_model

        folder = Path(folder)
        for name, file in _MODEL_FILES.items():
            save_model(model.models[name], folder / file)
        model.train.save(folder / "train.npz")
        model.test.save(folder / "test.npz")
        return [*_MODEL_FILES.values(), "train.npz", "test.npz"]

    def load_model(self, folder: Path) -> TerrainModel:
        from learn2drive.terrain import TerrainDataset
        from learn2drive.terrain.modelfile import load_model

        folder = Path(folder)
        models = {name: load_model(folder / file) for name, file in _MODEL_FILES.items()}
        for name, m in models.items():
            if not hasattr(m, "theta_"):
                raise DataFormatError(folder / _MODEL_FILES[name], "the model was never fitted")
        return TerrainModel(
            models,
            TerrainDataset.load(folder / "train.npz"),
            TerrainDataset.load(folder / "test.npz"),
        )


def holdout_cut(labels: np.ndarray, nominal: int) -> int:
    """Where to cut a log's events (in route order, ``labels`` True for rugged) into the learned
    part ``[:cut]`` and the held-out tail ``[cut:]``: ``nominal`` when both sides then hold rugged
    and smooth events, else the cut nearest to it that does (a half-mile drive's last 30 % may hold
    no rugged event, and then neither its first ``learn`` nor an update could score it); still
    ``nominal`` when no cut can (a class with a single event, or every event of one class before
    every event of the other)."""
    labels = np.asarray(labels, bool)
    pos, neg = np.flatnonzero(labels), np.flatnonzero(~labels)
    if len(pos) < 2 or len(neg) < 2:
        return int(nominal)
    lowest = max(pos[0], neg[0]) + 1  # the head [:cut] holds one of each
    highest = min(pos[-1], neg[-1])  # the tail [cut:] holds one of each
    if lowest > highest:
        return int(nominal)
    return int(min(max(nominal, lowest), highest))


def _auroc(model, test) -> float | None:
    """The ROC area of ``model`` on ``test``; None when ``test`` holds one class only."""
    from sklearn.metrics import roc_auc_score

    truth = test.labels(model.positive_threshold)
    if truth.all() or not truth.any():
        return None
    return float(roc_auc_score(truth, model.decision_function(test)))
