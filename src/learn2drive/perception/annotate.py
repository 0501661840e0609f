"""The outputs of :class:`learn2drive.perception.run.Perception` as standard ROS 2 messages in an
MCAP file that Foxglove opens with no custom schema (topics and types: :data:`run.TOPICS`).

======================================  ==========================================================
output                                  message
======================================  ==========================================================
shock (m/s^2)                           ``std_msgs/msg/Float64``
reactive and proactive speed (m/s)      ``geometry_msgs/msg/TwistStamped`` (``twist.linear.x``),
                                        frame ``base_link``
a laser scan's points ahead             ``sensor_msgs/msg/PointCloud2``: x, y, z, ``roughness``
                                        (FLOAT32; NaN off the wheel tracks), frame ``odom``
the rolling roughness grid              ``nav_msgs/msg/OccupancyGrid`` in ``odom``: -1 unknown,
0-100
                                        the score scaled so the classifier's threshold is 50
car detections on a camera image        ``vision_msgs/msg/Detection2DArray`` (class ``car``, the
                                        student's score, the box's centre and size in pixels), and
                                        ``visualization_msgs/msg/ImageMarker`` (a LINE_LIST of the
                                        boxes, which Foxglove's image panel draws), frame: the
                                        camera's
diagnostics                             ``diagnostic_msgs/msg/DiagnosticArray``
======================================  ==========================================================

Stamps are the log's times shifted by ``offset_ns`` (``--start-time``: a simulated clock starting
at 0 would otherwise begin in 1970), rounded to the nanosecond.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from learn2drive import outputs
from learn2drive.perception.run import TOPICS, Output

#: PointField FLOAT32.
_FLOAT32 = 7
#: ImageMarker LINE_LIST.
_LINE_LIST = 2
#: vision_msgs (ROS 2 Humble, vision_msgs 4), which rosbags' typestore does not carry.
VISION_MSGS = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nstring id\n"
    ),
    "vision_msgs/msg/Detection2DArray": (
        "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n"
    ),
}


class Messages:
    """Builds and serializes the messages of the outputs (rosbags' ROS 2 Humble typestore)."""

    def __init__(self):
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.store = get_typestore(Stores.ROS2_HUMBLE)
        types = {}
        for name, text in VISION_MSGS.items():
            types.update(get_types_from_msg(text, name))
        self.store.register(types)
        self.T = self.store.types

    def _stamp(self, ns: int):
        return self.T["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        )

    def _header(self, ns: int, frame: str):
        return self.T["std_msgs/msg/Header"](stamp=self._stamp(ns), frame_id=frame)

    def message(self, out: Output, ns: int):
        """The ROS 2 message of ``out`` stamped ``ns`` (integer nanoseconds)."""
        T, topic, v = self.T, out.topic, out.value
        if topic == "/perception/shock":
            return T["std_msgs/msg/Float64"](data=float(v))
        if topic.startswith("/perception/speed/"):
            vec = T["geometry_msgs/msg/Vector3"]
            twist = T["geometry_msgs/msg/Twist"](
                linear=vec(x=float(v), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)
            )
            return T["geometry_msgs/msg/TwistStamped"](
                header=self._header(ns, "base_link"), twist=twist
            )
        if topic == "/perception/terrain/scan":
            return self._cloud(v, ns)
        if topic == "/perception/terrain/grid":
            return self._grid(v, ns)
        if topic == "/diagnostics":
            return self._diagnostics(v, ns)
        if topic == "/perception/camera/detections":
            return self._detections(v, ns)
        if topic == "/perception/camera/boxes":
            return self._box_marker(v, ns)
        raise KeyError(topic)

    def _detections(self, v: dict, ns: int):
        T = self.T
        header = self._header(ns, v["frame_id"])
        zero = T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0)
        quat = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=zero, orientation=quat),
            covariance=np.zeros(36),
        )
        dets = []
        for k, (b, score) in enumerate(zip(np.asarray(v["boxes"]).tolist(), v["scores"])):
            hyp = T["vision_msgs/msg/ObjectHypothesis"](class_id="car", score=float(score))
            centre = T["vision_msgs/msg/Pose2D"](
                position=T["vision_msgs/msg/Point2D"](x=0.5 * (b[0] + b[2]), y=0.5 * (b[1] + b[3])),
                theta=0.0,
            )
            dets.append(
                T["vision_msgs/msg/Detection2D"](
                    header=header,
                    results=[
                        T["vision_msgs/msg/ObjectHypothesisWithPose"](hypothesis=hyp, pose=pose)
                    ],
                    bbox=T["vision_msgs/msg/BoundingBox2D"](
                        center=centre, size_x=b[2] - b[0], size_y=b[3] - b[1]
                    ),
                    id=str(k),
                )
            )
        return T["vision_msgs/msg/Detection2DArray"](header=header, detections=dets)

    def _box_marker(self, v: dict, ns: int):
        T = self.T
        point = T["geometry_msgs/msg/Point"]
        pts = []
        for x0, y0, x1, y1 in np.asarray(v["boxes"]).tolist():
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            for a, b in zip(corners, corners[1:] + corners[:1]):
                pts += [point(x=a[0], y=a[1], z=0.0), point(x=b[0], y=b[1], z=0.0)]
        color = T["std_msgs/msg/ColorRGBA"]
        green = color(r=0.1, g=1.0, b=0.2, a=1.0)
        return T["visualization_msgs/msg/ImageMarker"](
            header=self._header(ns, v["frame_id"]),
            ns="cars",
            id=0,
            type=_LINE_LIST,
            action=0,
            position=point(x=0.0, y=0.0, z=0.0),
            scale=2.0,
            outline_color=green,
            filled=0,
            fill_color=color(r=0.0, g=0.0, b=0.0, a=0.0),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            points=pts,
            outline_colors=[],
        )

    def serialize(self, out: Output, ns: int) -> bytes:
        return bytes(self.store.serialize_cdr(self.message(out, ns), TOPICS[out.topic]))

    def _cloud(self, v: dict, ns: int):
        T = self.T
        names = ("x", "y", "z", "roughness")
        rec = np.zeros(len(v["xyz"]), dtype=np.dtype({"names": names, "formats": ["<f4"] * 4}))
        for k, n in enumerate(names[:3]):
            rec[n] = v["xyz"][:, k]
        rec["roughness"] = v["roughness"]
        fields = [
            T["sensor_msgs/msg/PointField"](name=n, offset=4 * k, datatype=_FLOAT32, count=1)
            for k, n in enumerate(names)
        ]
        return T["sensor_msgs/msg/PointCloud2"](
            header=self._header(ns, "odom"),
            height=1,
            width=len(rec),
            fields=fields,
            is_bigendian=False,
            point_step=16,
            row_step=16 * len(rec),
            data=rec.view(np.uint8).reshape(-1),
            is_dense=True,
        )

    def _grid(self, v: dict, ns: int):
        T = self.T
        point = T["geometry_msgs/msg/Point"](
            x=float(v["origin"][0]), y=float(v["origin"][1]), z=0.0
        )
        quat = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        info = T["nav_msgs/msg/MapMetaData"](
            map_load_time=self._stamp(ns),
            resolution=float(v["resolution"]),
            width=int(v["width"]),
            height=int(v["height"]),
            origin=T["geometry_msgs/msg/Pose"](position=point, orientation=quat),
        )
        return T["nav_msgs/msg/OccupancyGrid"](
            header=self._header(ns, "odom"), info=info, data=np.asarray(v["data"], np.int8)
        )

    def _diagnostics(self, v: dict, ns: int):
        T = self.T
        status = [
            T["diagnostic_msgs/msg/DiagnosticStatus"](
                level=int(s["level"]),
                name=s["name"],
                message=s["message"],
                hardware_id="learn2drive",
                values=[
                    T["diagnostic_msgs/msg/KeyValue"](key=k, value=str(x))
                    for k, x in s.get("values", {}).items()
                ],
            )
            for s in v["status"]
        ]
        return T["diagnostic_msgs/msg/DiagnosticArray"](header=self._header(ns, ""), status=status)


def stamp_ns(t: float, offset_ns: int) -> int:
    """Log time ``t`` (s) shifted by ``offset_ns``, in whole nanoseconds."""
    return int(round(t * 1e9)) + int(offset_ns)


def write_annotated(
    results: Iterable[Output],
    path,
    *,
    offset_ns: int = 0,
    compress: bool = False,
    on_output: Callable[[Output], None] | None = None,
) -> int:
    """Write ``results`` (in time order) to the MCAP file ``path``, atomically; return how many.
    ``on_output`` sees each output as it is written (a progress line, a summary)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    path = Path(path)
    msgs = Messages()
    n = 0
    with outputs.atomic_path(path) as tmp:
        # rosbags writes a rosbag2 folder named after the bag: built under the final stem in a work
        # folder (removed with the temporaries of a dead process), its one .mcap moved into place
        work = outputs.temporary_name(path)
        bag = work / (path.stem or "annotated")
        try:
            work.mkdir()
            writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
            if compress:
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            with writer:
                conn = {
                    topic: writer.add_connection(topic, msgtype, typestore=msgs.store)
                    for topic, msgtype in TOPICS.items()
                }
                for out in results:
                    ns = stamp_ns(out.t, offset_ns)
                    writer.write(conn[out.topic], ns, msgs.serialize(out, ns))
                    n += 1
                    if on_output is not None:
                        on_output(out)
            os.replace(bag / f"{bag.name}.mcap", tmp)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    return n
