"""The heavy stages of the other parts, one Dask task per drive, video (or run of its windows), image
shard or setting.

Each function calls the part's public API inside :func:`~learn2drive.parallel.shards.map_shards` (or
:func:`~learn2drive.parallel.shards.map_shard_batches`), so every shard's result lands in its own file
under ``out_dir`` (a rerun skips finished shards, a lost worker costs only its shard) and
``client=None`` runs the same code serially, giving the same bytes.
The parts are imported inside the functions: this module depends on none of them until used.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import itertools
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
from dask.base import tokenize

from learn2drive import savefile
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.parallel.kmeans import DistributedKMeans
from learn2drive.parallel.shards import Codec, map_shard_batches, map_shards


def shard_keys(names: Sequence[str]) -> list[str]:
    """File-name-safe, unique keys for ``names`` (a repeated name gets ``-2``, ``-3``, ...)."""
    keys, seen = [], {}
    for name in names:
        key = re.sub(r"[^A-Za-z0-9_.\-]+", "_", str(name)).lstrip("._-") or "shard"
        n = seen.get(key, 0) + 1
        seen[key] = n
        keys.append(key if n == 1 else f"{key}-{n}")
    return keys


def _keyed(items, name_of) -> list[tuple[str, object]]:
    if isinstance(items, Mapping):
        return list(items.items())
    items = list(items)
    return list(zip(shard_keys([name_of(x) for x in items]), items))


# -- simulation and terrain labelling: one shard per route --------------------------------------------

def _run_spec(run) -> dict:
    spec = dict(zip(("route", "miles", "seed"), run)) if isinstance(run, (tuple, list)) else dict(run)
    if not {"route", "miles", "seed"} <= set(spec):
        raise ParameterError(f"a run needs route, miles and seed, got {run!r}")
    return spec


def _run_name(spec: dict) -> str:
    return f"{spec['route']}-{float(spec['miles']):g}mi-seed{spec['seed']}"


def simulate_route(spec: dict, *, lasers=None):
    """One simulated drive (:func:`learn2drive.sim.simulate`)."""
    from learn2drive.sim import simulate

    return simulate(spec["route"], spec["miles"], spec["seed"], lasers=lasers)


def _write_drive(drive, path: Path) -> None:
    from learn2drive.io.mcap_writer import write_mcap

    write_mcap(drive, path, overwrite=True)


def _open_drive(path: Path):
    from learn2drive.io import open_drive

    return open_drive(path)


#: A :class:`~learn2drive.io.drive.Drive` as an MCAP file (opened lazily when read back).
DRIVE_MCAP = Codec(".mcap", _write_drive, _open_drive)


def simulate_routes(runs, out_dir, client=None, *, lasers=None, gather: bool = False, progress: bool = False):
    """Simulate many routes, each ``{"route", "miles", "seed"}`` (or a tuple in that order), one MCAP
    file per drive; returns the file paths (``gather=True``: the opened Drives)."""
    specs = [_run_spec(r) for r in runs]
    shards = list(zip(shard_keys([_run_name(s) for s in specs]), specs))
    return map_shards(simulate_route, shards, out_dir, client, fmt=DRIVE_MCAP, kwargs={"lasers": lasers},
                      gather=gather, progress=progress, desc="simulate")


def _write_terrain(data, path: Path) -> None:
    data.save(path)


def _read_terrain(path: Path):
    from learn2drive.terrain.dataset import TerrainDataset

    return TerrainDataset.load(path)


#: A :class:`~learn2drive.terrain.dataset.TerrainDataset` as its own ``.npz``.
TERRAIN_NPZ = Codec(".npz", _write_terrain, _read_terrain)


def label_route(spec: dict, *, lasers: int = 2, config=None):
    """Simulate one route and label its terrain patches (:func:`learn2drive.terrain.experiments.prepare_stretch`)."""
    from learn2drive.terrain.experiments import prepare_stretch
    from learn2drive.terrain.labelling import THESIS_LABELS

    return prepare_stretch(spec["route"], spec["miles"], spec["seed"], lasers=lasers,
                           config=config or THESIS_LABELS).dataset


def label_routes(runs, out_dir, client=None, *, lasers: int = 2, config=None, progress: bool = False) -> list:
    """Labelled terrain patches of many simulated routes, one ``.npz`` per route."""
    specs = [_run_spec(r) for r in runs]
    shards = list(zip(shard_keys([_run_name(s) for s in specs]), specs))
    return map_shards(label_route, shards, out_dir, client, fmt=TERRAIN_NPZ,
                      kwargs={"lasers": lasers, "config": config}, progress=progress, desc="label")


def label_drive_file(path, *, config=None, format=None):
    """Open a logged drive and label its terrain patches (:func:`learn2drive.terrain.labelling.label_drive`)."""
    from learn2drive.io import open_drive
    from learn2drive.terrain.labelling import THESIS_LABELS, label_drive

    return label_drive(open_drive(path, format=format), config or THESIS_LABELS)


def label_drives(paths, out_dir, client=None, *, config=None, format=None, progress: bool = False) -> list:
    """Labelled terrain patches of logged drives (any format the readers know), one ``.npz`` per drive."""
    # folder and name: comma2k19 segments are numbered folders, KITTI drives named ones
    shards = _keyed([str(p) for p in paths] if not isinstance(paths, Mapping) else paths,
                    lambda p: "-".join(Path(p).with_suffix("").parts[-2:]))
    return map_shards(label_drive_file, shards, out_dir, client, fmt=TERRAIN_NPZ,
                      kwargs={"config": config, "format": format}, progress=progress, desc="label")


# -- patch sets: one shard per video, or per window of frames -------------------------------------------

def frame_count(source, *, pattern: str = "*") -> int:
    """Frames in a video file (its container's count) or image folder (matching image files)."""
    import cv2

    from learn2drive.features.patchsets import IMAGE_EXTENSIONS

    source = Path(source)
    if source.is_dir():
        return sum(1 for p in source.glob(pattern) if p.suffix.lower() in IMAGE_EXTENSIONS)
    if not source.is_file():
        raise DataFormatError(source, "no such video file or image folder")
    cap = cv2.VideoCapture(str(source))
    try:
        if not cap.isOpened():
            raise DataFormatError(source, "cannot open as a video")
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()


def patch_sets_window(item: dict, *, params=None, pattern: str = "*"):
    """Patch sets of frames ``[start, stop)`` of one video (:func:`learn2drive.features.patchsets.extract_patch_sets`)."""
    return next(patch_sets_windows([item], params=params, pattern=pattern))


def patch_sets_windows(windows: Sequence[dict], *, params=None, pattern: str = "*") -> Iterator:
    """The patch sets of each of ``windows`` (of one video, in frame order, not overlapping), from one
    pass over the frames: each window's sets are those :func:`patch_sets_window` gives it alone,
    without grabbing the frames before it again for every window."""
    from learn2drive.features.patchsets import TrackerParams, extract_patch_sets, iter_frames, read_mask

    windows = list(windows)
    if not windows:
        return
    for before, after in zip(windows, windows[1:]):
        if not _follows(before, after):
            raise ParameterError(f"windows of one pass must follow each other in one video: {before!r} then {after!r}")
    frames = iter_frames(windows[0]["source"], pattern=pattern, start=windows[0]["start"])
    position = windows[0]["start"]
    for item in windows:
        collections.deque(itertools.islice(frames, item["start"] - position), maxlen=0)  # a finished window between
        stop = item["stop"]
        window = itertools.islice(frames, None if stop is None else stop - item["start"])
        mask = None
        if item.get("mask") is not None:
            first = next(window, None)
            if first is None:
                raise DataFormatError(item["source"], f"no frames in [{item['start']}, {stop})")
            mask = read_mask(item["mask"], first[1].shape)
            window = itertools.chain([first], window)
        yield extract_patch_sets(window, params or TrackerParams(), mask=mask, source=str(item["source"]))
        position = stop


def _follows(before: dict, after: dict) -> bool:
    """Whether window ``after`` comes after window ``before`` in the same video (one pass reads both)."""
    return str(after["source"]) == str(before["source"]) and before["stop"] is not None \
        and after["start"] >= before["stop"]


def _write_patch_sets(sets, path: Path) -> None:
    sets.save(path)


def _read_patch_sets(path: Path):
    from learn2drive.features.patchsets import PatchSets

    return PatchSets.load(path)


#: :class:`~learn2drive.features.patchsets.PatchSets` in their own ``.npz`` layout.
PATCH_SETS_NPZ = Codec(".npz", _write_patch_sets, _read_patch_sets)


def patch_set_shards(videos, *, frames_per_shard: int | None = None, mask=None, pattern: str = "*") -> list:
    """``(key, window)`` shards of ``videos``: whole videos, or windows of ``frames_per_shard`` frames
    (tracks then end at window edges, so each window gives its own sets; a tail shorter than half a
    window joins the last window)."""
    if frames_per_shard is not None and (isinstance(frames_per_shard, bool) or int(frames_per_shard) != frames_per_shard
                                         or frames_per_shard < 2):
        raise ParameterError(f"frames_per_shard must be an integer >= 2, got {frames_per_shard!r}")
    names, items = [], []
    for video in videos:
        video = Path(video)
        if frames_per_shard is None:
            names.append(video.stem)
            items.append({"source": str(video), "start": 0, "stop": None, "mask": mask})
            continue
        n = frame_count(video, pattern=pattern)
        if n < 1:
            raise DataFormatError(video, "no frames")
        starts = list(range(0, n, int(frames_per_shard)))
        if len(starts) > 1 and n - starts[-1] < max(2, int(frames_per_shard) // 2):
            starts.pop()  # a short tail joins the window before it (a 1-frame window has no tracks)
        for start, stop in zip(starts, starts[1:] + [n]):
            names.append(f"{video.stem}-f{start:06d}-{stop:06d}")
            items.append({"source": str(video), "start": start, "stop": stop, "mask": mask})
    return list(zip(shard_keys(names), items))


def window_batches(shards, windows_per_task: int | None = None, client=None) -> list[list[str]]:
    """The keys of :func:`patch_set_shards` in batches of consecutive windows of one video, one
    Dask task each (the video is read once per task, not once per window).

    ``windows_per_task`` None: serially, one batch per video; on a cluster, each video's windows in
    about as many near-equal batches as the cluster has threads per video (so every thread has one),
    and no more (each later batch first grabs the frames before it, and a task per window grabs
    those of all earlier windows)."""
    if windows_per_task is not None and (isinstance(windows_per_task, bool) or int(windows_per_task) != windows_per_task
                                         or windows_per_task < 1):
        raise ParameterError(f"windows_per_task must be a positive integer, got {windows_per_task!r}")
    runs: list[list[str]] = []  # consecutive windows of one video
    last = None
    for key, item in shards:
        if last is None or not _follows(last, item):
            runs.append([])
        runs[-1].append(key)
        last = item
    if windows_per_task is not None:
        size = int(windows_per_task)
        return [run[i:i + size] for run in runs for i in range(0, len(run), size)]
    threads = 1 if client is None else sum(client.nthreads().values())
    batches = []
    for run in runs:
        n = min(len(run), max(1, -(-threads // len(runs))))
        bounds = [round(i * len(run) / n) for i in range(n + 1)]
        batches += [run[a:b] for a, b in zip(bounds, bounds[1:])]
    return batches


def extract_patch_sets(videos, out_dir, client=None, *, params=None, frames_per_shard: int | None = None,
                       windows_per_task: int | None = None, mask=None, pattern: str = "*", gather: bool = True,
                       progress: bool = False) -> list:
    """Patch sets (thesis 4.4) of many videos or image folders, one ``.npz`` per video or window;
    the windows of a video run in :func:`window_batches` (``windows_per_task``), each still
    written, and on a rerun skipped, on its own."""
    shards = patch_set_shards(videos, frames_per_shard=frames_per_shard, mask=mask, pattern=pattern)
    return map_shard_batches(patch_sets_windows, shards, window_batches(shards, windows_per_task, client), out_dir,
                             client, fmt=PATCH_SETS_NPZ, kwargs={"params": params, "pattern": pattern}, gather=gather,
                             progress=progress, desc="patch sets")


# -- camera: descriptors, codebook, coding per image shard -----------------------------------------------

def image_shards(paths, size: int, *, prefix: str = "images") -> list[tuple[str, list[str]]]:
    """``paths`` cut into consecutive shards of ``size`` images, keyed ``<prefix>-000000`` (first index)."""
    if isinstance(size, bool) or int(size) != size or size < 1:
        raise ParameterError(f"shard size must be a positive integer, got {size!r}")
    paths = [str(p) for p in paths]
    return [(f"{prefix}-{s:06d}", paths[s:s + int(size)]) for s in range(0, len(paths), int(size))]


#: The members of a descriptor shard (its descriptor kind, SIFT or RootSIFT, is in the header).
FEATURE_MEMBERS = {"descriptors": savefile.Member("u", (None, 128)), "xy": savefile.Member("f", (None, 2)),
                   "scale": savefile.Member("f", (None,)), "offsets": savefile.Member("iu", (None,))}


def _write_features(feats, path: Path) -> None:
    savefile.write_npz(path, savefile.DESCRIPTOR_SHARD, {"descriptors": feats.descriptors, "xy": feats.xy,
                                                         "scale": feats.scale, "offsets": feats.offsets},
                       meta={"kind": feats.kind})


def read_features(path):
    """A :class:`~learn2drive.camera.descriptors.FeatureSet` written by :func:`extract_descriptors`
    (a versioned learn2drive ``.npz``: :data:`learn2drive.savefile.DESCRIPTOR_SHARD`)."""
    from learn2drive.camera.descriptors import DESCRIPTORS, FeatureSet

    z, meta = savefile.read_npz(path, savefile.DESCRIPTOR_SHARD, FEATURE_MEMBERS)
    n, offsets = len(z["descriptors"]), z["offsets"]
    if not (len(z["xy"]) == len(z["scale"]) == n and len(offsets) and offsets[0] == 0 and offsets[-1] == n
            and (np.diff(offsets.astype(np.int64)) >= 0).all()) or meta.get("kind") not in DESCRIPTORS:
        raise DataFormatError(path, f"descriptor shard arrays disagree ({n} descriptors, {len(z['xy'])} "
                                    f"positions, offsets up to {offsets[-1] if len(offsets) else None}) "
                                    f"or its kind {meta.get('kind')!r} is not one of {DESCRIPTORS}")
    return FeatureSet(z["descriptors"], z["xy"], z["scale"], offsets.astype(np.int64), meta["kind"])


#: A :class:`~learn2drive.camera.descriptors.FeatureSet` as ``.npz``.
FEATURES_NPZ = Codec(".npz", _write_features, read_features)


def describe_images(paths, *, extractor=None):
    """Descriptors of one image shard (:class:`learn2drive.camera.descriptors.DescriptorExtractor`)."""
    from learn2drive.camera.descriptors import DescriptorExtractor

    return (extractor or DescriptorExtractor()).transform(paths)


def extract_descriptors(shards, out_dir, client=None, *, extractor=None, progress: bool = False) -> list[str]:
    """Descriptors of every image shard (``{key: [paths]}`` or :func:`image_shards`), one ``.npz``
    each; returns the file paths, leaving the descriptors on disk for :func:`fit_codebook`."""
    return map_shards(describe_images, shards, out_dir, client, fmt=FEATURES_NPZ, kwargs={"extractor": extractor},
                      gather=False, progress=progress, desc="descriptors")


def float_descriptors(path, *, kind: str | None = None) -> np.ndarray:
    """The unit-norm float descriptors of one shard file (``kind`` overrides SIFT / RootSIFT)."""
    feats = read_features(path)
    return (feats.with_kind(kind) if kind else feats).float_descriptors()


def fit_codebook(feature_files, n_clusters: int, client=None, *, kind: str | None = None, seed: int = 0,
                 max_iter: int = 100, tol: float = 1e-4):
    """A camera :class:`~learn2drive.camera.codebook.Codebook` fitted by :class:`DistributedKMeans` on
    descriptor shard files that stay where they are (read by the workers, never gathered).

    The Codebook's ``cluster_centers_`` (float32), ``inertia_`` and ``n_descriptors_fit_`` are set
    from the distributed fit, so its ``transform`` works unchanged."""
    from learn2drive.camera.codebook import Codebook

    km = DistributedKMeans(n_clusters=int(n_clusters), seed=seed, max_iter=max_iter, tol=tol)
    km.fit([str(Path(f)) for f in feature_files], client=client,
           loader=functools.partial(float_descriptors, kind=kind))
    book = Codebook(n_clusters=int(n_clusters), max_descriptors=None, random_state=seed)
    book.cluster_centers_ = km.cluster_centers_.astype(np.float32)
    book.inertia_ = float(km.inertia_)
    book.n_descriptors_fit_ = int(km.n_samples_)
    return book


def _centres(codebook) -> np.ndarray:
    centres = getattr(codebook, "cluster_centers_", codebook)
    centres = np.asarray(centres, dtype=np.float32)
    if centres.ndim != 2:
        raise ParameterError(f"codebook must be a fitted Codebook or a (K, D) array of centres, got shape {centres.shape}")
    return centres


def encode_shard(paths, *, centres, extractor=None, coder=None) -> dict:
    """Pyramid codes of one image shard: descriptors, then triangle / probabilistic coding (thesis 5.5.2)."""
    from learn2drive.camera.coding import CodebookView, PyramidCoder

    feats = describe_images(paths, extractor=extractor)
    codes = (coder or PyramidCoder()).transform(CodebookView(feats, centres))
    return {"codes": codes, "counts": feats.counts}


def encode_images(shards, codebook, out_dir, client=None, *, extractor=None, coder=None,
                  progress: bool = False) -> list[dict]:
    """Image vectors of every image shard against ``codebook`` (a fitted Codebook or its centres),
    one ``.npz`` per shard with ``codes`` (n_images, K * cells) and ``counts`` (descriptors per image)."""
    return map_shards(encode_shard, shards, out_dir, client,
                      kwargs={"centres": _centres(codebook), "extractor": extractor, "coder": coder},
                      progress=progress, desc="encode")


# -- descriptor parameter search: one task per setting -------------------------------------------------

def score_one(setting: dict, *, feature: str, data) -> dict:
    """The objective (eq. 4.2) of one setting (:func:`learn2drive.features.objective.score_setting`)."""
    from learn2drive.features.objective import score_setting

    return {"params": setting, "score": float(score_setting(feature, setting, data))}


def score_settings(feature: str, settings: Sequence[dict], data, out_dir, client=None, *,
                   progress: bool = False) -> list[dict]:
    """Score explicit settings, one task and one ``.json`` per setting (keyed by the setting's hash),
    so an interrupted grid resumes where it stopped."""
    settings = [dict(s) for s in settings]
    keys = [f"{feature}-{i:05d}-{tokenize(sorted(s.items(), key=str))[:12]}" for i, s in enumerate(settings)]
    return map_shards(score_one, list(zip(keys, settings)), out_dir, client, fmt="json",
                      kwargs={"feature": feature, "data": data}, progress=progress, desc="settings")


def search_descriptor_params(feature: str, data, client=None, **search_options):
    """:func:`learn2drive.features.search.search` with every step's settings scored as Dask tasks
    (joblib's Dask backend: one task per setting, ``data`` sent to the workers once per step)."""
    from learn2drive.features.search import search

    if client is None:
        return search(feature, data, **{"n_jobs": 1, **search_options})
    import joblib

    with client.as_current(), joblib.parallel_config(backend="dask"):
        return search(feature, data, **{"n_jobs": -1, **search_options})


# -- training-size sweeps: one task per (size, trial) ---------------------------------------------------

@dataclasses.dataclass
class SweepResult:
    """Test accuracy for each training size (rows) and trial (columns)."""

    sizes: np.ndarray
    accuracy: np.ndarray
    per_class: bool

    @property
    def mean(self) -> np.ndarray:
        return self.accuracy.mean(axis=1)

    @property
    def std(self) -> np.ndarray:
        return self.accuracy.std(axis=1)

    def table(self) -> list[dict]:
        return [{"size": int(n), "mean": float(m), "std": float(s), "trials": self.accuracy.shape[1]}
                for n, m, s in zip(self.sizes, self.mean, self.std)]


def train_and_score(job: dict, *, estimator, X, y, X_test, y_test, per_class: bool) -> dict:
    """Fit a clone of ``estimator`` on a seeded draw of ``job['size']`` examples (per class, or in all)
    and return its test accuracy."""
    from sklearn.base import clone

    rng = np.random.default_rng(job["seed"])
    if per_class:
        idx = np.concatenate([rng.choice(np.flatnonzero(y == c), job["size"], replace=False) for c in np.unique(y)])
    else:
        idx = rng.choice(len(y), job["size"], replace=False)
    model = clone(estimator).fit(X[np.sort(idx)], y[np.sort(idx)])
    return {"size": job["size"], "trial": job["trial"], "accuracy": float(np.mean(model.predict(X_test) == y_test))}


def training_size_sweep(estimator, X, y, X_test, y_test, sizes: Sequence[int], out_dir, client=None, *,
                        trials: int = 10, seed: int = 0, per_class: bool = True,
                        progress: bool = False) -> SweepResult:
    """Accuracy against training-set size (thesis fig. 5.7, table 4.x): ``trials`` seeded draws per
    size, each fitted and scored as its own task; the data go to the workers once."""
    y = np.asarray(y)
    sizes = [int(n) for n in sizes]
    if not sizes or min(sizes) < 1 or int(trials) < 1:
        raise ParameterError("sizes must be positive and trials >= 1")
    available = min(np.bincount(np.unique(y, return_inverse=True)[1])) if per_class else len(y)
    if max(sizes) > available:
        raise ParameterError(f"training size {max(sizes)} exceeds the {available} examples available"
                             + (" in the smallest class" if per_class else ""))
    jobs = [(f"n{n:07d}-t{t:03d}", {"size": n, "trial": t, "seed": [int(seed), n, t]})
            for n in sizes for t in range(int(trials))]
    out = map_shards(train_and_score, jobs, out_dir, client, fmt="json",
                     kwargs={"estimator": estimator, "X": X, "y": y, "X_test": X_test, "y_test": np.asarray(y_test),
                             "per_class": per_class}, progress=progress, desc="sweep")
    acc = np.array([r["accuracy"] for r in out]).reshape(len(sizes), int(trials))
    return SweepResult(np.array(sizes), acc, per_class)
