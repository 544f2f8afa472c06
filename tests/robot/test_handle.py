"""The handle device: frames, debounce, stuck buttons, a pulled cable, garbage on the line, the I2C
alternative and the firmware's own frame code (against pyserial's loopback port and a fake bus)."""

from __future__ import annotations

import importlib.util
import math
import random
import threading
import time
from pathlib import Path

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from milo.perception.handle import estimate_handler
from milo.robot.base import SimClock
from milo.robot.handle import (
    AS5600_ADDRESS,
    AS5600_ANGLE,
    AS5600_MAGNET_DETECTED,
    AS5600_STATUS,
    NO_ENCODER,
    FrameDecoder,
    HandleConfig,
    HandleDeviceCalibration,
    HandleError,
    HandleFrame,
    I2CBuses,
    I2CHandle,
    SerialHandle,
    buttons_mask,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
)

ROOT = Path(__file__).resolve().parents[2]
BACK_RIGHT = HandleDeviceCalibration(azimuth_zero_counts=100.0, azimuth_direction=-1, elevation_zero_counts=3000.0,
                                     elevation_direction=1, length_m=1.0)
"""A calibration with an offset and a reversed azimuth encoder."""


def counts_for(cal: HandleDeviceCalibration, azimuth_rad: float, elevation_rad: float) -> tuple[int, int]:
    """The raw counts a handle at these angles reads through ``cal``."""
    k = 4096 / (2 * math.pi)
    az = round(cal.azimuth_zero_counts + cal.azimuth_direction * azimuth_rad * k) % 4096
    el = round(cal.elevation_zero_counts + cal.elevation_direction * elevation_rad * k) % 4096
    return az, el


class FakeFirmware:
    """The board's main loop on the host: one frame every ``period_s`` into a pyserial port."""

    def __init__(self, port, *, azimuth_counts=1000, elevation_counts=400, period_s=0.01) -> None:
        self.port = port
        self.azimuth_counts = azimuth_counts
        self.elevation_counts = elevation_counts
        self.buttons = 0
        self.period_s = period_s
        self.seq = 0
        self.running = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> FakeFirmware:
        self._thread.start()
        return self

    def frame(self) -> bytes:
        self.seq += 1
        return encode_frame(seq=self.seq, azimuth_counts=self.azimuth_counts, elevation_counts=self.elevation_counts,
                            buttons=self.buttons)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            if self.running:
                self.port.write(self.frame())

    def press(self, button: str, hold_s: float = 0.15) -> None:
        """Hold ``button`` down for ``hold_s`` (returns at once)."""
        self.buttons = buttons_mask(button)
        threading.Timer(hold_s, setattr, (self, "buttons", 0)).start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


_SERIAL_FOR_URL = serial.serial_for_url
"""pyserial's own, kept before a test replaces it."""


def _loop_port():
    return _SERIAL_FOR_URL("loop://", timeout=0)


def _feed(port, frames: list[bytes]) -> None:
    for f in frames:
        port.write(f)


# -- frames --------------------------------------------------------------------------------


@given(st.binary(max_size=600))
@settings(max_examples=200, deadline=None)
def test_cobs_round_trips_and_never_emits_the_delimiter(data):
    enc = cobs_encode(data)
    assert b"\x00" not in enc
    assert cobs_decode(enc) == data


@given(st.integers(0, 0xFFFF), st.integers(0, 4095), st.integers(0, 4095), st.integers(0, 31))
@settings(max_examples=200, deadline=None)
def test_a_frame_is_12_bytes_and_decodes_to_what_was_sent(seq, az, el, buttons):
    f = encode_frame(seq=seq, azimuth_counts=az, elevation_counts=el, buttons=buttons)
    assert len(f) == 12 and f[-1] == 0 and b"\x00" not in f[:-1]
    assert decode_frame(f[:-1]) == HandleFrame(seq, az, el, buttons)


def test_the_firmware_sends_the_same_bytes_as_encode_frame():
    spec = importlib.util.spec_from_file_location("milo_frame", ROOT / "firmware" / "milo_frame.py")
    fw = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fw)
    rng = random.Random(0)
    for _ in range(500):
        args = rng.randrange(0x10000), rng.randrange(4096), rng.choice([rng.randrange(4096), NO_ENCODER]), \
            rng.randrange(32)
        assert fw.encode_frame(*args) == encode_frame(seq=args[0], azimuth_counts=args[1], elevation_counts=args[2],
                                                      buttons=args[3])
    assert fw.NO_ENCODER == NO_ENCODER


def test_random_bytes_between_frames_lose_no_frame_and_corruption_loses_only_the_frames_it_touches():
    rng = random.Random(1)
    frames = [encode_frame(seq=k, azimuth_counts=rng.randrange(4096), elevation_counts=rng.randrange(4096),
                           buttons=rng.randrange(32)) for k in range(3000)]
    stream = bytearray()
    touched: set[int] = set()
    for k, f in enumerate(frames):
        if rng.random() < 0.3:  # garbage between frames, zeros included
            stream += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        if rng.random() < 0.05:  # a corrupted byte inside this frame (its delimiter kept)
            f = bytearray(f)
            i = rng.randrange(len(f) - 1)
            f[i] ^= 1 << rng.randrange(8)
            touched.add(k)
        stream += f
    dec = FrameDecoder()
    got = []
    for i in range(0, len(stream), 37):  # cut anywhere
        got += dec.feed(bytes(stream[i:i + 37]))
    assert [f.seq for f in got] == [k for k in range(len(frames)) if k not in touched]
    assert dec.frames == len(frames) - len(touched) and dec.bad_chunks > 0 and dec.bytes_dropped > 0


def test_more_than_200_readings_a_second_are_parsed():
    """One 2-core machine: the decoder alone, and the whole path through a loopback port."""
    frames = b"".join(encode_frame(seq=k, azimuth_counts=k % 4096, elevation_counts=400, buttons=0)
                      for k in range(20_000))
    dec = FrameDecoder()
    t0 = time.perf_counter()
    n = sum(len(dec.feed(frames[i:i + 1200])) for i in range(0, len(frames), 1200))  # 100-frame batches
    decoder_rate = n / (time.perf_counter() - t0)
    port = _loop_port()
    fw = FakeFirmware(port, period_s=0.0005).start()
    h = SerialHandle(port, clock=SimClock(), calibration=BACK_RIGHT).open()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 1.0:
        h.read()
        time.sleep(0.005)
    end_to_end = h.status().frames / (time.perf_counter() - t0)
    fw.stop()
    print(f"handle frames parsed: decoder {decoder_rate:,.0f}/s, loop:// port end to end {end_to_end:,.0f}/s")
    assert decoder_rate >= 200 and end_to_end >= 200


# -- readings and the D-pad ------------------------------------------------------------------


def test_readings_are_calibrated_stamped_and_valid_for_the_perception():
    clock = SimClock(3.0)
    port = _loop_port()
    az, el = counts_for(BACK_RIGHT, -2.5, 0.5)
    _feed(port, [encode_frame(seq=k, azimuth_counts=az, elevation_counts=el, buttons=0) for k in range(5)])
    h = SerialHandle(port, clock=clock, calibration=BACK_RIGHT).open()
    reading, presses = h.read()
    assert presses == [] and reading is not None and reading.stamp_s == 3.0
    assert reading.azimuth_rad == pytest.approx(-2.5, abs=2e-3)
    assert reading.elevation_rad == pytest.approx(0.5, abs=2e-3)
    assert reading.length_m == 1.0
    assert estimate_handler(reading).xy_body_m[0] < 0  # behind the robot, to its right
    assert h.read()[0] is None and h.handle() is reading  # read(): only new ones; handle(): the newest
    assert h.status().frames == 5 and h.status().lost_frames == 0


def test_debounce_one_press_per_push_no_blips_no_repeats_none_held_from_the_start():
    clock = SimClock()
    port = _loop_port()
    seq = iter(range(10_000))

    def frames(buttons: int, n: int) -> None:
        _feed(port, [encode_frame(seq=next(seq), azimuth_counts=1, elevation_counts=1, buttons=buttons)
                     for _ in range(n)])

    frames(buttons_mask("up"), 5)  # held since the start: not a press
    h = SerialHandle(port, clock=clock, config=HandleConfig(debounce_frames=3)).open()
    assert h.drain_dpad() == []
    frames(0, 3)
    frames(buttons_mask("center"), 2)  # a 20 ms blip
    frames(0, 3)
    assert h.drain_dpad() == []
    frames(buttons_mask("center"), 50)  # held 0.5 s: one press
    frames(0, 2)
    frames(buttons_mask("center"), 3)  # up only 2 frames in between: the same push
    frames(0, 3)
    frames(buttons_mask("left"), 3)
    presses = h.drain_dpad()
    assert [p.button for p in presses] == ["center", "left"]
    assert h.drain_dpad() == []


def test_a_stuck_centre_withholds_readings_a_stuck_arrow_only_stops_counting():
    clock = SimClock()
    port = _loop_port()
    seq = iter(range(10_000))
    h = SerialHandle(port, clock=clock, config=HandleConfig(stuck_s=1.0))

    def step(buttons: int, dt_s: float) -> None:
        clock.advance(clock.now() + dt_s)
        _feed(port, [encode_frame(seq=next(seq), azimuth_counts=1, elevation_counts=1, buttons=buttons)] * 3)
        h.read()

    _feed(port, [encode_frame(seq=next(seq), azimuth_counts=1, elevation_counts=1, buttons=0)] * 3)
    h.open()
    step(buttons_mask("up"), 0.1)
    for _ in range(12):
        step(buttons_mask("up"), 0.1)
    assert h.status().stuck == ("up",) and "up button" in h.status().error
    assert h.handle().stamp_s == pytest.approx(clock.now())  # readings continue
    step(0, 0.1)
    assert h.status().stuck == () and h.status().error is None
    for _ in range(13):
        step(buttons_mask("center"), 0.1)
    frozen = h.handle().stamp_s
    step(buttons_mask("center"), 0.1)
    assert h.status().stuck == ("center",) and "stays stopped" in h.status().error
    assert h.handle().stamp_s == frozen < clock.now()  # the handle goes stale: the runtime stops
    step(0, 0.1)
    assert h.handle().stamp_s == pytest.approx(clock.now())


class _Unpluggable:
    """A loopback port whose cable can be pulled (reads raise as a vanished USB device does)."""

    def __init__(self) -> None:
        self.inner = _loop_port()
        self.pulled = False
        self.timeout = 0

    @property
    def in_waiting(self) -> int:
        if self.pulled:
            raise serial.SerialException("device reports readiness to read but returned no data")
        return self.inner.in_waiting

    def read(self, size: int = 1) -> bytes:
        return self.inner.read(size)

    def write(self, data: bytes) -> int:
        return 0 if self.pulled else self.inner.write(data)

    def close(self) -> None:
        pass


def test_a_pulled_cable_makes_the_handle_stale_and_a_replugged_one_comes_back(monkeypatch):
    clock = SimClock()
    plugged: list[_Unpluggable] = [_Unpluggable()]

    def open_port(*args, **kwargs):
        if not plugged:
            raise serial.SerialException("could not open port /dev/ttyACM0: No such file or directory")
        return plugged[-1]

    monkeypatch.setattr(serial, "serial_for_url", open_port)
    h = SerialHandle("/dev/ttyACM0", clock=clock, calibration=BACK_RIGHT, config=HandleConfig(reopen_interval_s=0.5))
    fw = FakeFirmware(plugged[-1]).start()
    h.open()
    assert h.handle() is not None
    plugged.pop().pulled = True
    fw.stop()
    clock.advance(1.0)
    last = h.handle().stamp_s
    for t_s in (1.5, 2.0, 2.5):  # tried again every 0.5 s, in vain
        clock.advance(t_s)
        assert h.handle().stamp_s == last
    assert "cable pulled" in h.status().error and not h.status().open
    plugged.append(_Unpluggable())  # plugged in again
    fw = FakeFirmware(plugged[-1]).start()
    clock.advance(3.0)
    h.handle()  # reopened
    time.sleep(0.05)
    assert h.handle().stamp_s == 3.0 and h.status().open and h.status().error is None
    fw.stop()


def test_the_wrong_port_says_so_in_one_line():
    with pytest.raises(HandleError, match=r"no handle frame in 0\.2 s: wrong port"):
        SerialHandle(_loop_port(), config=HandleConfig(first_frame_timeout_s=0.2)).open()
    noisy = _loop_port()
    noisy.write(bytes(random.Random(2).randrange(256) for _ in range(300)))
    with pytest.raises(HandleError, match="bytes but no valid handle frame"):
        SerialHandle(noisy, config=HandleConfig(first_frame_timeout_s=0.2)).open()
    with pytest.raises(HandleError, match="cannot open the handle's port /dev/ttyMILO_NONE") as e:
        SerialHandle("/dev/ttyMILO_NONE").open()
    assert "\n" not in str(e.value)


def test_an_encoder_without_magnet_withholds_readings_and_says_which():
    port = _loop_port()
    _feed(port, [encode_frame(seq=k, azimuth_counts=5, elevation_counts=NO_ENCODER, buttons=0) for k in range(3)])
    h = SerialHandle(port).open()
    assert h.handle() is None and "elevation encoder" in h.status().error


# -- calibration ------------------------------------------------------------------------------


def test_calibration_round_trips_and_bad_files_name_the_fix(tmp_path):
    path = BACK_RIGHT.save(tmp_path / "handle.yaml", note="test")
    assert HandleDeviceCalibration.load(path) == BACK_RIGHT
    assert BACK_RIGHT.angles_rad(*counts_for(BACK_RIGHT, math.pi - 0.3, 0.2)) == pytest.approx((math.pi - 0.3, 0.2),
                                                                                                abs=2e-3)
    with pytest.raises(HandleError, match="run `milo calibrate handle"):
        HandleDeviceCalibration.load(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("azimuth_zero_count: 3\n")
    with pytest.raises(HandleError, match="unexpected \\['azimuth_zero_count'\\]"):
        HandleDeviceCalibration.load(tmp_path / "bad.yaml")
    (tmp_path / "dir.yaml").write_text("azimuth_direction: 2\n")
    with pytest.raises(HandleError, match="azimuth_direction must be 1 or -1"):
        HandleDeviceCalibration.load(tmp_path / "dir.yaml")


# -- the I2C alternative -----------------------------------------------------------------------


class FakeBus:
    """An I2C bus holding an AS5600 (0x36) and maybe a PCF8574 (0x20), as smbus2 talks to them."""

    def __init__(self, angle_counts: int = 0, dpad: bool = False) -> None:
        self.angle_counts = angle_counts
        self.magnet = True
        self.dpad_port = 0xFF if dpad else None
        self.dead = False

    def _check(self) -> None:
        if self.dead:
            raise OSError(121, "Remote I/O error")

    def read_byte_data(self, addr: int, reg: int) -> int:
        self._check()
        assert (addr, reg) == (AS5600_ADDRESS, AS5600_STATUS)
        return AS5600_MAGNET_DETECTED if self.magnet else 0

    def read_i2c_block_data(self, addr: int, reg: int, n: int) -> list[int]:
        self._check()
        assert (addr, reg, n) == (AS5600_ADDRESS, AS5600_ANGLE, 2)
        return [self.angle_counts >> 8, self.angle_counts & 0xFF]

    def read_byte(self, addr: int) -> int:
        self._check()
        if self.dpad_port is None or addr != 0x20:
            raise OSError(121, "Remote I/O error")
        return self.dpad_port

    def close(self) -> None:
        pass


def test_the_i2c_handle_reads_encoders_and_dpad_and_names_a_dead_chip():
    az, el = counts_for(BACK_RIGHT, -2.4, 0.6)
    buses = {1: FakeBus(az), 7: FakeBus(el, dpad=True)}
    h = I2CHandle(I2CBuses(azimuth_bus=1, elevation_bus=7), clock=SimClock(), calibration=BACK_RIGHT,
                  bus_factory=buses.__getitem__, config=HandleConfig(sample_hz=500.0)).open()
    try:
        reading = h.handle()
        assert reading.azimuth_rad == pytest.approx(-2.4, abs=2e-3) and reading.elevation_rad == pytest.approx(0.6,
                                                                                                                abs=2e-3)
        time.sleep(0.05)
        buses[7].dpad_port = 0xFF & ~(1 << 4)  # right pulled low
        time.sleep(0.05)
        buses[7].dpad_port = 0xFF
        time.sleep(0.05)
        assert [p.button for p in h.drain_dpad()] == ["right"]
        buses[1].magnet = False
        time.sleep(0.05)
        assert "azimuth encoder" in h.status().error
        buses[1].magnet = True
        buses[7].dead = True
        time.sleep(0.05)
        assert "bus 7" in h.status().error
    finally:
        h.close()
    with pytest.raises(HandleError, match="the D-pad's PCF8574 at 0x20 on bus 7 does not answer"):
        I2CHandle(I2CBuses(azimuth_bus=1, elevation_bus=7), bus_factory={1: FakeBus(1), 7: FakeBus(2)}.__getitem__
                  ).open()
