"""``learn``: a fleet's logs in, one learned perception bundle out (and, with ``update``, refined).

Per log (:func:`learn2drive.perception.logs.read_log`, one shard of
:func:`learn2drive.parallel.map_shards`: on Dask workers with a ``client``, else here, log after
log): open it, digest it, and let every part whose streams it has reduce it to compact arrays. A
log that cannot be read is reported with the reason and the others still learn. Then each part
learns from all its logs (or refines the ``update`` bundle's learning with them), and the bundle is
written whole: into a temporary folder beside ``out``, renamed when complete. A part that no log
could teach is skipped with the reason, by name. The summary goes beside the bundle as
``<out>.summary.json``.

Parts that offer ``prepare`` (speed, terrain) shard per log; the others (camera, features) are
given the drives, opened here.
"""

from __future__ import annotations

import shutil
import sys
import types
from collections.abc import Sequence
from pathlib import Path

from learn2drive import outputs
from learn2drive.errors import Learn2DriveError, ParameterError
from learn2drive.parallel.shards import keyed, map_shards
from learn2drive.perception.bundle import Bundle, check_target, load_bundle, write_parts
from learn2drive.perception.logs import LOG_CODEC, read_log_task, unpack
from learn2drive.perception.part import PartLearned, Progress
from learn2drive.perception.registry import LEARNERS, learner_class, make_learner


def summary_path(out) -> Path:
    """Where the summary of bundle ``out`` goes: ``<out>.summary.json`` beside it."""
    out = Path(out)
    return out.with_name(f"{out.name}.summary.json")


def _joined(reasons: dict[str, str]) -> str:
    """Why no log taught a part: the one reason, or each log's."""
    if len(set(reasons.values())) == 1:
        return next(iter(reasons.values()))
    return "; ".join(f"{log}: {why}" for log, why in reasons.items())


def learn(
    logs: Sequence,
    *,
    out,
    update=None,
    format: str | None = None,
    time_policy: str = "raise",
    topics: dict[str, str] | None = None,
    parts: Sequence[str] | None = None,
    settings: dict[str, dict] | None = None,
    random_state: int = 0,
    client=None,
    progress: Progress | None = None,
    time_option: str | None = None,
    args=None,
) -> Bundle:
    """Learn every part the logs' sensors support and write the bundle folder ``out``.

    ``format``, ``time_policy`` and ``topics`` are the reader's options for every log
    (:func:`learn2drive.io.open_drive`); ``update`` names an earlier bundle to refine (``out`` may
    be the same folder); ``parts`` limits the parts tried (default: all of
    :data:`~learn2drive.perception.registry.LEARNERS`); ``settings`` gives a part's learner its
    keywords (``{"terrain": {"restarts": 1}}``); ``client`` a Dask client to read and label the logs
    on. ``progress(done, total, what)`` is called after each log. ``args`` is the command's parsed
    options, for the summary's header (the Python call makes its own)."""
    logs = [Path(p) for p in logs]
    out = Path(out)
    if not logs:
        raise ParameterError("no log to learn from")
    names = list(parts) if parts is not None else list(LEARNERS)
    unknown = [n for n in names if n not in LEARNERS]
    if unknown:
        raise ParameterError(f"unknown part(s) {unknown}; the parts are {', '.join(LEARNERS)}")
    check_target(out)
    previous = load_bundle(update) if update is not None else None
    settings = {**(previous.settings if previous else {}), **(settings or {})}
    settings = {n: dict(settings.get(n, {})) for n in names}
    skipped: dict[str, str] = {}
    classes = {}
    for name in names:
        cls = learner_class(name)
        if isinstance(cls, str):
            skipped[name] = cls
        else:
            classes[name] = cls
    learners = {}
    for name, cls in classes.items():
        try:
            learners[name] = cls(**settings[name])
        except TypeError as exc:  # a setting the learner does not take
            raise ParameterError(f"{name}: bad settings {settings[name]}: {exc}") from None
    sharded = {n: settings[n] for n, lr in learners.items() if hasattr(lr, "prepare")}
    reader = {"format": format, "time_policy": time_policy, "time_option": time_option}
    if topics:
        reader["topics"] = dict(topics)
    seen = {e.get("sha256") for e in previous.logs} if previous else set()

    with outputs.atomic_path(out, directory=True) as tmp:
        tmp.mkdir()
        heads, prepared = _read_logs(logs, tmp / ".logs", client, sharded, reader, progress)
        shutil.rmtree(tmp / ".logs")
        failed = {h["log"]: h["failed"] for h in heads if h["failed"]}
        log_entries = [] if previous is None else list(previous.logs)
        why_not: dict[str, dict[str, str]] = {n: {} for n in learners}
        per_part: dict[str, list] = {n: [] for n in learners}
        for head, prep in zip(heads, prepared):
            if head["failed"]:
                continue
            if head["sha256"] in seen:
                for n in learners:
                    why_not[n][head["log"]] = "already in the bundle (same content digest)"
                continue
            seen.add(head["sha256"])
            for n, why in head["skipped"].items():
                why_not[n][head["log"]] = why
            for n, p in prep.items():
                p.meta.update(log=head["log"], sha256=head["sha256"])  # what the part learned from
                per_part[n].append(p)
            log_entries.append(_log_entry(head))
        _direct(learners, logs, heads, reader, per_part, why_not, log_entries)

        learned: dict[str, tuple] = {}
        for name, learner in learners.items():
            before = previous.parts.get(name) if previous else None
            items = per_part[name]
            if not items:
                if before is not None:
                    before.notes.append("no new log for this part: kept as learned before")
                    learned[name] = (learner, before)
                else:
                    skipped[name] = _joined(why_not[name]) if why_not[name] else "no log read"
                continue
            try:
                learned[name] = (learner, _learn_part(learner, before, items, random_state))
            except Learn2DriveError as exc:  # the logs have the streams but teach nothing usable
                skipped[name] = f"could not learn from {len(items)} log(s): {exc}"
                if before is not None:
                    before.notes.append(f"kept as learned before: {skipped.pop(name)}")
                    learned[name] = (learner, before)
        for name, part in (previous.parts if previous else {}).items():
            if name not in learned and name not in learners:  # not tried this time: kept
                learned[name] = (make_learner(name, **previous.settings.get(name, {})), part)
                settings[name] = previous.settings.get(name, {})
        if not learned:
            raise ParameterError(
                "nothing learned: "
                + "; ".join(
                    [f"{n}: {why}" for n, why in skipped.items()]
                    + [f"{log}: {why}" for log, why in failed.items()]
                )
            )
        bundle = write_parts(
            tmp,
            learned,
            logs=log_entries,
            skipped=skipped,
            failed=failed,
            settings=settings,
        )
    bundle.path = out
    outputs.write_result(
        summary_path(out),
        {
            "bundle": str(out),
            "parts": bundle.manifest["parts"],
            "skipped": skipped,
            "failed": failed,
            "logs": log_entries,
            "table": bundle.rows(),
        },
        args or _args(logs, out, update, format, time_policy, topics, names, random_state),
    )
    return bundle


def _learn_part(learner, before: PartLearned | None, items, random_state: int) -> PartLearned:
    if hasattr(learner, "prepare"):
        if before is None:
            return learner.learn_prepared(items, random_state=random_state)
        return learner.update_prepared(before, items, random_state=random_state)
    if before is None:
        return learner.learn(items, random_state=random_state, progress=None)
    return learner.update(before, items, random_state=random_state, progress=None)


def _read_logs(logs, shard_dir, client, sharded, reader, progress):
    """Each log's header and prepared parts, through map_shards (one shard per log)."""
    shards = keyed([str(p.resolve()) for p in logs], lambda p: Path(p).name)
    results = map_shards(
        read_log_task,
        shards,
        shard_dir,
        client,
        fmt=LOG_CODEC,
        kwargs={"parts": sharded, "reader": reader},
        progress=progress,
        desc="read and label",
    )
    unpacked = [unpack(r) for r in results]
    for log, (head, _) in zip(logs, unpacked):
        head["log"] = str(log)  # as the user named it
    return [h for h, _ in unpacked], [p for _, p in unpacked]


def _direct(learners, logs, heads, reader, per_part, why_not, log_entries) -> None:
    """Parts without ``prepare`` get the drives themselves, opened here (they stay lazy)."""
    direct = [n for n, lr in learners.items() if not hasattr(lr, "prepare")]
    if not direct:
        return
    from learn2drive.io import open_drive

    listed = {e["sha256"] for e in log_entries}
    for path, head in zip(logs, heads):
        if head["failed"] or head["sha256"] not in listed:
            continue
        opts = {**reader, "format": head["format"]}
        drive = open_drive(path, **opts)
        for n in direct:
            why = learners[n].missing(drive)
            if why is None:
                per_part[n].append(drive)
            else:
                why_not[n][head["log"]] = why


def _log_entry(head: dict) -> dict:
    return {
        "log": head["log"],
        "name": head.get("name"),
        "format": head.get("format"),
        "sha256": head.get("sha256"),
        "bytes": head.get("bytes"),
        "streams": head.get("streams", {}),
        "parts": sorted(head.get("prepared", {})),
        "skipped": head.get("skipped", {}),
    }


def _args(logs, out, update, format, time_policy, topics, parts, random_state):
    """The options of a Python call as the CLI would have parsed them, for the summary's header."""
    argv = [*map(str, logs), "--out", str(out)]
    if update is not None:
        argv += ["--update", str(update)]
    if format:
        argv += ["--format", format]
    argv += ["--time-policy", time_policy, "--seed", str(random_state)]
    for topic, stream in (topics or {}).items():
        argv += ["--topic", f"{topic}={stream}"]
    return types.SimpleNamespace(
        argv=["learn", *argv],
        seed=random_state,
        logs=[str(p) for p in logs],
        out=str(out),
        update=None if update is None else str(update),
        format=format,
        time_policy=time_policy,
        topics=dict(topics or {}),
        parts=list(parts),
        python=sys.version.split()[0],
    )
