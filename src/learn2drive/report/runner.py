"""Run the registered experiments with resume, and write the report.

Each finished experiment leaves ``out/<name>/result.json`` (written to a temporary file, then
``os.replace``-d, so a killed run never leaves half a result) holding its parameters, seed, data,
duration, machine and outcome. A rerun skips every experiment whose ``result.json`` exists with the
same key (parameters, seed, quick, data); anything else runs again. An experiment that raises is
reported as failed with its error and is retried on the next run.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib
import inspect
import json
import os
import platform
import shutil
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from learn2drive import __version__
from learn2drive.errors import ParameterError
from learn2drive.report.registry import Experiment, resolve_need, select

RESULT = "result.json"
REPORT_JSON = "report.json"
REPORT_HTML = "report.html"
HEARTBEAT_S = 20.0  # how often a long experiment says it is still running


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


def write_json_atomic(path: Path, obj) -> None:
    """Write ``obj`` as JSON to ``path`` so that readers only ever see a whole file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=2, allow_nan=False)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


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
    return {"params": exp.params(quick), "seed": int(seed), "quick": bool(quick), "data": used,
            "code": code_fingerprint(exp)}


def load_result(folder: Path) -> dict | None:
    """The finished result in ``folder``, or None when absent or unreadable (then it is redone)."""
    try:
        with open(folder / RESULT, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


class Progress:
    """One line per step on a stream (stderr by default), with a heartbeat for long steps and the
    running experiment's own stages (see :func:`stage`), at most one line per ``heartbeat`` seconds."""

    def __init__(self, stream=None, heartbeat: float = HEARTBEAT_S):
        self.stream = stream if stream is not None else sys.stderr
        self.heartbeat = heartbeat
        self._last_stage = 0.0

    def say(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def stage(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_stage >= self.heartbeat:
            self._last_stage = now
            self.say(f"    ... {text}")

    def running(self, label: str) -> Callable[[], None]:
        """Start a heartbeat for ``label``; call the returned function to stop it."""
        stop = threading.Event()
        t0 = time.monotonic()

        def beat():
            while not stop.wait(self.heartbeat):
                self.say(f"    ... {label} still running ({time.monotonic() - t0:.0f} s)")

        thread = threading.Thread(target=beat, daemon=True)
        thread.start()
        return stop.set


_ACTIVE: list[Progress] = []


def stage(text: str) -> None:
    """Called by experiments as they advance (e.g. "simulating 40 %"); shown, throttled, by the
    running :class:`Progress`; a no-op outside a run."""
    if _ACTIVE:
        _ACTIVE[-1].stage(text)


def fraction_stage(what: str):
    """A ``progress(fraction, stage)`` callback (the simulator's and the terrain part's form)."""
    return lambda fraction, name="": stage(f"{what}: {name} {100 * fraction:.0f} %")


def count_stage(what: str):
    """A ``progress(done, total)`` callback (the camera part's form)."""
    return lambda done, total, *_: stage(f"{what}: {done}/{total}")


class OutputLock:
    """One reproduce at a time per output folder: ``out/.lock`` holds the owner's pid; a lock whose
    process is gone (a killed run) is taken over."""

    def __init__(self, out: Path):
        self.path = Path(out) / ".lock"

    def __enter__(self):
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and _alive(pid):
                    raise ParameterError(f"{self.path.parent} is in use by another reproduce (pid {pid}); "
                                         "use another --out or wait") from None
                self.path.unlink(missing_ok=True)  # left by a killed run
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            return self
        raise ParameterError(f"could not lock {self.path}")

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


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
        if not (folder / path).is_file():
            raise ParameterError(f"{exp.name}: figure {path} was not written")
    result = {
        "name": exp.name, "title": exp.title, "thesis": exp.thesis, "thesis_data": exp.thesis_data, "key": key,
        "references": {k: {"label": r.label, "value": r.value, "unit": r.unit, "where": r.where}
                       for k, r in exp.references.items()},
        "outcome": outcome.as_dict(), "started_utc": started.isoformat(timespec="seconds"),
        "duration_s": duration, "cpu_s": cpu, "load_average": [load0, os.getloadavg()[0]], "machine": machine(),
    }
    write_json_atomic(folder / RESULT, result)
    return result


def reproduce(data: Path | None, out: Path, *, seed: int = 1, quick: bool = False, only: list[str] | None = None,
              experiments: list[Experiment] | None = None, progress: Progress | None = None,
              title: str = "learn2drive: the thesis, reproduced", run: bool = True) -> dict:
    """Run every selected experiment the data supports (resuming), write ``report.json`` and
    ``report.html`` in ``out`` and return the report as a dict.

    ``only``: glob patterns over the registry's names; ``experiments``: run these instead of the
    registry's (tests, embedding). ``run=False`` runs nothing: the report is assembled from the
    results already in ``out``, those made with other parameters or code marked as such.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    data = None if data is None else Path(data)
    if data is not None and not data.exists():
        raise ParameterError(f"data folder {data} does not exist")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with OutputLock(out):
        return _reproduce(data, out, seed, quick, only, experiments, progress or Progress(), title, run)


def _reproduce(data, out, seed, quick, only, experiments, progress, title, run) -> dict:
    from learn2drive.report.html import write_html

    chosen = select(only) if experiments is None else list(experiments)
    t_start = time.perf_counter()
    where = "the simulator alone" if data is None else str(data)
    progress.say(f"learn2drive reproduce: {len(chosen)} experiment(s) on {where}, seed {seed}"
                 f"{', quick settings' if quick else ''}; output in {out}")
    entries = [{"name": exp.name, "title": exp.title, "thesis": exp.thesis, "thesis_data": exp.thesis_data,
                "part": exp.part, "needs": list(exp.needs), "status": "pending",
                "reason": "not run yet: the run stopped before it", "result": None} for exp in chosen]

    def write(final: bool) -> dict:
        report = {
            "title": title, "generated_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "data_root": None if data is None else str(data.resolve()), "seed": seed, "quick": quick,
            "command": " ".join(sys.argv) if sys.argv else "", "machine": machine(),
            "wall_s": time.perf_counter() - t_start, "complete": final, "experiments": entries,
        }
        write_json_atomic(out / REPORT_JSON, report)
        write_html(report, out, out / REPORT_HTML)
        return report

    for i, (exp, entry) in enumerate(zip(chosen, entries), 1):
        head = f"[{i}/{len(chosen)}] {exp.name}"
        reason = exp.unsupported(data)
        if reason:
            entry.update(status="unsupported", reason=reason)
            progress.say(f"{head}: not produced: {reason}")
            continue
        key = run_key(exp, data, seed, quick)
        previous = load_result(out / exp.name)
        whole = previous is not None and all((out / exp.name / f).is_file() for f, _ in previous["outcome"]["figures"])
        if whole and previous.get("key") == key:
            entry.update(status="resumed", reason=None, result=previous)
            progress.say(f"{head}: already done ({previous['duration_s']:.1f} s earlier), kept")
            continue
        if not run:
            if previous is not None:
                differ = sorted(k for k in key if previous.get("key", {}).get(k) != key[k])
                entry.update(status="resumed", result=previous,
                             reason=f"kept from an earlier run whose {', '.join(differ)} differ from now")
                progress.say(f"{head}: kept, made with other {', '.join(differ)}")
            else:
                entry.update(reason=f"no finished result in {out} when this report was assembled (report only: "
                                    "not run yet, or still running)")
                progress.say(f"{head}: no finished result")
            continue
        progress.say(f"{head}: running ({exp.title})")
        stop = progress.running(exp.name)
        _ACTIVE.append(progress)
        try:
            result = run_one(exp, data, out, seed, quick)
        except Exception as exc:  # one part's failure must not lose the others' results
            entry.update(status="failed", reason=f"{type(exc).__name__}: {exc}",
                         traceback=traceback.format_exc(limit=8))
            progress.say(f"{head}: FAILED: {type(exc).__name__}: {exc}")
        else:
            entry.update(status="done", reason=None, result=result)
            progress.say(f"{head}: done in {result['duration_s']:.1f} s")
        finally:
            stop()
            _ACTIVE.pop()
        write(final=False)  # an interrupted run still leaves a report of what it finished
    report = write(final=True)
    counts = {s: sum(e["status"] == s for e in entries) for s in ("done", "resumed", "unsupported", "failed")}
    progress.say("summary: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n)
                 + f"; {report['wall_s']:.1f} s")
    return report
