"""Reading a Milo recording (written by ``milo.runtime.record``) back into typed messages, and repairing
one that a crash cut short. It lives beside the backends because the ``replay`` backend plays what it
reads (the runtime's ``milo.runtime.recording`` is the same module under the runtime's name); the
format's version and record names are defined here, where both sides read them.

``read_recording(path)`` returns every stream in stamp order: the sensor messages exactly as they were
recorded (camera frames within JPEG's loss), the commands, BEVs, states, faults, events and truth.
JPEG and PNG images are decoded only when an element is accessed, so a long recording holds its
compressed frames, not every decoded one.

A crashed recording: a process killed mid-run leaves an MCAP file without its summary and footer,
which the seeking reader (and the Foxglove viewer) refuse. The records before the cut are intact:
the recorder closes and flushes a chunk every ``flush_interval_s``, so only the last chunk (at most
that long, 0.5 s by default) and whatever was still queued are lost. ``read_recording`` reads such a
file sequentially up to its last complete record, sets ``truncated`` and says in ``warnings`` how much
it recovered. To open it in Foxglove, rewrite it into a complete, indexed MCAP::

    python -c "from milo.robot.recording import recover; recover('run.mcap', 'run.recovered.mcap')"

(the ``mcap`` CLI's ``mcap recover`` does the same.)
"""

from __future__ import annotations

import base64
import json
import os
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, overload

import cv2
import numpy as np
from mcap.records import Attachment, Channel, Footer, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from milo import spec
from milo.perception.camera import CameraExtrinsics, CameraIntrinsics, PinholeCamera
from milo.perception.types import CameraFrame, DpadPress, HandleReading, LidarScan, Odometry

FORMAT = "milo.recording/1"
"""Format version in the ``milo`` metadata record; bump when a topic's meaning changes."""
METADATA_NAME = "milo"
"""Name of the MCAP metadata record holding the format and the run's config."""
LOG_LEVELS: dict[str, int] = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
"""``event`` levels -> foxglove.LogLevel values."""
LIDAR_DTYPE = np.dtype("<f4")
"""A LiDAR point's fields: four little-endian float32 (x, y, z, dt)."""

MCAP_MAGIC = b"\x89MCAP0\r\n"

T = TypeVar("T")


class RecordingError(ValueError):
    """A file that is not a readable Milo recording; the message names the file and what was expected."""


@dataclass(frozen=True, kw_only=True)
class Command:
    """One control step: the twist the controller asked for and what the safety filter let through."""

    t_s: float
    requested: tuple[float, float, float]
    """forward_mps, lateral_mps, yaw_radps before the safety filter."""
    sent: tuple[float, float, float]
    """The same after the safety filter: what the robot was sent."""
    interventions: tuple[str, ...]
    """What the safety filter changed, if anything."""


@dataclass(frozen=True, kw_only=True)
class BevFrame:
    """One fused BEV."""

    t_s: float
    labels: np.ndarray
    """(200, 200) uint8 ``spec.Label`` image."""
    degraded: tuple[str, ...]
    """Why the BEV was degraded (empty when it was not)."""


@dataclass(frozen=True, kw_only=True)
class LogEvent:
    """A human-readable event."""

    t_s: float
    text: str
    level: str
    """debug | info | warning | error | fatal."""


@dataclass(frozen=True, kw_only=True)
class Stamped:
    """A stamped JSON record (a state change, a fault, the simulator's truth, a generic topic)."""

    t_s: float
    data: dict[str, Any]


class Lazy(Sequence[T]):
    """A read-only sequence of stamped elements decoded from their stored form on each access."""

    def __init__(self, items: list[tuple[Any, ...]], decode: Callable[[Any], T]) -> None:
        self._items = items
        self._decode = decode
        self.stamps_s = [item[0] for item in items]
        """Stamp of each element, known without decoding it."""

    def __len__(self) -> int:
        return len(self._items)

    @overload
    def __getitem__(self, i: int) -> T: ...
    @overload
    def __getitem__(self, i: slice) -> Lazy[T]: ...
    def __getitem__(self, i: int | slice) -> T | Lazy[T]:
        if isinstance(i, slice):
            return Lazy(self._items[i], self._decode)
        return self._decode(self._items[i])

    def __repr__(self) -> str:
        return f"Lazy({len(self)} items)"


@dataclass(kw_only=True)
class Recording:
    """Everything a recording holds, each stream in stamp order; see the module docstring."""

    path: Path
    config: dict[str, Any]
    """What ``Recorder.config`` was given: the run's config, controller identity, backend description."""
    lidar: list[LidarScan] = field(default_factory=list)
    odometry: list[Odometry] = field(default_factory=list)
    camera: Sequence[CameraFrame] = ()
    """Camera frames, JPEG-decoded on access."""
    handle: list[HandleReading] = field(default_factory=list)
    dpad: list[DpadPress] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    bev: Sequence[BevFrame] = ()
    """BEVs, PNG-decoded on access."""
    states: list[Stamped] = field(default_factory=list)
    faults: list[Stamped] = field(default_factory=list)
    events: list[LogEvent] = field(default_factory=list)
    truth: list[Stamped] = field(default_factory=list)
    other: dict[str, list[Stamped]] = field(default_factory=dict)
    """Generic topics (``Recorder.json``) by topic."""
    stats: dict[str, Any] = field(default_factory=dict)
    """The recorder's counts at close (messages, dropped, encode_errors per topic, writer_cpu_s); empty
    when the file was cut short before them."""
    warnings: list[str] = field(default_factory=list)
    truncated: bool = False
    """The file ends before its footer (a crash): the streams hold what was recovered."""


# -- record stream -----------------------------------------------------------------------------


class _Records:
    """The records of an MCAP file in file order, up to its end or to the first record that cannot be read."""

    def __init__(self, path: Path) -> None:
        self.path = path
        expected = f"expected a Milo recording (MCAP, {FORMAT})"
        if not path.is_file():
            raise RecordingError(f"{path}: {'a folder' if path.is_dir() else 'no such file'}; {expected}")
        self.size_bytes = path.stat().st_size
        self.complete = False
        """The footer was read."""
        self.good_bytes = 0
        """Bytes up to the end of the last complete record."""
        self.error: str | None = None
        """Why reading stopped before the footer (None for a complete file, or a cut at a record boundary)."""
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
        if not head:
            raise RecordingError(f"{path}: the file is empty; {expected}")
        if head != MCAP_MAGIC[: len(head)] or len(head) < len(MCAP_MAGIC):
            raise RecordingError(f"{path}: not an MCAP file (no MCAP magic at its start); {expected}")

    def __iter__(self) -> Iterator[McapRecord]:
        with open(self.path, "rb") as f:
            records = StreamReader(f, validate_crcs=True).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    return
                except Exception as e:  # any failure past a point means the rest of the file is damaged or cut
                    if self.good_bytes < self.size_bytes:
                        self.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
                    return
                self.good_bytes = f.tell()
                if isinstance(record, Footer):
                    self.complete = True
                yield record


# -- decoding ----------------------------------------------------------------------------------


def _camera_model(d: dict[str, Any]) -> PinholeCamera:
    ext = {k: tuple(v) if isinstance(v, list) else v for k, v in d["extrinsics"].items()}
    return PinholeCamera(intrinsics=CameraIntrinsics(**d["intrinsics"]), extrinsics=CameraExtrinsics(**ext))


def _decode_image(data: bytes, what: str) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise RecordingError(f"{what}: the stored image cannot be decoded")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _camera_frame(item: tuple[float, PinholeCamera, bytes]) -> CameraFrame:
    t_s, camera, jpeg = item
    return CameraFrame(image=_decode_image(jpeg, f"camera frame at t={t_s:.3f} s"), camera=camera, stamp_s=t_s)


def _bev_frame(item: tuple[float, bytes, tuple[str, ...]]) -> BevFrame:
    t_s, png, degraded = item
    return BevFrame(t_s=t_s, labels=spec.decode(_decode_image(png, f"BEV at t={t_s:.3f} s")), degraded=degraded)


def _lidar(m: dict[str, Any]) -> LidarScan:
    packed = np.frombuffer(base64.b64decode(m["data"]), LIDAR_DTYPE).reshape(-1, 4)
    return LidarScan(points_odom_m=packed[:, :3].astype(np.float32), point_dt_s=packed[:, 3].astype(np.float32),
                     stamp_s=m["stamp_s"], sensor_origin_m=tuple(m["sensor_origin_m"]))


def _twist(d: dict[str, float]) -> tuple[float, float, float]:
    return d["forward_mps"], d["lateral_mps"], d["yaw_radps"]


_LEVELS = {v: k for k, v in LOG_LEVELS.items()}


class _Decoder:
    """Turns the messages of one file into the lists of a ``Recording``."""

    def __init__(self) -> None:
        self.out: dict[str, list[Any]] = defaultdict(list)
        self.other: dict[str, list[Stamped]] = defaultdict(list)
        self.stats: dict[str, Any] = {}
        self.camera: PinholeCamera | None = None
        self.failures: Counter[str] = Counter()
        self.first_failure: dict[str, str] = {}
        self.ignored: set[str] = set()

    def message(self, topic: str, schema: str, m: dict[str, Any]) -> None:
        out = self.out
        if topic == "/lidar":
            out["lidar"].append(_lidar(m))
        elif topic == "/odom":
            p = m["pose"]
            out["odometry"].append(Odometry(pose=(p["x_m"], p["y_m"], p["yaw_rad"]), twist=_twist(m["twist"]),
                                            stamp_s=m["stamp_s"]))
        elif topic == "/camera/calibration":
            self.camera = _camera_model(m["camera"])
        elif topic == "/camera/image":
            if self.camera is None:
                raise ValueError("a camera frame before any calibration")
            out["camera"].append((m["stamp_s"], self.camera, base64.b64decode(m["data"])))
        elif topic == "/handle":
            out["handle"].append(HandleReading(azimuth_rad=m["azimuth_rad"], elevation_rad=m["elevation_rad"],
                                               length_m=m["length_m"], stamp_s=m["stamp_s"]))
        elif topic == "/dpad":
            out["dpad"].append(DpadPress(button=m["button"], stamp_s=m["stamp_s"]))
        elif topic == "/bev":
            out["bev"].append((m["stamp_s"], base64.b64decode(m["data"]), tuple(m["degraded"])))
        elif topic == "/command":
            out["commands"].append(Command(t_s=m["t_s"], requested=_twist(m["requested"]), sent=_twist(m["sent"]),
                                           interventions=tuple(m["interventions"])))
        elif topic == "/log":
            out["events"].append(LogEvent(t_s=m["t_s"], text=m["message"], level=_LEVELS.get(m["level"], "unknown")))
        elif topic in ("/state", "/fault", "/truth"):
            out[{"/state": "states", "/fault": "faults", "/truth": "truth"}[topic]].append(
                Stamped(t_s=m["t_s"], data=m["data"]))
        elif topic == "/recorder/stats":
            self.stats = m
        elif schema == "milo.Json":
            self.other[topic].append(Stamped(t_s=m["t_s"], data=m["data"]))
        elif topic not in ("/config", "/tf"):
            self.ignored.add(topic)

    def decode(self, topic: str, schema: str, data: bytes) -> None:
        try:
            self.message(topic, schema, json.loads(data))
        except (ValueError, KeyError, TypeError, IndexError) as e:
            self.failures[topic] += 1
            self.first_failure.setdefault(topic, f"{type(e).__name__}: {e}")


def _stamp(x: Any) -> float:
    return x.stamp_s if hasattr(x, "stamp_s") else x.t_s


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """The recording at ``path``; a file cut short gives what it holds, with ``truncated`` and a warning.

    Raises ``RecordingError`` for a file that is empty, not MCAP, not a Milo recording or another
    ``milo.recording`` version.
    """
    path = Path(path)
    records = _Records(path)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    meta: dict[str, str] | None = None
    dec = _Decoder()
    n_messages, t_first, t_last = 0, float("inf"), float("-inf")
    for r in records:
        if isinstance(r, Schema):
            schemas[r.id] = r.name
        elif isinstance(r, Channel):
            channels[r.id] = (r.topic, schemas.get(r.schema_id, ""))
        elif isinstance(r, Metadata) and r.name == METADATA_NAME:
            meta = r.metadata
        elif isinstance(r, Message) and r.channel_id in channels:
            n_messages += 1
            t_first, t_last = min(t_first, r.log_time), max(t_last, r.log_time)
            dec.decode(*channels[r.channel_id], r.data)
    cut = "" if records.complete else f" (the file is cut short after {records.good_bytes:,} bytes)"
    if meta is None:
        raise RecordingError(f"{path}: no {METADATA_NAME!r} metadata record{cut}; expected a Milo recording ({FORMAT})")
    if meta.get("format") != FORMAT:
        raise RecordingError(f"{path}: recording format {meta.get('format')!r}; expected {FORMAT!r}")

    warnings = []
    if not records.complete:
        span = f"{t_first / 1e9:.2f} to {t_last / 1e9:.2f} s" if n_messages else "no time"
        warnings.append(f"{path} was cut short (no footer; a crash?): recovered {n_messages} messages covering {span}, "
                        f"the first {records.good_bytes:,} of {records.size_bytes:,} bytes"
                        + (f"; reading stopped at {records.error}" if records.error else ""))
    warnings += [f"{path}: {n} {topic} message(s) could not be decoded (first: {dec.first_failure[topic]})"
                 for topic, n in dec.failures.items()]
    if dec.ignored:
        warnings.append(f"{path}: topics {sorted(dec.ignored)} are not Milo's and were ignored")
    lists = {k: sorted(v, key=_stamp) for k, v in dec.out.items() if k not in ("camera", "bev")}
    return Recording(
        path=path, config=json.loads(meta.get("config", "{}")), **lists,
        camera=Lazy(sorted(dec.out["camera"], key=lambda i: i[0]), _camera_frame),
        bev=Lazy(sorted(dec.out["bev"], key=lambda i: i[0]), _bev_frame),
        other={k: sorted(v, key=_stamp) for k, v in dec.other.items()},
        stats=dec.stats, warnings=warnings, truncated=not records.complete)


def recover(path: str | os.PathLike[str], out_path: str | os.PathLike[str]) -> int:
    """Rewrite the readable part of the MCAP file ``path`` (cut short by a crash, say) into a complete,
    indexed MCAP at ``out_path``; returns the number of messages written."""
    records = _Records(Path(path))
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    n = 0
    with open(out_path, "wb") as f:
        writer = Writer(f)
        started = False
        for r in records:
            if isinstance(r, Header):
                writer.start(profile=r.profile, library=r.library)
                started = True
                continue
            if not started:
                writer.start()
                started = True
            if isinstance(r, Schema) and r.id not in schema_ids:
                schema_ids[r.id] = writer.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel) and r.id not in channel_ids:
                channel_ids[r.id] = writer.register_channel(r.topic, r.message_encoding, schema_ids.get(r.schema_id, 0),
                                                            r.metadata)
            elif isinstance(r, Message) and r.channel_id in channel_ids:
                writer.add_message(channel_ids[r.channel_id], log_time=r.log_time, data=r.data,
                                   publish_time=r.publish_time, sequence=r.sequence)
                n += 1
            elif isinstance(r, Metadata):
                writer.add_metadata(r.name, r.metadata)
            elif isinstance(r, Attachment):
                writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
        if not started:
            writer.start()
        writer.finish()
    return n
