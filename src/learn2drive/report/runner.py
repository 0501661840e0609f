"""Run the registered experiments with resume, and write the report.

Each finished experiment leaves ``out/<name>/result.json`` holding its parameters, seed, data,
duration, machine and outcome. Every file is written through :mod:`learn2drive.outputs` (a temporary
beside it, renamed when whole), so a killed run never leaves half a file that a rerun could take as
done. A rerun keeps every experiment whose ``result.json`` has the same key (parameters, seed,
quick, data, code) and whose figures are whole PNGs; anything else runs again. An experiment that
raises is reported as failed with its error and is retried on the next run.

A run of some experiments only (``only``) merges into the folder's report: the others keep what
their ``result.json`` folders (or, for a failure, the earlier ``report.json``) say.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import hashlib
import importlib
import inspect
import json
import logging
import os
import platform
import shutil
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from learn2drive import __version__, outputs
from learn2drive.errors import ParameterError
from learn2drive.report.html import write_html
from learn2drive.report.registry import Experiment, match, resolve_need
from learn2drive.report.results import RESULT, figure_problem, load_result

REPORT_JSON = "report.json"
REPORT_HTML = "report.html"
HEARTBEAT_S = 20.0  # how often a long experiment is said to be still running

log = logging.getLogger(__name__)


def machine() -> dict:
    """Which machine ran it: enough to compare durations."""
    return {
        "node": platform.node(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "learn2drive": __version__,
    }


def code_fingerprint(exp: Experiment) -> str:
    """SHA-256 of the Python sources the experiment runs: its wiring module and every package of
    the part modules it calls, so that changed code is rerun and unchanged code is not."""
    files = {Path(inspect.getsourcefile(exp.run))}
    for spec in exp.modules:
        module = importlib.import_module(spec.partition(":")[0])
        files.update(Path(module.__file__).parent.glob("*.py"))
    digest = hashlib.sha256()
    for path in sorted(files):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def run_key(exp: Experiment, data: Path | None, seed: int, quick: bool) -> dict:
    """What a finished result must match to be reused: parameters, seed, data and code."""
    used = {n: str(resolve_need(data, n).resolve()) for n in exp.needs} if data is not None else {}
    return {
        "params": exp.params(quick),
        "seed": int(seed),
        "quick": bool(quick),
        "data": used,
        "code": code_fingerprint(exp),
    }


def _figures_problem(folder: Path, result: dict) -> str | None:
    """The first problem of ``result``'s figures in ``folder``, as a phrase, or None."""
    for name, _ in result["outcome"]["figures"]:
        problem = figure_problem(folder, name)
        if problem:
            return f"figure {name} {problem}"
    return None


class OutputLock:
    """One reproduce at a time per output folder: ``out/.lock`` is held with ``flock`` for the whole
    run and holds the owner's pid (for the message). The kernel drops the lock when its process
    ends, however it ends, so a killed run's lock is free for the next run, and of runs started at
    once over it exactly one gets it: there is no stale lock to take over, hence no race in taking
    it."""

    def __init__(self, out: Path):
        self.path = Path(out) / ".lock"
        self._fd: int | None = None

    def __enter__(self):
        while True:
            fd = os.open(self.path, os.O_CREAT | os.O_RDWR | os.O_NOFOLLOW, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
                os.close(fd)
                owner = f" (pid {pid})" if pid.isdigit() else ""
                raise ParameterError(
                    f"{self.path.parent} is in use by another reproduce{owner}; "
                    "use another --out or wait"
                ) from None
            # the owner before us removes the file as it finishes: hold the file that is there now
            try:
                current = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                current = False
            if current:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode("ascii"), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)  # while still holding it (see __enter__)
        os.close(self._fd)
        self._fd = None


def run_one(exp: Experiment, data: Path | None, out: Path, seed: int, quick: bool) -> dict:
    """Run ``exp`` now and write its ``result.json``; returns what was written."""
    folder = out / exp.name
    if folder.exists():
        shutil.rmtree(folder)  # a stale or half-finished attempt: start clean
    folder.mkdir(parents=True)
    key = run_key(exp, data, seed, quick)
    started = _dt.datetime.now(_dt.timezone.utc)
    load0 = os.getloadavg()[0]
    t0, cpu0 = time.perf_counter(), time.process_time()
    outcome = exp.run(data, folder, seed, quick)
    duration, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    for path, _ in outcome.figures:
        problem = figure_problem(folder, path)
        if problem:
            raise ParameterError(f"{exp.name}: figure {path} {problem}")
    result = {
        "name": exp.name,
        "title": exp.title,
        "thesis": exp.thesis,
        "thesis_data": exp.thesis_data,
        "key": key,
        "references": {
            k: {"label": r.label, "value": r.value, "unit": r.unit, "where": r.where}
            for k, r in exp.references.items()
        },
        "outcome": outcome.as_dict(),
        "started_utc": started.isoformat(timespec="seconds"),
        "duration_s": duration,
        "cpu_s": cpu,
        "load_average": [load0, os.getloadavg()[0]],
        "machine": machine(),
    }
    outputs.write_json(folder / RESULT, result)
    return result


def reproduce(
    data: Path | None,
    out: Path,
    *,
    seed: int = 1,
    quick: bool = False,
    only: list[str] | None = None,
    experiments: list[Experiment] | None = None,
    title: str = "learn2drive: the thesis, reproduced",
    run: bool = True,
) -> dict:
    """Run every selected experiment the data supports (resuming), write ``report.json`` and
    ``report.html`` in ``out`` and return the report as a dict. Each step is logged (one info line),
    a long experiment every :data:`HEARTBEAT_S` seconds.

    ``experiments``: the experiments of the report (default: the registry's; tests, embedding);
    ``only``: glob patterns over their names, to run these alone: the report still covers every
    experiment, the others as ``out`` holds them (see :func:`_kept_entry`). ``run=False`` runs
    nothing: the report is assembled from the results already in ``out``, those made with other
    parameters or code marked as such. ``report["selected"]`` names the experiments this call ran
    (or would have run), so that a caller can tell this run's failures from earlier ones.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    data = None if data is None else Path(data)
    if data is not None and not data.exists():
        raise ParameterError(f"data folder {data} does not exist")
    if experiments is None:
        # heavy (the experiment modules import matplotlib), and not needed when experiments are
        # given
        from learn2drive.report.experiments import select

        experiments = select(None)
    universe = list(experiments)
    chosen = match(only, universe)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with OutputLock(out):
        return _reproduce(data, out, seed, quick, universe, chosen, title, run)


def _entry(exp: Experiment, status: str, reason: str | None, result: dict | None = None) -> dict:
    return {
        "name": exp.name,
        "title": exp.title,
        "thesis": exp.thesis,
        "thesis_data": exp.thesis_data,
        "part": exp.part,
        "needs": list(exp.needs),
        "status": status,
        "reason": reason,
        "result": result,
    }


def _earlier_report(out: Path) -> dict:
    """The entries of the report already in ``out``, by name ({} when there is none or it is
    damaged: it is ours, and is rewritten whole)."""
    try:
        with open(out / REPORT_JSON, encoding="utf-8") as fh:
            entries = json.load(fh)["experiments"]
        return {
            e["name"]: e for e in entries if isinstance(e, dict) and isinstance(e.get("name"), str)
        }
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def _differ(previous: dict, key: dict) -> list[str]:
    return sorted(k for k in key if previous.get("key", {}).get(k) != key[k])


def _kept_entry(exp: Experiment, data, out: Path, seed: int, quick: bool, earlier: dict) -> dict:
    """The entry of an experiment this run does not run (not selected by ``only``): its finished
    result in ``out`` when whole (marked when made with other parameters, code or data, also data
    this run does not have), else why this run could not make it, else its earlier failure from
    ``report.json``, else pending."""
    reason = exp.unsupported(data, quick)
    folder = out / exp.name
    outputs.remove_stale_temporaries(folder)  # of a run killed in it
    previous = load_result(folder)
    if previous is not None and _figures_problem(folder, previous) is None:
        if reason:
            return _entry(
                exp,
                "resumed",
                f"kept from an earlier run; this one could not have made it: {reason}",
                previous,
            )
        differ = _differ(previous, run_key(exp, data, seed, quick))
        return _entry(
            exp,
            "resumed",
            None
            if not differ
            else f"kept from an earlier run whose {', '.join(differ)} differ from now",
            previous,
        )
    if reason:
        return _entry(exp, "unsupported", reason)
    before = earlier.get(exp.name, {})
    if before.get("status") == "failed" and isinstance(before.get("reason"), str):
        entry = _entry(
            exp,
            "failed",
            before["reason"]
            if before["reason"].startswith("in an earlier run")
            else f"in an earlier run (not selected in this one): {before['reason']}",
        )
        if isinstance(before.get("traceback"), str):
            entry["traceback"] = before["traceback"]
        return entry
    return _entry(exp, "pending", f"not selected in this run, and no finished result in {out}")


def _heartbeat(label: str) -> Callable[[], None]:
    """Say every :data:`HEARTBEAT_S` seconds that ``label`` is still running; call the returned
    function to stop."""
    stop = threading.Event()
    t0 = time.monotonic()

    def beat():
        while not stop.wait(HEARTBEAT_S):
            log.info("    ... %s still running (%.0f s)", label, time.monotonic() - t0)

    threading.Thread(target=beat, daemon=True).start()
    return stop.set


def _reproduce(data, out, seed, quick, universe, chosen, title, run) -> dict:
    t_start = time.perf_counter()
    outputs.remove_stale_temporaries(out)  # of a killed run: report.json / report.html halves
    where = "the simulator alone" if data is None else str(data)
    partial = (
        f" (of {len(universe)}; the others as {out} holds them)"
        if len(chosen) < len(universe)
        else ""
    )
    log.info(
        f"learn2drive reproduce: {len(chosen)} experiment(s){partial} on {where}, seed {seed}"
        f"{', quick settings' if quick else ''}; output in {out}"
    )
    selected = {exp.name for exp in chosen}
    earlier = _earlier_report(out) if partial else {}
    entries = [
        _entry(exp, "pending", "not run yet: the run stopped before it")
        if exp.name in selected
        else _kept_entry(exp, data, out, seed, quick, earlier)
        for exp in universe
    ]
    by_name = {e["name"]: e for e in entries}

    def write(final: bool) -> dict:
        report = {
            "title": title,
            "generated_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "data_root": None if data is None else str(data.resolve()),
            "seed": seed,
            "quick": quick,
            "command": " ".join(sys.argv) if sys.argv else "",
            "machine": machine(),
            "wall_s": time.perf_counter() - t_start,
            "complete": final,
            "selected": [exp.name for exp in chosen],
            "experiments": entries,
        }
        outputs.write_json(out / REPORT_JSON, report)
        write_html(report, out, out / REPORT_HTML)
        return report

    for i, exp in enumerate(chosen, 1):
        entry = by_name[exp.name]
        head = f"[{i}/{len(chosen)}] {exp.name}"
        reason = exp.unsupported(data, quick)
        if reason:
            entry.update(status="unsupported", reason=reason)
            log.info(f"{head}: not produced: {reason}")
            continue
        key = run_key(exp, data, seed, quick)
        folder = out / exp.name
        previous = load_result(folder)
        damaged = None if previous is None else _figures_problem(folder, previous)
        if previous is not None and damaged is None and previous["key"] == key:
            outputs.remove_stale_temporaries(folder)
            entry.update(status="resumed", reason=None, result=previous)
            log.info(f"{head}: already done ({previous['duration_s']:.1f} s earlier), kept")
            continue
        if not run:
            if previous is not None and damaged is None:
                differ = _differ(previous, key)
                entry.update(
                    status="resumed",
                    result=previous,
                    reason=f"kept from an earlier run whose {', '.join(differ)} differ from now",
                )
                log.info(f"{head}: kept, made with other {', '.join(differ)}")
            else:
                also = f"; {damaged}" if damaged else ""
                entry.update(
                    reason=f"no finished result in {out} when this report was assembled (report "
                    f"only: not run yet, or still running{also})"
                )
                log.info(f"{head}: no finished result{': ' + damaged if damaged else ''}")
            continue
        log.info(f"{head}: {damaged + ', ' if damaged else ''}running ({exp.title})")
        stop = _heartbeat(exp.name)
        try:
            result = run_one(exp, data, out, seed, quick)
        except Exception as exc:  # one part's failure must not lose the others' results
            entry.update(
                status="failed",
                reason=f"{type(exc).__name__}: {exc}",
                traceback=traceback.format_exc(limit=8),
            )
            log.info(f"{head}: FAILED: {type(exc).__name__}: {exc}")
        else:
            entry.update(status="done", reason=None, result=result)
            log.info(f"{head}: done in {result['duration_s']:.1f} s")
        finally:
            stop()
        write(final=False)  # an interrupted run still leaves a report of what it finished
    report = write(final=True)
    mine = [by_name[exp.name] for exp in chosen]
    counts = {
        s: sum(e["status"] == s for e in mine) for s in ("done", "resumed", "unsupported", "failed")
    }
    log.info(
        "summary: "
        + ", ".join(f"{n} {s}" for s, n in counts.items() if n)
        + f"; {report['wall_s']:.1f} s"
    )
    return report


def failed_in_run(report: dict) -> list[str]:
    """The experiments that failed in the run that made ``report`` (not earlier failures it
    keeps)."""
    ran = set(report.get("selected") or (e["name"] for e in report["experiments"]))
    return [
        e["name"] for e in report["experiments"] if e["status"] == "failed" and e["name"] in ran
    ]
