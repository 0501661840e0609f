"""One way in: :func:`open_drive` finds the reader for a path and returns a :class:`Drive`.

Each reader module offers ``detect(path) -> bool`` and ``read(path, *, time_policy, **options)``.
The registry names them lazily, so that opening a CSV never imports the ROS stack.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

from learn2drive.errors import DataFormatError
from learn2drive.io.drive import Drive

#: format name -> reader module. Order matters: the first whose ``detect`` says yes reads the path.
READERS: dict[str, str] = {
    "mcap": "learn2drive.io.ros",
    "rosbag": "learn2drive.io.ros",
    "kitti_raw": "learn2drive.io.kitti",
    "kitti_object": "learn2drive.io.kitti",
    "comma2k19": "learn2drive.io.comma2k19",
    "nuscenes_sweep": "learn2drive.io.nuscenes",
    "phone_csv": "learn2drive.io.phone_csv",
    "gonzalez2017": "learn2drive.io.gonzalez",
}


def _module(fmt: str):
    return importlib.import_module(READERS[fmt])


def detect_format(path) -> str:
    """The name of the format of ``path``, or :class:`DataFormatError` listing what is supported."""
    path = Path(path)
    if not path.exists():
        raise DataFormatError(path, "no such file or directory")
    for fmt in READERS:
        if _module(fmt).detect(path, fmt):
            return fmt
    raise DataFormatError(path, "not a log learn2drive can read; supported: " + ", ".join(READERS))


def open_drive(path, *, format: str | None = None, time_policy: str = "raise", **options) -> Drive:
    """Read any supported log into a :class:`Drive`.

    ``format`` skips detection (one of :data:`READERS`); ``time_policy`` is one of
    :data:`learn2drive.io.drive.TIME_POLICIES`; further options go to the reader (for ROS logs:
    ``topics``, a topic-to-stream mapping).
    """
    path = Path(path)
    fmt = format or detect_format(path)
    if fmt not in READERS:
        raise DataFormatError(path, f"unknown format {fmt!r}; supported: " + ", ".join(READERS))
    return _module(fmt).read(path, fmt, time_policy=time_policy, **options)


def shared_data_root() -> Path:
    """Where the real sample data lives: ``$LEARN2DRIVE_DATA``, else ``../shared/data`` from the
    project root (or from the working directory)."""
    env = os.environ.get("LEARN2DRIVE_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
    return here.resolve() if here.exists() else (Path.cwd() / ".." / "shared" / "data").resolve()
