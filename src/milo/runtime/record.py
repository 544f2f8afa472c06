"""The run recorder: every sensor stream, BEV, command, state change and fault of an onboard run in ONE
MCAP file, written as the run goes, that the Foxglove viewer opens and ``read_recording`` reads back.

Messages are JSON with JSON-schema schemas. Points, images, the camera and the robot's frame use
Foxglove's well-known schemas (bytes fields are base64 strings), each with the few extra Milo fields
playback needs to rebuild the exact message (the float stamp, the LiDAR origin, the camera model);
everything else uses Milo's own ``milo.*`` schemas. Log times are the stamps given, seconds on the
backend's clock as integer nanoseconds (a simulated run starts at 0). Topics (schema):

- ``/lidar`` (foxglove.PointCloud): float32 x, y, z and ``dt`` (the point's ``point_dt_s``) in odom.
- ``/odom`` (milo.Odometry) and ``/tf`` (foxglove.FrameTransform): odom -> base_link per odometry,
  base_link -> camera whenever the camera model changes.
- ``/camera/image`` (foxglove.CompressedImage, JPEG), ``/camera/calibration``
  (foxglove.CameraCalibration plus the ``PinholeCamera``; written when it changes).
- ``/handle`` (milo.HandleReading), ``/dpad`` (milo.DpadPress).
- ``/bev`` (foxglove.CompressedImage, PNG of ``spec.colorize(labels)``, plus the degraded reasons).
- ``/command`` (milo.Command): requested and sent twist around the safety filter.
- ``/state``, ``/fault``, ``/truth`` (milo.State, milo.Fault, milo.Truth), ``/log`` (foxglove.Log),
  any other topic through ``Recorder.json`` (milo.Json).
- ``/config`` (milo.Config) and the MCAP metadata record ``milo`` (format ``milo.recording/1``,
  the config as JSON); ``/recorder/stats`` (milo.RecorderStats) at close: messages written, dropped
  and unencodable per topic, the writer thread's CPU time.

Callers (the runtime's loop threads) only put a reference on a bounded queue; one writer thread
encodes and writes. A full queue drops the message and counts it, so recording never stalls a loop:
callers must not mutate the arrays they hand over (sensor messages are immutable by contract; the
BEV labels are copied). The file is chunked (zstd-compressed with ``compress=True``) and a chunk is
closed and handed to the OS every ``flush_interval_s``, so a process killed mid-run loses at most that
much plus the queue's content (see ``milo.robot.recording`` for reading and repairing such a file);
only ``close`` fsyncs, so a power cut may lose what the OS had not yet written. Non-finite floats are written
as JSON's NaN/Infinity extension: Python reads them back; strict viewers reject those messages.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from milo import spec
from milo.perception.camera import PinholeCamera
from milo.perception.types import CameraFrame, DpadPress, HandleReading, LidarScan, Odometry
from milo.robot.recording import FORMAT, LIDAR_DTYPE, LOG_LEVELS, METADATA_NAME  # the format, defined with its reader

log = logging.getLogger(__name__)

LIDAR_FIELDS = [{"name": n, "offset": 4 * i, "type": 7} for i, n in enumerate(("x", "y", "z", "dt"))]
"""foxglove.PackedElementField list of a LiDAR point: four little-endian float32 (type 7)."""
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1] + (
    [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE] if hasattr(cv2, "IMWRITE_PNG_FILTER") else [])
"""Fast PNG for BEVs (flat colour areas): no row filter (OpenCV >= 4.10) is 5x faster and no larger."""

# -- JSON schemas ------------------------------------------------------------------------------

_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_NUM = {"type": "number"}
_STR = {"type": "string"}
_BYTES = {"type": "string", "contentEncoding": "base64"}
_NUMS = {"type": "array", "items": _NUM}
_TWIST = {"type": "object", "properties": {k: _NUM for k in ("forward_mps", "lateral_mps", "yaw_radps")}}
_STAMP = {"type": "number", "description": "exact stamp in seconds on the backend's clock"}
_IDENTITY_POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _schema(name: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {"title": name, "description": description, "type": "object", "properties": properties}


def _stamped_data(name: str, what: str) -> dict[str, Any]:
    return _schema(name, what, {"t_s": _NUM, "data": {"type": "object"}})


SCHEMAS: dict[str, dict[str, Any]] = {s["title"]: s for s in (
    _schema("foxglove.PointCloud", "LiDAR sweep in odom; Milo adds stamp_s and sensor_origin_m", {
        "timestamp": _TIME, "frame_id": _STR,
        "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}},
        "point_stride": {"type": "integer", "minimum": 0},
        "fields": {"type": "array", "items": {"type": "object", "properties": {
            "name": _STR, "offset": {"type": "integer", "minimum": 0}, "type": {"type": "integer"}}}},
        "data": _BYTES, "stamp_s": _STAMP, "sensor_origin_m": _NUMS}),
    _schema("foxglove.CompressedImage", "compressed image; Milo adds stamp_s (and degraded on /bev)", {
        "timestamp": _TIME, "frame_id": _STR, "data": _BYTES, "format": _STR, "stamp_s": _STAMP,
        "degraded": {"type": "array", "items": _STR}}),
    _schema("foxglove.CameraCalibration", "rectified pinhole camera; Milo adds the PinholeCamera as camera", {
        "timestamp": _TIME, "frame_id": _STR, "width": {"type": "integer"}, "height": {"type": "integer"},
        "distortion_model": _STR, "D": _NUMS, "K": _NUMS, "R": _NUMS, "P": _NUMS, "stamp_s": _STAMP,
        "camera": {"type": "object", "properties": {"intrinsics": {"type": "object"},
                                                    "extrinsics": {"type": "object"}}}}),
    _schema("foxglove.FrameTransform", "pose of child_frame_id in parent_frame_id", {
        "timestamp": _TIME, "parent_frame_id": _STR, "child_frame_id": _STR, "translation": _VEC3, "rotation": _QUAT}),
    _schema("foxglove.Log", "runtime event; Milo adds t_s", {
        "timestamp": _TIME, "level": {"type": "integer"}, "message": _STR, "name": _STR, "file": _STR,
        "line": {"type": "integer"}, "t_s": _STAMP}),
    _schema("milo.Config", "the run's config, controller identity and backend description", {}),
    _schema("milo.Odometry", "planar pose in odom and body-frame twist", {
        "stamp_s": _STAMP, "pose": {"type": "object", "properties": {k: _NUM for k in ("x_m", "y_m", "yaw_rad")}},
        "twist": _TWIST}),
    _schema("milo.HandleReading", "raw handle encoders and length", {
        "stamp_s": _STAMP, "azimuth_rad": _NUM, "elevation_rad": _NUM, "length_m": _NUM}),
    _schema("milo.DpadPress", "one D-pad press", {"stamp_s": _STAMP, "button": _STR}),
    _schema("milo.Command", "one control step before (requested) and after (sent) the safety filter", {
        "t_s": _NUM, "requested": _TWIST, "sent": _TWIST, "interventions": {"type": "array", "items": _STR}}),
    _stamped_data("milo.State", "runtime state change (mode, speed, turn request)"),
    _stamped_data("milo.Fault", "a fault: why the robot was stopped"),
    _stamped_data("milo.Truth", "the simulator's ground truth (sim runs only)"),
    _stamped_data("milo.Json", "any other stamped record"),
    _schema("milo.RecorderStats", "per-topic counts at close and the writer thread's CPU time", {
        "messages": {"type": "object"}, "dropped": {"type": "object"}, "encode_errors": {"type": "object"},
        "writer_cpu_s": _NUM}),
)}
"""Schema name -> JSON schema of every message the recorder writes."""

TOPICS: dict[str, str] = {
    "/config": "milo.Config", "/lidar": "foxglove.PointCloud", "/odom": "milo.Odometry",
    "/tf": "foxglove.FrameTransform", "/camera/image": "foxglove.CompressedImage",
    "/camera/calibration": "foxglove.CameraCalibration", "/handle": "milo.HandleReading", "/dpad": "milo.DpadPress",
    "/bev": "foxglove.CompressedImage", "/command": "milo.Command", "/state": "milo.State", "/fault": "milo.Fault",
    "/log": "foxglove.Log", "/truth": "milo.Truth", "/recorder/stats": "milo.RecorderStats",
}
"""Milo's own topics -> schema name; ``Recorder.json`` writes any other topic as milo.Json."""

# -- message builders (pure, run on the writer thread) -----------------------------------------


def to_ns(t_s: float) -> int:
    """Seconds -> MCAP log time in integer nanoseconds (clamped at 0; MCAP times are unsigned)."""
    if not math.isfinite(t_s):
        raise ValueError(f"stamp {t_s!r} is not finite")
    return max(0, round(t_s * 1e9))


def _time(t_s: float) -> dict[str, int]:
    sec, nsec = divmod(to_ns(t_s), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _twist(v: Sequence[float]) -> dict[str, float]:
    return {"forward_mps": v[0], "lateral_mps": v[1], "yaw_radps": v[2]}


def quaternion_from_matrix(r: np.ndarray) -> dict[str, float]:
    """Unit quaternion (x, y, z, w) of a 3 x 3 rotation matrix (Shepperd's method, stable for any angle)."""
    m = np.asarray(r, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i], v[j], v[k] = 0.25 * s, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
        q = v[0], v[1], v[2], (m[k, j] - m[j, k]) / s
    return dict(zip("xyzw", (float(c) for c in q), strict=True))


def _transform(t_s: float, parent: str, child: str, xyz: Sequence[float], rot: dict[str, float]) -> dict[str, Any]:
    return {"timestamp": _time(t_s), "parent_frame_id": parent, "child_frame_id": child,
            "translation": dict(zip("xyz", (float(c) for c in xyz), strict=True)), "rotation": rot}


def _encode_image(ext: str, rgb: np.ndarray, params: list[int]) -> bytes:
    ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {rgb.shape} image as {ext}")
    return buf.tobytes()


def lidar_message(scan: LidarScan) -> dict[str, Any]:
    """foxglove.PointCloud of a scan, with what rebuilds it exactly."""
    pts = np.asarray(scan.points_odom_m)
    packed = np.empty((len(pts), 4), LIDAR_DTYPE)
    packed[:, :3] = pts
    packed[:, 3] = scan.point_dt_s
    return {"timestamp": _time(scan.stamp_s), "frame_id": "odom", "pose": _IDENTITY_POSE,
            "point_stride": 16, "fields": LIDAR_FIELDS, "data": packed.tobytes(),
            "stamp_s": scan.stamp_s, "sensor_origin_m": [float(c) for c in scan.sensor_origin_m]}


def odometry_messages(odo: Odometry) -> list[tuple[str, dict[str, Any]]]:
    """milo.Odometry and the odom -> base_link transform."""
    x, y, yaw = odo.pose
    half = 0.5 * yaw
    tf = _transform(odo.stamp_s, "odom", "base_link", (x, y, 0.0),
                    {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)})
    odom = {"stamp_s": odo.stamp_s, "pose": {"x_m": x, "y_m": y, "yaw_rad": yaw}, "twist": _twist(odo.twist)}
    return [("/odom", odom), ("/tf", tf)]


def calibration_messages(camera: PinholeCamera, t_s: float) -> list[tuple[str, dict[str, Any]]]:
    """foxglove.CameraCalibration (with the ``PinholeCamera``) and the base_link -> camera transform."""
    k = camera.intrinsics
    ext = camera.extrinsics
    cal = {"timestamp": _time(t_s), "frame_id": "camera", "width": k.width_px, "height": k.height_px,
           "distortion_model": "plumb_bob", "D": [0.0] * 5, "K": k.matrix.ravel().tolist(),
           "R": np.eye(3).ravel().tolist(),
           "P": [k.fx_px, 0.0, k.cx_px, 0.0, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0],
           "stamp_s": t_s, "camera": asdict(camera)}
    tf = _transform(t_s, "base_link", "camera", ext.position_m, quaternion_from_matrix(ext.rotation_body_from_camera()))
    return [("/camera/calibration", cal), ("/tf", tf)]


def _stamped(t_s: float, data: dict[str, Any]) -> dict[str, Any]:
    return {"t_s": t_s, "data": dict(data)}


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if is_dataclass(obj) and not isinstance(obj, type):
        return asdict(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot record a {type(obj).__name__} as JSON")


def dumps(msg: dict[str, Any]) -> bytes:
    """One message as compact JSON: top-level ``bytes`` fields as base64 strings, NumPy values,
    dataclasses, sets and paths converted.

    The base64 text is spliced in rather than passed through ``json.dumps``, whose string scan would
    cost more than everything else a LiDAR sweep needs.
    """
    blobs = [(k, v) for k, v in msg.items() if isinstance(v, bytes)]
    text = json.dumps({k: v for k, v in msg.items() if not isinstance(v, bytes)} if blobs else msg,
                      separators=(",", ":"), default=_json_default).encode()
    if not blobs:
        return text
    parts = [text[:-1]]
    for k, v in blobs:
        parts += [b"," if len(parts) > 1 or len(text) > 2 else b"", json.dumps(k).encode(), b':"',
                  base64.b64encode(v), b'"']
    parts.append(b"}")
    return b"".join(parts)


# -- the recorder ------------------------------------------------------------------------------

_STOP = object()
Encoded = list[tuple[str, dict[str, Any]]]
"""(topic, message) pairs one recording call produces, all at the call's stamp."""


class McapOutput:
    """The recorder's MCAP file: schemas and channels registered on first use, chunks flushed on demand."""

    def __init__(self, path: Path, chunk_size_bytes: int, compress: bool) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(path, "wb")  # noqa: SIM115 -- closed by close()
        self._writer = Writer(self._file, chunk_size=chunk_size_bytes,
                              compression=CompressionType.ZSTD if compress else CompressionType.NONE)
        self._writer.start(library=f"milo ({FORMAT})")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}

    def write(self, topic: str, schema_name: str, t_ns: int, data: bytes) -> None:
        if topic not in self._channels:
            if schema_name not in self._schemas:
                self._schemas[schema_name] = self._writer.register_schema(
                    schema_name, SchemaEncoding.JSONSchema, dumps(SCHEMAS[schema_name]))
            self._channels[topic] = self._writer.register_channel(topic, MessageEncoding.JSON,
                                                                  self._schemas[schema_name])
        self._writer.add_message(self._channels[topic], log_time=t_ns, publish_time=t_ns, data=data)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def flush(self) -> None:
        self._writer.flush()

    def finish(self) -> None:
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


class Recorder:
    """Records one run into ONE MCAP file at ``path``; see the module docstring.

    ``with Recorder(path) as rec:`` creates the file and starts the writer thread; ``close`` drains the
    queue, writes the counts and the summary. Every recording method is thread-safe and returns at
    once; calls after ``close`` are counted as dropped.

    Args:
        path: the MCAP file to write (replaced if it exists).
        flush_interval_s: longest time a message stays in the writer's memory before it reaches the
            file; bounds what a crash loses.
        jpeg_quality: JPEG quality (0-100) of the camera frames.
        queue_len: messages waiting for the writer thread at most; more are dropped and counted.
        compress: zstd-compress the chunks: about a quarter smaller files for about a quarter more
            writer CPU (measured on the realistic stream: 162 vs 222 MB/min, 67 vs 54 ms/s).
        chunk_size_bytes: a chunk is also closed when it grows past this (bounds the writer's memory).
    """

    def __init__(self, path: str | os.PathLike[str], *, flush_interval_s: float = 0.5, jpeg_quality: int = 90,
                 queue_len: int = 256, compress: bool = False, chunk_size_bytes: int = 8 << 20) -> None:
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be positive, got {flush_interval_s!r}")
        if not 0 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 0..100, got {jpeg_quality!r}")
        if queue_len < 1:
            raise ValueError(f"queue_len must be at least 1, got {queue_len!r}")
        self.path = Path(path)
        self.flush_interval_s = float(flush_interval_s)
        self.jpeg_quality = int(jpeg_quality)
        self.compress = bool(compress)
        self.chunk_size_bytes = int(chunk_size_bytes)
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_len)
        self._lock = threading.Lock()
        self._dropped: Counter[str] = Counter()
        self._closed = False
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self._encoders: dict[str, Callable[[float, Any], Encoded]] = {
            "/lidar": lambda t, scan: [("/lidar", lidar_message(scan))],
            "/odom": lambda t, odo: odometry_messages(odo),
            "/camera/image": self._encode_camera,
            "/bev": self._encode_bev,
            "/log": self._encode_event,
        }
        self._camera: PinholeCamera | None = None
        """The camera of the last frame written (writer thread only)."""

    # -- recording methods (caller side: enqueue only) ---------------------------------------

    def config(self, data: dict[str, Any]) -> None:
        """The run's config, controller/policy identity and ``backend.describe()``; once, at the start.

        A top-level ``starts_paused`` (bool) tells a replay whether the run started walking.
        """
        self._put("/config", 0.0, dict(data))

    def lidar(self, scan: LidarScan) -> None:
        """One LiDAR sweep (every field, so playback rebuilds it exactly)."""
        self._put("/lidar", scan.stamp_s, scan)

    def odometry(self, odo: Odometry) -> None:
        """One odometry message (and the odom -> base_link transform)."""
        self._put("/odom", odo.stamp_s, odo)

    def camera(self, frame: CameraFrame) -> None:
        """One camera frame as JPEG (and its calibration when the camera changed)."""
        self._put("/camera/image", frame.stamp_s, frame)

    def handle(self, reading: HandleReading) -> None:
        """One handle encoder reading."""
        self._put("/handle", reading.stamp_s, {"stamp_s": reading.stamp_s, "azimuth_rad": reading.azimuth_rad,
                                               "elevation_rad": reading.elevation_rad, "length_m": reading.length_m})

    def dpad(self, press: DpadPress) -> None:
        """One D-pad press."""
        self._put("/dpad", press.stamp_s, {"stamp_s": press.stamp_s, "button": press.button})

    def bev(self, t_s: float, labels: np.ndarray, degraded: tuple[str, ...] = ()) -> None:
        """One fused BEV: the (H, W) uint8 label image (copied) and why it is degraded, if it is."""
        self._put("/bev", t_s, (np.array(labels, dtype=np.uint8), [str(r) for r in degraded]))

    def command(self, t_s: float, requested: Sequence[float], sent: Sequence[float],
                interventions: Sequence[str] = ()) -> None:
        """One control step: (forward_mps, lateral_mps, yaw_radps) before and after the safety filter."""
        self._put("/command", t_s, {"t_s": t_s, "requested": _twist([float(v) for v in requested]),
                                    "sent": _twist([float(v) for v in sent]),
                                    "interventions": [str(i) for i in interventions]})

    def state(self, t_s: float, data: dict[str, Any]) -> None:
        """A runtime state change (mode walking/paused/fault..., speed, turn request)."""
        self._put("/state", t_s, _stamped(t_s, data))

    def fault(self, t_s: float, data: dict[str, Any]) -> None:
        """A fault: which stream or loop failed and why the robot was stopped."""
        self._put("/fault", t_s, _stamped(t_s, data))

    def event(self, t_s: float, text: str, level: str = "info") -> None:
        """A human-readable event (foxglove.Log); ``level`` one of ``LOG_LEVELS``."""
        if level not in LOG_LEVELS:
            raise ValueError(f"unknown log level {level!r}: expected one of {list(LOG_LEVELS)}")
        self._put("/log", t_s, (str(text), level))

    def truth(self, t_s: float, data: dict[str, Any]) -> None:
        """The simulator's ground truth at ``t_s`` (sim runs only)."""
        self._put("/truth", t_s, _stamped(t_s, data))

    def json(self, topic: str, t_s: float, data: dict[str, Any]) -> None:
        """Any other stamped record on ``topic`` (milo.Json); Milo's own topics are refused."""
        if not topic.startswith("/") or topic in TOPICS:
            raise ValueError(f"topic {topic!r}: expected a name starting with '/' other than {sorted(TOPICS)}")
        self._put(topic, t_s, _stamped(t_s, data))

    @property
    def dropped(self) -> dict[str, int]:
        """Messages dropped so far per topic (queue full, recorded after close, or the writer failed)."""
        with self._lock:
            return dict(self._dropped)

    def _put(self, topic: str, t_s: float, payload: Any) -> None:
        if not self._closed:
            try:
                self._queue.put_nowait((topic, t_s, payload))
                return
            except queue.Full:
                pass
        with self._lock:
            self._dropped[topic] += 1

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> Recorder:
        """Open the output (create the file) and start the writer thread."""
        if self._thread is not None:
            raise RuntimeError(f"recorder {self.path} already started")
        out = self._open_output()
        self._thread = threading.Thread(target=self._run, args=(out,), name="milo-recorder", daemon=True)
        self._thread.start()
        return self

    def _open_output(self) -> McapOutput:
        """Where the writer thread writes: the MCAP file at ``path`` (a live view overrides this)."""
        return McapOutput(self.path, self.chunk_size_bytes, self.compress)

    def close(self) -> None:
        """Drain the queue, write the counts and the summary, close the file; safe to call twice.

        Raises the writer thread's failure (a full disk, say) if it had one.
        """
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()
        if self._failure is not None:
            raise self._failure

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writer thread -----------------------------------------------------------------------

    def _run(self, sink: McapOutput) -> None:
        written: Counter[str] = Counter()
        errors: Counter[str] = Counter()
        last_t_s = 0.0

        def write(topic: str, t_s: float, msg: dict[str, Any]) -> None:
            sink.write(topic, TOPICS.get(topic, "milo.Json"), to_ns(t_s), dumps(msg))

        deadline: float | None = None
        try:
            while True:
                timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
                try:
                    item = self._queue.get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    topic, t_s, payload = item
                    try:
                        if topic == "/config":
                            sink.metadata(METADATA_NAME, {"format": FORMAT, "config": dumps(payload).decode()})
                        out = self._encoders[topic](t_s, payload) if topic in self._encoders else [(topic, payload)]
                        for t, msg in out:
                            write(t, t_s, msg)
                    except (ValueError, TypeError, IndexError, cv2.error) as e:
                        if not errors[topic]:
                            log.warning("recorder %s: cannot encode a %s message: %s", self.path, topic, e)
                        errors[topic] += 1
                    else:
                        written[topic] += 1
                        last_t_s = max(last_t_s, t_s)
                    if deadline is None:
                        deadline = time.monotonic() + self.flush_interval_s
                if deadline is not None and time.monotonic() >= deadline:
                    sink.flush()
                    deadline = None
            with self._lock:
                dropped = dict(self._dropped)
            write("/recorder/stats", last_t_s, {"messages": dict(written), "dropped": dropped,
                                                "encode_errors": dict(errors), "writer_cpu_s": time.thread_time()})
            sink.finish()
        except BaseException as e:  # a failing disk must not block the callers: keep draining, report at close
            self._failure = e
            log.error("recorder %s failed: %s; recording stopped", self.path, e)
            while (item := self._queue.get()) is not _STOP:
                with self._lock:
                    self._dropped[item[0]] += 1
        finally:
            sink.close()

    # -- encoders: (stamp, queued payload) -> messages ---------------------------------------

    def _encode_camera(self, t_s: float, frame: CameraFrame) -> Encoded:
        out = []
        if frame.camera != self._camera:
            out = calibration_messages(frame.camera, t_s)
            self._camera = frame.camera
        image = frame.camera.check_image(frame.image)
        jpeg = _encode_image(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        out.append(("/camera/image", {"timestamp": _time(t_s), "frame_id": "camera", "data": jpeg, "format": "jpeg",
                                      "stamp_s": t_s}))
        return out

    def _encode_bev(self, t_s: float, payload: tuple[np.ndarray, list[str]]) -> Encoded:
        labels, degraded = payload
        if labels.ndim != 2:
            raise ValueError(f"BEV labels: expected an (H, W) image, got shape {labels.shape}")
        png = _encode_image(".png", spec.colorize(labels), _PNG_PARAMS)
        return [("/bev", {"timestamp": _time(t_s), "frame_id": "bev", "data": png, "format": "png", "stamp_s": t_s,
                          "degraded": degraded})]

    def _encode_event(self, t_s: float, payload: tuple[str, str]) -> Encoded:
        text, level = payload
        return [("/log", {"timestamp": _time(t_s), "level": LOG_LEVELS[level], "message": text, "name": "milo",
                          "file": "", "line": 0, "t_s": t_s})]
