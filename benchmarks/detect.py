"""Car detections of ``learn2drive run`` on the shared KITTI object frames and nuScenes sweep,
scored against the frames' labelled boxes (precision / recall at IoU 0.5, PASCAL VOC matching).

Both logs are written as MCAP (``write_mcap``, CameraInfo and calibration included), a bundle is
learned on them with ``learn2drive learn --parts camera`` (or ``--bundle``), then ``learn2drive
run`` writes the annotated MCAP, whose ``vision_msgs/Detection2DArray`` messages are read back and
matched to the labelled boxes of each image: KITTI ``label_2`` boxes of class Car, nuScenes
``cam_front_boxes`` of class car. The same frames are run a second time without their laser
(sliding windows). Four frames teach the student little, and it is scored on the frames it was
taught on (there are no others): the numbers say what the pipeline does end to end, not how good a
detector a fleet's logs would make.
Usage: .venv/bin/python benchmarks/detect.py [--bundle B]. Writes benchmarks/results/detect.json.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from learn2drive import outputs
from learn2drive.camera.detect import match
from learn2drive.cli import main
from learn2drive.io import open_drive, shared_data_root
from learn2drive.io.mcap_writer import write_mcap
from learn2drive.tables import format_table

RESULTS = Path(__file__).parent / "results" / "detect.json"
LOGS = {
    "kitti": ("lidar/kitti_object/data/object/training", "label_2", {"Car"}),
    "nuscenes": ("lidar/nuscenes_sweep", "cam_front_boxes", {"car"}),
}
TOPIC = "/perception/camera/detections"


def detections(path: Path) -> list[np.ndarray]:
    """The boxes (x0, y0, x1, y1) of every Detection2DArray in the annotated MCAP, in time order."""
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == TOPIC]
        for c, _, raw in reader.messages(conns):
            msg = reader.deserialize(raw, c.msgtype)
            out.append(
                np.array(
                    [
                        [
                            d.bbox.center.position.x - d.bbox.size_x / 2,
                            d.bbox.center.position.y - d.bbox.size_y / 2,
                            d.bbox.center.position.x + d.bbox.size_x / 2,
                            d.bbox.center.position.y + d.bbox.size_y / 2,
                        ]
                        for d in msg.detections
                    ]
                ).reshape(-1, 4)
            )
    return out


def truth(drive, stream: str, labels: set[str]) -> list[np.ndarray]:
    return [
        np.array([b.box2d for b in boxes if b.label in labels and b.box2d is not None]).reshape(
            -1, 4
        )
        for boxes in drive[stream]
    ]


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bundle", type=Path, default=None, help="a bundle (default: learn one)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="results JSON")
    args = ap.parse_args(argv)
    root = shared_data_root()
    rows = []
    with tempfile.TemporaryDirectory(prefix="detect-bench-") as tmp:
        work = Path(tmp)
        logs = {}
        for name, (folder, _, _) in LOGS.items():
            logs[name] = write_mcap(open_drive(root / folder), work / f"{name}.mcap")
            drive = open_drive(logs[name])
            lasers = [n for n, s in drive.streams.items() if s.kind == "points"]
            for n in lasers:
                del drive.streams[n]
            logs[f"{name} (no laser)"] = write_mcap(drive, work / f"{name}_camera.mcap")
        bundle = args.bundle
        if bundle is None:
            bundle = work / "bundle"
            learn = ["learn", str(logs["kitti"]), str(logs["nuscenes"]), "--out", str(bundle)]
            if main([*learn, "--parts", "camera", "-q"]) != 0:
                raise SystemExit("learn failed")
        for name, log in logs.items():
            folder, stream, labels = LOGS[name.split()[0]]
            annotated = work / f"{name.replace(' ', '_')}_annotated.mcap"
            if main(["run", str(bundle), str(log), "--output", str(annotated), "-q"]) != 0:
                raise SystemExit(f"run failed on {name}")
            found = detections(annotated)
            true = truth(open_drive(log), stream, labels)
            tp, n_det, n_true = (sum(x) for x in zip(*(match(d, t) for d, t in zip(found, true))))
            rows.append(
                {
                    "log": name,
                    "frames": len(found),
                    "true cars": n_true,
                    "detections": n_det,
                    "true positives": tp,
                    "precision": round(tp / n_det, 3) if n_det else None,
                    "recall": round(tp / n_true, 3) if n_true else None,
                }
            )
    print(format_table(rows))
    outputs.write_json(args.out, {"benchmark": "detect", "iou": 0.5, "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main_())
