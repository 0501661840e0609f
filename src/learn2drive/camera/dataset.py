"""The labelled crop folders (train: laser-derived KITTI cars + Extras; test: hand-labelled GTI) and
a descriptor cache so repeated experiments do not re-extract.

The cache lives in ``$LEARN2DRIVE_CACHE/camera`` (:func:`learn2drive.cache.cache_dir`, default
``~/.cache/learn2drive/camera``), never in the repository: it is derived from licensed data. Its key
covers the file names, a digest of their bytes and the extractor's parameters, so a changed image or
setting is never served stale.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np
from sklearn.base import clone

from learn2drive import outputs
from learn2drive.cache import cache_dir as part_cache_dir
from learn2drive.camera.descriptors import DescriptorExtractor, FeatureSet
from learn2drive.errors import DataFormatError, ParameterError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
#: Class folder names -> label (1 = car).
CLASS_DIRS = {"vehicles": 1, "non-vehicles": 0}


@dataclasses.dataclass
class CropSet:
    """Image paths with labels (1 car, 0 non-car) and the source folder of each (e.g.
    ``GTI_Far``)."""

    paths: list[Path]
    labels: np.ndarray
    groups: np.ndarray

    def __len__(self) -> int:
        return len(self.paths)

    def subset(self, idx) -> CropSet:
        idx = np.asarray(idx, dtype=np.int64)
        return CropSet([self.paths[i] for i in idx], self.labels[idx], self.groups[idx])


def vehicles_root(data_root) -> Path:
    return Path(data_root) / "images" / "vehicles"


def load_crops(folder) -> CropSet:
    """All crops under ``folder`` laid out as ``vehicles/<source>/*.png`` and
    ``non-vehicles/<source>/*.png`` (the layout of ``images/vehicles/train`` and ``.../test``),
    sorted by name within each source so that consecutive video frames stay in order. A class with
    no images is an error, naming the folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataFormatError(folder, "no such folder of crops")
    paths, labels, groups = [], [], []
    for cls, label in CLASS_DIRS.items():
        cdir = folder / cls
        found = (
            sorted(p for p in cdir.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
            if cdir.is_dir()
            else []
        )
        if not found:
            raise DataFormatError(
                cdir, f"no {cls} images: both classes need examples ({', '.join(CLASS_DIRS)})"
            )
        for p in found:
            paths.append(p)
            labels.append(label)
            groups.append(p.parent.name)
    return CropSet(paths, np.array(labels, np.int64), np.array(groups))


def cache_dir() -> Path:
    """The camera part's cache folder."""
    return part_cache_dir("camera")


#: Extractor settings that do not change a window's descriptors (the kind: SIFT and RootSIFT share
#: the stored values; the training-set switches and the process count).
_NOT_IN_KEY = {"descriptor", "train_mirror", "train_augment_seed", "train_reframe_seed", "n_jobs"}


def _key(paths, extractor: DescriptorExtractor) -> str:
    """Cache key: the files (name and a digest of the bytes, in order) and the extractor's settings.
    The bytes, not the modification times, so a data folder copied or unpacked again (same images,
    new mtimes) keeps its cache; reading ~15,000 small crops for the digest takes well under a
    second. Switches that are off (None / False) are left out, so adding an optional setting keeps
    existing caches valid."""
    h = hashlib.sha256(
        b"upright grid"
    )  # dense keypoints at angle 0 since this tag (older entries: -1)
    h.update(
        json.dumps(
            {
                k: [float(x) for x in v] if isinstance(v, (tuple, list)) else v
                for k, v in sorted(extractor.get_params().items())
                if k not in _NOT_IN_KEY and v is not None and v is not False
            },
            sort_keys=True,
        ).encode()
    )
    for p in paths:
        p = Path(p)  # a missing file is left to the extractor, which names it in its error
        digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "missing"
        h.update(f"{p.parent.name}/{p.name}\0{digest}\n".encode())
    return h.hexdigest()[:24]


def extract_cached(
    paths,
    extractor: DescriptorExtractor,
    *,
    cache: Path | None = None,
    progress=None,
    n_jobs: int = 1,
    use_cache: bool = True,
) -> FeatureSet:
    """Descriptors of ``paths``, from the cache when present. SIFT and RootSIFT share one cache
    entry (RootSIFT is computed from the stored SIFT values). ``progress``: optional callable(done,
    total); ``n_jobs`` processes extract blocks of 500 images in parallel (joblib)."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise ParameterError("no images to extract descriptors from")
    cache = cache_dir() if cache is None else Path(cache)
    file = cache / f"desc-{_key(paths, extractor)}.npz"
    if use_cache and file.is_file():
        try:
            with np.load(file, allow_pickle=False) as z:
                return FeatureSet(
                    z["descriptors"], z["xy"], z["scale"], z["offsets"], extractor.descriptor
                )
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # a damaged entry (say, from before cache writes were atomic) is computed again
    extractor = clone(extractor).set_params(n_jobs=1)  # the blocks below are the parallel ones
    step = 500
    blocks = [paths[s : s + step] for s in range(0, len(paths), step)]
    if n_jobs == 1:
        parts = []
        for i, block in enumerate(blocks):
            parts.append(extractor.transform(block))
            if progress is not None:
                progress(min(len(paths), (i + 1) * step), len(paths))
    else:
        from joblib import Parallel, delayed

        parts = Parallel(n_jobs=n_jobs)(delayed(extractor.transform)(b) for b in blocks)
    feats = FeatureSet.concatenate(parts)
    if not use_cache:
        return feats
    outputs.savez(
        file, descriptors=feats.descriptors, xy=feats.xy, scale=feats.scale, offsets=feats.offsets
    )
    return feats
