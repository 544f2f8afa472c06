"""The handle device: two magnetic encoders (azimuth, elevation) and the 5-way D-pad, read beside the Go2
backend as the runtime's ``HandleSource``.

Main path: a microcontroller (``firmware/``: an RP2040 reading two AS5600 on two I2C buses and the switch)
sends one frame every 10 ms over USB serial and ``SerialHandle`` parses them. Alternative: ``I2CHandle`` reads
the encoders on the onboard computer's own I2C buses and the D-pad through a PCF8574 expander there (Jetson
GPIO ignores software pull-ups; the expander has its own).

Frame, 12 bytes on the wire: a 10-byte little-endian payload, COBS-encoded, then a 0x00 delimiter::

    magic 0x4D | seq u16 | azimuth counts u16 | elevation counts u16 | buttons u8 | CRC-16/CCITT-FALSE u16

counts 0-4095 (12-bit AS5600), ``NO_ENCODER`` (0xFFFF) when the encoder does not answer or sees no magnet;
buttons bit 0 centre, 1 up, 2 down, 3 left, 4 right; the CRC covers the first 8 bytes. Every delimiter
resynchronises the parser and a frame is taken only when COBS, length, magic, CRC and the counts' range all
agree, so garbage on the line loses only the frames it touches (a frame with garbage before it is still found:
it is the last 11 bytes of its chunk).

Debounce: a button is pressed when it reads down in ``debounce_frames`` consecutive frames (3: 30 ms at
100 Hz) after reading up in as many; one press per push, no repeat while held, a button held since the start
is no press. Held longer than ``stuck_s`` it is stuck and reported once; a stuck centre withholds the readings
(the handle goes stale and the runtime stops: without centre the handler could not pause). Released, it
works again. A pulled cable: no more frames, the handle goes stale and the runtime stops; the port is reopened
every ``reopen_interval_s`` and the readings come back when it is plugged in again (then centre resumes).

Readings are stamped with the receive time on the backend's clock and calibrated here
(``HandleDeviceCalibration``, written by ``milo calibrate handle``): the ``HandleReading`` is already in the
perception's convention (azimuth 0 straight ahead, pi straight back, negative to the right; elevation above
horizontal), so a recording replays without the calibration and the perception's own ``HandleCalibration``
keeps zero offsets of 0 and only its range checks.
"""

from __future__ import annotations

import argparse
import binascii
import logging
import math
import os
import struct
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Protocol

from milo.errors import yaml_problem
from milo.perception.types import DpadPress, HandleReading
from milo.robot.base import BackendError, Clock, RealClock
from milo.world.model import DpadButton

log = logging.getLogger(__name__)

MAGIC = 0x4D
PAYLOAD = struct.Struct("<BHHHB")
"""magic, seq, azimuth counts, elevation counts, buttons; the CRC follows."""
PAYLOAD_LEN = PAYLOAD.size + 2
ENCODED_LEN = PAYLOAD_LEN + 1
"""COBS adds one byte to a payload shorter than 254 bytes."""
COUNTS_PER_TURN = 4096
NO_ENCODER = 0xFFFF
"""Counts value for an encoder that does not answer or sees no magnet."""
BUTTON_BITS: dict[DpadButton, int] = {"center": 0, "up": 1, "down": 2, "left": 3, "right": 4}
"""D-pad button -> bit of the frame's buttons byte (and of the PCF8574's port, active low there)."""
CALIBRATION_ENV = "MILO_HANDLE_CALIBRATION"
DEFAULT_CALIBRATION_PATH = Path("~/.config/milo/handle.yaml")
PORT_ENV = "MILO_HANDLE_PORT"
AS5600_ADDRESS = 0x36
AS5600_ANGLE = 0x0E
"""ANGLE register pair (high byte first, 12 bits)."""
AS5600_STATUS = 0x0B
AS5600_MAGNET_DETECTED = 0x20
PCF8574_ADDRESS = 0x20


class HandleError(BackendError):
    """The handle device cannot be opened or read; the message says what to do."""


# -- frames ------------------------------------------------------------------------------


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF), as the firmware computes it."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` without any 0x00 byte (the frame delimiter)."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
            continue
        block.append(byte)
        if len(block) == 254:
            out.append(255)
            out += block
            block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Inverse of ``cobs_encode``; None for bytes no encoder could have produced."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n:
            return None
        out += data[i + 1:end]
        i = end
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(*, seq: int, azimuth_counts: int, elevation_counts: int, buttons: int) -> bytes:
    """One frame as the firmware sends it: COBS(payload + CRC) + 0x00."""
    body = PAYLOAD.pack(MAGIC, seq & 0xFFFF, azimuth_counts, elevation_counts, buttons)
    return cobs_encode(body + crc16(body).to_bytes(2, "little")) + b"\x00"


def buttons_mask(*buttons: DpadButton) -> int:
    """The buttons byte with ``buttons`` down."""
    return sum(1 << BUTTON_BITS[b] for b in buttons)


@dataclass(frozen=True, slots=True)
class HandleFrame:
    """One decoded frame: raw encoder counts and the buttons down."""

    seq: int
    azimuth_counts: int
    elevation_counts: int
    buttons: int


def decode_frame(encoded: bytes) -> HandleFrame | None:
    """A frame from its COBS bytes (delimiter removed); None unless every check passes."""
    raw = cobs_decode(encoded)
    if raw is None or len(raw) != PAYLOAD_LEN:
        return None
    if raw[0] != MAGIC or crc16(raw[:-2]) != int.from_bytes(raw[-2:], "little"):
        return None
    _, seq, az, el, buttons = PAYLOAD.unpack_from(raw)
    if buttons >> len(BUTTON_BITS) or not all(c < COUNTS_PER_TURN or c == NO_ENCODER for c in (az, el)):
        return None
    return HandleFrame(seq, az, el, buttons)


class FrameDecoder:
    """Frames out of a byte stream cut anywhere; counts what it had to drop."""

    def __init__(self) -> None:
        self._rest = b""
        self.frames = 0
        """Valid frames decoded."""
        self.bad_chunks = 0
        """Delimited chunks holding no valid frame (garbage, a corrupted frame)."""
        self.bytes_dropped = 0
        """Bytes that were not part of a valid frame."""

    def feed(self, data: bytes) -> list[HandleFrame]:
        *chunks, rest = (self._rest + data).split(b"\x00")
        # a frame is never longer than ENCODED_LEN: older bytes of a run without delimiter are garbage
        self.bytes_dropped += max(len(rest) - ENCODED_LEN, 0)
        self._rest = rest[-ENCODED_LEN:]
        out = []
        for chunk in chunks:
            frame = decode_frame(chunk[-ENCODED_LEN:]) if len(chunk) >= ENCODED_LEN else None
            if frame is None:
                self.bad_chunks += bool(chunk)
                self.bytes_dropped += len(chunk)
                continue
            self.bytes_dropped += len(chunk) - ENCODED_LEN
            out.append(frame)
        self.frames += len(out)
        return out


# -- calibration -------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class HandleDeviceCalibration:
    """Encoder counts -> the perception's angles; written by ``milo calibrate handle``."""

    azimuth_zero_counts: float = 0.0
    """Azimuth counts with the handle straight ahead (its straight-back reading minus half a turn)."""
    azimuth_direction: int = 1
    """+1 when the azimuth counts grow as the handle swings counter-clockwise seen from above, else -1."""
    elevation_zero_counts: float = 0.0
    """Elevation counts with the handle horizontal."""
    elevation_direction: int = 1
    """+1 when the elevation counts grow as the handle is raised, else -1."""
    length_m: float = 1.0
    """Length set on the telescopic tube (not measured: set it again here when you change it)."""

    def __post_init__(self) -> None:
        for name in ("azimuth_direction", "elevation_direction"):
            if getattr(self, name) not in (1, -1):
                raise ValueError(f"handle calibration: {name} must be 1 or -1, got {getattr(self, name)!r}")
        for name in ("azimuth_zero_counts", "elevation_zero_counts", "length_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"handle calibration: {name} must be a finite number, got {getattr(self, name)!r}")

    def angles_rad(self, azimuth_counts: float, elevation_counts: float) -> tuple[float, float]:
        """(azimuth_rad in (-pi, pi], elevation_rad) of raw counts."""
        k = 2.0 * math.pi / COUNTS_PER_TURN
        az = math.remainder(self.azimuth_direction * (azimuth_counts - self.azimuth_zero_counts) * k, 2 * math.pi)
        el = math.remainder(self.elevation_direction * (elevation_counts - self.elevation_zero_counts) * k,
                            2 * math.pi)
        return az, el

    def save(self, path: str | os.PathLike[str], *, note: str = "") -> Path:
        """Write the calibration as YAML (``note`` becomes a comment line)."""
        import yaml

        p = Path(path).expanduser()
        p.parent.mkdir(parents=True, exist_ok=True)
        head = "# milo handle calibration (milo calibrate handle)" + (f"\n# {note}" if note else "")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        p.write_text(head + "\n" + yaml.safe_dump(values, sort_keys=False))
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> HandleDeviceCalibration:
        """Read a calibration file; ``HandleError`` names the file and what is wrong."""
        import yaml

        p = Path(path).expanduser()
        try:
            data = yaml.safe_load(p.read_text())
        except FileNotFoundError:
            raise HandleError(f"no handle calibration at {p}: run `milo calibrate handle --handle-port PORT`") from None
        except OSError as e:
            raise HandleError(f"handle calibration {p}: cannot read it ({e})") from e
        except yaml.YAMLError as e:
            raise HandleError(f"handle calibration {p}: not YAML ({yaml_problem(e)})") from e
        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - known:
            extra = sorted(set(data) - known) if isinstance(data, dict) else type(data).__name__
            raise HandleError(f"handle calibration {p}: unexpected {extra}; expected keys {sorted(known)}")
        try:
            return cls(**data)
        except (TypeError, ValueError) as e:
            raise HandleError(f"handle calibration {p}: {e}") from e


def calibration_path(path: str | os.PathLike[str] | None = None) -> Path:
    """The handle calibration file: ``path``, else ``$MILO_HANDLE_CALIBRATION``, else ``~/.config/milo/handle.yaml``."""
    return Path(path or os.environ.get(CALIBRATION_ENV) or DEFAULT_CALIBRATION_PATH).expanduser()


# -- the device, whatever its bus ----------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class HandleConfig:
    """Debounce, fault and timing settings of the handle device."""

    debounce_frames: int = 3
    """Consecutive frames a button must read down (after as many up) to count as one press."""
    stuck_s: float = 5.0
    """A button down this long is stuck (a stuck centre withholds the readings)."""
    first_frame_timeout_s: float = 1.0
    """``open`` waits this long for a valid frame (the firmware sends one every 10 ms)."""
    reopen_interval_s: float = 1.0
    """A lost serial port is tried again this often."""
    baud: int = 115_200
    """Serial speed (USB CDC ignores it; a USB-UART adapter does not)."""
    sample_hz: float = 100.0
    """``I2CHandle``'s sampling rate (the firmware's frame rate)."""


@dataclass(frozen=True, kw_only=True)
class HandleStatus:
    """What the handle device has done so far: for ``milo doctor``, the logs and the tests."""

    open: bool
    frames: int
    """Valid frames (or samples) read."""
    bad_chunks: int
    """Delimited chunks that held no valid frame."""
    bytes_dropped: int
    lost_frames: int
    """Frames missing by their sequence numbers."""
    stuck: tuple[DpadButton, ...]
    error: str | None
    """The newest problem (a lost port, an encoder without magnet, a stuck button); None when there is none."""


class _Debouncer:
    """Per button: pressed after ``frames`` consecutive down frames that follow as many up frames."""

    def __init__(self, frames: int, stuck_s: float) -> None:
        self.frames = frames
        self.stuck_s = stuck_s
        self.up_run = dict.fromkeys(BUTTON_BITS, 0)
        self.down_run = dict.fromkeys(BUTTON_BITS, 0)
        self.armed = dict.fromkeys(BUTTON_BITS, False)
        self.down_since: dict[DpadButton, float] = {}
        self.stuck: set[DpadButton] = set()

    def update(self, buttons: int, now_s: float) -> tuple[list[DpadButton], list[DpadButton]]:
        """(buttons pressed by this frame, buttons that became stuck with it)."""
        pressed, stuck = [], []
        for name, bit in BUTTON_BITS.items():
            if buttons >> bit & 1:
                self.up_run[name] = 0
                self.down_run[name] += 1
                since = self.down_since.setdefault(name, now_s)
                if self.armed[name] and self.down_run[name] >= self.frames:
                    self.armed[name] = False
                    pressed.append(name)
                if name not in self.stuck and now_s - since >= self.stuck_s:
                    self.stuck.add(name)
                    stuck.append(name)
            else:
                self.down_run[name] = 0
                self.down_since.pop(name, None)
                self.stuck.discard(name)
                self.up_run[name] += 1
                self.armed[name] = self.armed[name] or self.up_run[name] >= self.frames
        return pressed, stuck


class _HandleDevice(ABC):
    """Frames -> calibrated readings, debounced presses, stuck buttons and sequence gaps (any bus)."""

    def __init__(self, clock: Clock | None, calibration: HandleDeviceCalibration | None,
                 config: HandleConfig | None) -> None:
        self.clock = clock or RealClock()
        self.calibration = calibration or HandleDeviceCalibration()
        self.config = cfg = config or HandleConfig()
        if cfg.debounce_frames < 1:
            raise ValueError(f"HandleConfig.debounce_frames must be at least 1, got {cfg.debounce_frames}")
        self._lock = threading.RLock()
        self._debounce = _Debouncer(cfg.debounce_frames, cfg.stuck_s)
        self._newest: HandleReading | None = None
        self._fresh: HandleReading | None = None
        self._raw: HandleFrame | None = None
        self._presses: list[DpadPress] = []
        self._last_seq: int | None = None
        self.lost_frames = 0
        self.frames = 0
        self._problems: dict[str, str] = {}
        """Active problems by kind (port, encoder, stuck:BUTTON), oldest first."""
        self.name = "handle"

    @property
    def error(self) -> str | None:
        """The newest active problem, None when there is none."""
        return next(reversed(self._problems.values()), None)

    def _take(self, frame: HandleFrame, now_s: float) -> None:
        """One frame, in arrival order (call with the lock held)."""
        self.frames += 1
        if self._last_seq is not None:
            self.lost_frames += (frame.seq - self._last_seq - 1) & 0xFFFF
        self._last_seq = frame.seq
        self._raw = frame
        pressed, stuck = self._debounce.update(frame.buttons, now_s)
        self._presses.extend(DpadPress(button=b, stamp_s=now_s) for b in pressed)
        for b in stuck:
            self._problem(f"stuck:{b}", f"{self.name}: the {b} button has been down for {self.config.stuck_s:.0f} s: "
                          "stuck? free the switch" + (" (the robot stays stopped: centre is the pause)"
                                                      if b == "center" else "; it is ignored until released"))
        for b in BUTTON_BITS:
            if b not in self._debounce.stuck:
                self._problems.pop(f"stuck:{b}", None)
        missing = [n for n, c in (("azimuth", frame.azimuth_counts), ("elevation", frame.elevation_counts))
                   if c == NO_ENCODER]
        if missing:
            self._problem("encoder", f"{self.name}: the {' and '.join(missing)} encoder does not answer or sees no "
                          "magnet: check its wiring and the magnet's gap (0.5-3 mm)")
            return
        self._problems.pop("encoder", None)
        if "center" in self._debounce.stuck:
            return
        az, el = self.calibration.angles_rad(frame.azimuth_counts, frame.elevation_counts)
        self._newest = self._fresh = HandleReading(azimuth_rad=az, elevation_rad=el,
                                                   length_m=self.calibration.length_m, stamp_s=now_s)

    def _problem(self, kind: str, text: str) -> None:
        if self._problems.get(kind) != text:
            log.warning(text)
        self._problems.pop(kind, None)
        self._problems[kind] = text

    def _poll(self) -> None:  # noqa: B027 (the I2C device's thread samples; only serial reads on demand)
        """Read what the bus has (serial: the bytes waiting; I2C: nothing, its thread samples)."""

    def read(self) -> tuple[HandleReading | None, list[DpadPress]]:
        """(the newest reading that arrived since the last call or None, the D-pad presses since the last
        call, oldest first); never blocks."""
        with self._lock:
            self._poll()
            fresh, self._fresh = self._fresh, None
            presses, self._presses = self._presses, []
            return fresh, presses

    def handle(self) -> HandleReading | None:
        """Newest reading (its stamp says how old it is)."""
        with self._lock:
            self._poll()
            return self._newest

    def drain_dpad(self) -> list[DpadPress]:
        """D-pad presses since the last call, oldest first."""
        with self._lock:
            self._poll()
            presses, self._presses = self._presses, []
            return presses

    def raw(self) -> HandleFrame | None:
        """Newest frame as read (raw counts: what ``milo calibrate handle`` averages)."""
        with self._lock:
            self._poll()
            return self._raw

    @abstractmethod
    def _counts(self) -> tuple[int, int, int]:
        """(bad chunks, bytes dropped, 1 if the bus is open else 0)."""

    def status(self) -> HandleStatus:
        with self._lock:
            bad, dropped, is_open = self._counts()
            return HandleStatus(open=bool(is_open), frames=self.frames, bad_chunks=bad, bytes_dropped=dropped,
                                lost_frames=self.lost_frames, stuck=tuple(sorted(self._debounce.stuck)),
                                error=self.error)

    def _wait_first_frame(self, what: str) -> None:
        """Block until one valid frame has come, or raise ``HandleError`` saying what was seen instead."""
        deadline = time.monotonic() + self.config.first_frame_timeout_s
        while time.monotonic() < deadline:
            if self.raw() is not None:
                return
            time.sleep(0.005)
        bad, dropped, _ = self._counts()
        self.close()
        if dropped or bad:
            raise HandleError(f"{what}: {dropped} bytes but no valid handle frame in "
                              f"{self.config.first_frame_timeout_s:.1f} s: wrong port, or the firmware in "
                              "firmware/ is not on the board (docs/robot.md, 'The handle')")
        raise HandleError(f"{what}: no handle frame in {self.config.first_frame_timeout_s:.1f} s: wrong port, "
                          "or the board is not powered or not flashed (`milo doctor` lists serial ports)")

    @abstractmethod
    def open(self) -> _HandleDevice:
        """Open the bus and check the device answers; ``HandleError`` says what to do."""

    @abstractmethod
    def close(self) -> None:
        """Release the bus; safe to call twice."""

    def __enter__(self) -> _HandleDevice:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- USB serial ------------------------------------------------------------------------------


class SerialLike(Protocol):
    """The part of a pyserial port the handle uses."""

    in_waiting: int
    timeout: float | None

    def read(self, size: int = 1) -> bytes: ...

    def close(self) -> None: ...


class SerialHandle(_HandleDevice):
    """The handle's microcontroller on USB serial; see the module docstring.

    Args:
        port: a device path (``/dev/ttyACM0``, a pyserial URL such as ``loop://``) or an already open
            pyserial port (then a lost port is not reopened: the caller owns it).
        clock: the backend's clock, which stamps the readings and presses.
    """

    def __init__(self, port: str | SerialLike, *, clock: Clock | None = None,
                 calibration: HandleDeviceCalibration | None = None, config: HandleConfig | None = None) -> None:
        super().__init__(clock, calibration, config)
        self.path = port if isinstance(port, str) else None
        self.name = f"handle on {self.path or getattr(port, 'port', None) or 'an open port'}"
        self._given = None if isinstance(port, str) else port
        self._port: SerialLike | None = None
        self._decoder = FrameDecoder()
        self._next_open_s = 0.0

    def _open_port(self) -> SerialLike:
        import serial

        if self._given is not None:
            return self._given
        return serial.serial_for_url(self.path, baudrate=self.config.baud, timeout=0)

    def open(self) -> SerialHandle:
        """Open the port and wait for the first valid frame; ``HandleError`` says what to do."""
        try:
            import serial
        except ModuleNotFoundError:
            raise HandleError("the handle needs pyserial: pip install -e '.[go2]'") from None
        with self._lock:
            try:
                self._port = self._open_port()
            except (serial.SerialException, OSError, ValueError) as e:
                raise HandleError(f"cannot open the handle's port {self.path}: {e}: check the cable and the port "
                                  "name (`milo doctor` lists serial ports)") from e
            self._port.timeout = 0
        self._wait_first_frame(self.name)
        return self

    def _poll(self) -> None:
        import serial

        now = self.clock.now()
        if self._port is None:
            if self.path is None or now < self._next_open_s or self._given is not None:
                return
            self._next_open_s = now + self.config.reopen_interval_s
            try:
                self._port = self._open_port()
            except (serial.SerialException, OSError, ValueError):
                return
            log.warning("%s: the port is back", self.name)
            self._decoder = FrameDecoder()
            self._debounce = _Debouncer(self.config.debounce_frames, self.config.stuck_s)
            self._last_seq = None
            self._problems.pop("port", None)
        try:
            waiting = self._port.in_waiting
            data = self._port.read(waiting) if waiting else b""
        except (serial.SerialException, OSError) as e:
            self._problem("port", f"{self.name}: lost the port ({e}): cable pulled? plug it back in; the robot "
                          "stays stopped until the handle is back and centre is pressed")
            self._drop_port()
            self._next_open_s = now + self.config.reopen_interval_s
            return
        if data:
            for frame in self._decoder.feed(data):
                self._take(frame, now)

    def _drop_port(self) -> None:
        port, self._port = self._port, None
        if port is not None and port is not self._given:
            try:
                port.close()
            except Exception as e:  # a dead device may fail to close; it is gone either way
                log.debug("closing %s: %s", self.name, e)

    def _counts(self) -> tuple[int, int, int]:
        return self._decoder.bad_chunks, self._decoder.bytes_dropped, int(self._port is not None)

    def close(self) -> None:
        with self._lock:
            self._drop_port()
            self._given = None


# -- I2C on the onboard computer ---------------------------------------------------------------


class I2CBus(Protocol):
    """The part of ``smbus2.SMBus`` the handle uses."""

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]: ...

    def read_byte_data(self, i2c_addr: int, register: int) -> int: ...

    def read_byte(self, i2c_addr: int) -> int: ...

    def close(self) -> None: ...


@dataclass(frozen=True, kw_only=True)
class I2CBuses:
    """Which I2C buses (``/dev/i2c-N``) the handle's chips are on: one AS5600 per bus (its address is fixed)."""

    azimuth_bus: int
    elevation_bus: int
    dpad_bus: int = -1
    """Bus of the D-pad's PCF8574 (-1: the elevation encoder's bus)."""
    dpad_address: int = PCF8574_ADDRESS


class I2CHandle(_HandleDevice):
    """Encoders and D-pad on the onboard computer's I2C, sampled by a thread at ``sample_hz``."""

    def __init__(self, buses: I2CBuses, *, clock: Clock | None = None,
                 calibration: HandleDeviceCalibration | None = None, config: HandleConfig | None = None,
                 bus_factory: Callable[[int], I2CBus] | None = None) -> None:
        super().__init__(clock, calibration, config)
        self.buses = buses
        self.name = f"handle on I2C buses {buses.azimuth_bus}/{buses.elevation_bus}"
        self._factory = bus_factory
        self._open: dict[int, I2CBus] = {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._seq = 0

    def open(self) -> I2CHandle:
        """Open the buses, check every chip answers, start sampling; ``HandleError`` says what to do."""
        factory = self._factory
        if factory is None:
            try:
                from smbus2 import SMBus
            except ModuleNotFoundError:
                raise HandleError("the I2C handle needs smbus2: pip install -e '.[go2]'") from None
            factory = SMBus
        b = self.buses
        dpad_bus = b.elevation_bus if b.dpad_bus < 0 else b.dpad_bus
        try:
            for n in {b.azimuth_bus, b.elevation_bus, dpad_bus}:
                self._open[n] = factory(n)
        except OSError as e:
            self.close()
            raise HandleError(f"cannot open I2C bus: {e}: check /dev/i2c-* exists and you are in the i2c group") from e
        self._dpad_bus = dpad_bus
        with self._lock:
            self._sample()
        if self.frames == 0:
            error = self.error
            self.close()
            raise HandleError(error or f"{self.name}: no reading")
        self._thread = threading.Thread(target=self._run, name="milo-handle-i2c", daemon=True)
        self._thread.start()
        return self

    def _encoder(self, bus: int, what: str) -> int:
        dev = self._open[bus]
        try:
            if not dev.read_byte_data(AS5600_ADDRESS, AS5600_STATUS) & AS5600_MAGNET_DETECTED:
                return NO_ENCODER
            hi, lo = dev.read_i2c_block_data(AS5600_ADDRESS, AS5600_ANGLE, 2)
        except OSError as e:
            raise HandleError(f"{self.name}: the {what} encoder (AS5600 at 0x36 on bus {bus}) does not answer "
                              f"({e}): check its wiring and power") from e
        return (hi << 8 | lo) & 0x0FFF

    def _sample(self) -> None:
        b = self.buses
        try:
            az = self._encoder(b.azimuth_bus, "azimuth")
            el = self._encoder(b.elevation_bus, "elevation")
            try:
                port = self._open[self._dpad_bus].read_byte(b.dpad_address)
            except OSError as e:
                raise HandleError(f"{self.name}: the D-pad's PCF8574 at {b.dpad_address:#x} on bus {self._dpad_bus} "
                                  f"does not answer ({e}): check its wiring") from e
        except HandleError as e:
            self._problem("bus", str(e))
            return
        self._problems.pop("bus", None)
        self._seq = (self._seq + 1) & 0xFFFF
        buttons = ~port & (1 << len(BUTTON_BITS)) - 1  # active low: a pressed switch pulls its pin to ground
        self._take(HandleFrame(self._seq, az, el, buttons), self.clock.now())

    def _run(self) -> None:
        period = 1.0 / self.config.sample_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                self._sample()
            next_t += period
            self._stop.wait(max(next_t - time.monotonic(), 0.0))

    def _counts(self) -> tuple[int, int, int]:
        return 0, 0, int(bool(self._open))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        for dev in self._open.values():
            dev.close()
        self._open.clear()


# -- command line ------------------------------------------------------------------------------


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The handle device's options (``--handle-port``, ``--handle-i2c``, ``--handle-calibration``)."""
    g = parser.add_argument_group("handle device (real robot)")
    g.add_argument("--handle-port", default=None,
                   help=f"the handle's microcontroller: serial device, e.g. /dev/ttyACM0 (default: ${PORT_ENV})")
    g.add_argument("--handle-i2c", default=None, metavar="AZ,EL[,DPAD]",
                   help="instead: the encoders on the onboard computer's I2C buses AZ and EL, the D-pad's PCF8574 "
                        "on bus DPAD (default EL)")
    g.add_argument("--handle-calibration", default=None,
                   help=f"handle calibration file (default: ${CALIBRATION_ENV} or {DEFAULT_CALIBRATION_PATH})")


def handle_from_cli(args: argparse.Namespace, *, clock: Clock) -> SerialHandle | I2CHandle:
    """The handle device the options name (not opened yet); ``HandleError`` when none is named or the
    calibration is missing."""
    calibration = HandleDeviceCalibration.load(calibration_path(getattr(args, "handle_calibration", None)))
    i2c = getattr(args, "handle_i2c", None)
    if i2c:
        try:
            nums = [int(v) for v in i2c.split(",")]
            buses = I2CBuses(azimuth_bus=nums[0], elevation_bus=nums[1], dpad_bus=nums[2] if len(nums) > 2 else -1)
        except (ValueError, IndexError):
            raise HandleError(f"--handle-i2c {i2c!r}: expected AZ,EL[,DPAD] bus numbers, e.g. 1,7") from None
        return I2CHandle(buses, clock=clock, calibration=calibration)
    port = getattr(args, "handle_port", None) or os.environ.get(PORT_ENV)
    if not port:
        raise HandleError(f"no handle device: pass --handle-port /dev/ttyACM0 (or set ${PORT_ENV}), or --handle-i2c")
    return SerialHandle(port, clock=clock, calibration=calibration)


def describe(device: Any) -> dict[str, Any]:
    """JSON-ready identity of a handle device for the recording."""
    cal = getattr(device, "calibration", None)
    return {"device": getattr(device, "name", type(device).__name__),
            "calibration": {f.name: getattr(cal, f.name) for f in fields(cal)} if cal is not None else None}
