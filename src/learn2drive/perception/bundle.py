"""The learned perception bundle: one folder, a manifest and each part's files.

::

    bundle/
      manifest.json       format "learn2drive-bundle", format_version, learn2drive version, created,
                          per part: params, metrics, notes, settings and files (name, sha256,
                          bytes); the logs learned from (path, format, content sha256); skipped
                          parts, why
      speed/planner.json  each part's files, written by its learner's ``save_model`` through
      speed/traces.npz    learn2drive.savefile (JSON, or .npz loaded without pickle)
      terrain/...

:func:`write_parts` fills a folder (``learn`` writes it as a temporary beside the target and renames
it when complete, :func:`learn2drive.outputs.atomic_path`). :func:`load_bundle` checks the manifest
(format, a version this learn2drive reads: a newer one is refused saying so) and the sha256 of every
part file before it loads any, so a replaced file (a pickle where an array file was) loads nothing
and is named; then each part's learner loads its own files, which refuse anything that could carry
code.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
from pathlib import Path, PurePosixPath
from typing import Any

from learn2drive import __version__, outputs
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.jsonable import to_jsonable
from learn2drive.perception.part import PartLearned
from learn2drive.perception.registry import LEARNERS, learner_class, make_learner

FORMAT = "learn2drive-bundle"
#: 2: an update trains on the earlier logs' held-out tails too (the terrain part's ``test.npz``
#: holds the newest logs' tails only), and each part's metrics list the logs it learned from.
#: Format 1 is still read (its held-out events are folded in at the next update).
FORMAT_VERSION = 2
MANIFEST = "manifest.json"


@dataclasses.dataclass
class Bundle:
    """A bundle as learned or loaded: each part's learning (its model loaded), the logs it learned
    from, the parts skipped and the logs that failed, with the reasons."""

    path: Path
    parts: dict[str, PartLearned]
    logs: list[dict]
    skipped: dict[str, str]
    failed: dict[str, str]
    manifest: dict
    settings: dict[str, dict] = dataclasses.field(default_factory=dict)

    def rows(self) -> list[dict]:
        """One row per part for the summary table: learned (with its headline) or skipped, why."""
        rows = []
        for name in sorted({*self.parts, *self.skipped}, key=_order):
            if name in self.skipped:
                rows.append({"part": name, "status": "skipped", "result": self.skipped[name]})
                continue
            part = self.parts[name]
            learner = make_learner(name, **self.settings.get(name, {}))
            headline = learner.headline(part) if hasattr(learner, "headline") else ""
            rows.append({"part": name, "status": "learned", "result": headline})
            rows += [{"part": "", "status": "", "result": f"note: {n}"} for n in part.notes]
        return rows


def _order(name: str) -> tuple[int, str]:
    """Parts in the order of :data:`LEARNERS`, others after them."""
    names = list(LEARNERS)
    return (names.index(name) if name in names else len(names), name)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def is_bundle(folder) -> bool:
    """Whether ``folder`` holds a manifest of this format (so that ``--out`` may replace it)."""
    path = Path(folder) / MANIFEST
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def check_target(folder) -> None:
    """Refuse an output that exists and is not a bundle: replacing it would delete someone's
    files."""
    folder = Path(folder)
    if folder.exists() and not (folder.is_dir() and is_bundle(folder)):
        raise ParameterError(
            f"{folder}: exists and is not a learn2drive bundle; give --out a new folder "
            "(or an earlier bundle, which is then replaced)"
        )


def write_parts(
    folder,
    learned: dict[str, tuple[Any, PartLearned]],
    *,
    logs: list[dict],
    skipped: dict[str, str],
    failed: dict[str, str],
    settings: dict[str, dict],
) -> Bundle:
    """Write each part's files (its learner's ``save_model`` into ``folder/<part>``), then the
    manifest, into the existing folder ``folder``."""
    folder = Path(folder)
    parts = {}
    for name, (learner, part) in learned.items():
        sub = folder / name
        sub.mkdir(exist_ok=True)
        names = learner.save_model(part.model, sub) if part.model is not None else []
        files = [
            {
                "name": f"{name}/{f}",
                "sha256": _sha256(sub / f),
                "bytes": (sub / f).stat().st_size,
            }
            for f in names
        ]
        parts[name] = {
            "params": part.params,
            "metrics": part.metrics,
            "notes": list(part.notes),
            "settings": settings.get(name, {}),
            "files": files,
        }
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "learn2drive": __version__,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "parts": parts,
        "skipped": dict(skipped),
        "logs": logs,
        "failed": dict(failed),
    }
    manifest = to_jsonable(manifest)
    outputs.write_json(folder / MANIFEST, manifest)
    return Bundle(
        folder,
        {n: p for n, (_, p) in learned.items()},
        logs,
        dict(skipped),
        dict(failed),
        manifest,
        {n: settings.get(n, {}) for n in learned},
    )


def _manifest(folder: Path) -> dict:
    path = folder / MANIFEST
    if not folder.is_dir():
        raise DataFormatError(folder, "no such bundle folder")
    if not path.is_file():
        raise DataFormatError(folder, f"not a learn2drive bundle: it has no {MANIFEST}")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, f"not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise DataFormatError(
            path, f"not valid JSON ({exc.msg}): truncated or damaged?", where=f"line {exc.lineno}"
        ) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else None
        raise DataFormatError(path, f"not a learn2drive bundle manifest (format {got!r})")
    version = doc.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise DataFormatError(path, f"format_version must be a whole number, got {version!r}")
    if version > FORMAT_VERSION:
        raise DataFormatError(
            path,
            f"bundle format_version {version}, written by learn2drive {doc.get('learn2drive')}; "
            f"this learn2drive ({__version__}) reads format_version {FORMAT_VERSION}: a newer "
            "learn2drive is needed",
        )
    if version < 1:
        raise DataFormatError(path, f"bundle format_version {version} does not exist")
    for key, kind in (("parts", dict), ("skipped", dict), ("logs", list), ("failed", dict)):
        if not isinstance(doc.get(key), kind):
            raise DataFormatError(path, f"{key!r} must be a JSON {kind.__name__}")
    return doc


def _check_files(folder: Path, name: str, entry) -> None:
    """Every file of part ``name`` is where the manifest says, inside the bundle, with its
    digest."""
    where = folder / MANIFEST
    if not isinstance(entry, dict) or not isinstance(entry.get("files"), list):
        raise DataFormatError(where, f"part {name!r} must list its files")
    for f in entry["files"]:
        rel = f.get("name") if isinstance(f, dict) else None
        if not isinstance(rel, str) or not isinstance(f.get("sha256"), str):
            raise DataFormatError(where, f"part {name!r}: a file entry needs a name and a sha256")
        parts = PurePosixPath(rel).parts
        if PurePosixPath(rel).is_absolute() or ".." in parts or not parts or parts[0] != name:
            raise DataFormatError(where, f"part {name!r}: file {rel!r} is outside {name}/")
        path = folder / rel
        if not path.is_file():
            raise DataFormatError(path, "missing: the manifest lists it; nothing was loaded")
        got = _sha256(path)
        if got != f["sha256"]:
            raise DataFormatError(
                path,
                f"sha256 {got[:16]}... is not the manifest's {f['sha256'][:16]}...: the file was "
                "replaced or damaged after the bundle was written; nothing was loaded",
            )


def load_bundle(folder) -> Bundle:
    """Read a bundle: the manifest, the digest of every part file (all before loading any), then
    each part's model through its learner. Anything wrong is a :class:`DataFormatError` naming the
    file; a part whose learner this learn2drive lacks is refused by name."""
    folder = Path(folder)
    doc = _manifest(folder)
    for name, entry in doc["parts"].items():
        _check_files(folder, name, entry)
    parts, settings = {}, {}
    for name, entry in doc["parts"].items():
        cls = learner_class(name) if name in LEARNERS else "not a part this learn2drive knows"
        if isinstance(cls, str):
            raise DataFormatError(folder / MANIFEST, f"part {name!r}: {cls}")
        settings[name] = entry.get("settings") or {}
        if not isinstance(settings[name], dict):
            raise DataFormatError(folder / MANIFEST, f"part {name!r}: settings must be an object")
        try:
            learner = cls(**settings[name])
        except (TypeError, ParameterError) as exc:
            raise DataFormatError(
                folder / MANIFEST, f"part {name!r}: bad settings: {exc}"
            ) from None
        model = learner.load_model(folder / name) if entry["files"] else None
        parts[name] = PartLearned(
            dict(entry.get("params") or {}),
            dict(entry.get("metrics") or {}),
            model,
            [str(n) for n in entry.get("notes") or []],
        )
    return Bundle(folder, parts, doc["logs"], doc["skipped"], doc["failed"], doc, settings)
