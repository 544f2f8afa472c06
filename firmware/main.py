"""Milo's handle firmware for an RP2040 board (Raspberry Pi Pico) in MicroPython.

Reads two AS5600 magnetic encoders, one per I2C bus (their address 0x36 is fixed), and the 5-way
D-pad switch, and sends one frame every 10 ms over USB serial (``milo_frame.py``; the onboard
computer parses it with ``milo.robot.handle.SerialHandle``). Wiring (docs/robot.md, "The handle"):

- azimuth AS5600: SDA GP4, SCL GP5 (I2C0); elevation AS5600: SDA GP6, SCL GP7 (I2C1); both on 3V3 and GND,
  DIR to GND;
- D-pad: centre GP10, up GP11, down GP12, left GP13, right GP14, common to GND (internal pull-ups).

The host debounces; the board only samples. An encoder that does not answer or sees no magnet is
sent as 0xFFFF (the host then withholds the readings and the robot stops). A watchdog restarts the
board if the loop hangs (e.g. a locked I2C bus): the frames pause, the handle goes stale, the robot
stops, and the frames resume after the restart.
"""

import sys
import time

from machine import I2C, WDT, Pin
from milo_frame import NO_ENCODER, encode_frame

PERIOD_MS = 10
AS5600 = 0x36
ANGLE = 0x0E
STATUS = 0x0B
MAGNET_DETECTED = 0x20
BUTTON_PINS = (10, 11, 12, 13, 14)
"""centre, up, down, left, right: bits 0-4 of the frame's buttons byte."""

azimuth_bus = I2C(0, sda=Pin(4), scl=Pin(5), freq=400_000)
elevation_bus = I2C(1, sda=Pin(6), scl=Pin(7), freq=400_000)
buttons = [Pin(n, Pin.IN, Pin.PULL_UP) for n in BUTTON_PINS]
led = Pin("LED", Pin.OUT)
out = sys.stdout.buffer


def read_encoder(bus):
    """12-bit angle counts, or NO_ENCODER when the chip does not answer or sees no magnet."""
    try:
        if not bus.readfrom_mem(AS5600, STATUS, 1)[0] & MAGNET_DETECTED:
            return NO_ENCODER
        hi, lo = bus.readfrom_mem(AS5600, ANGLE, 2)
    except OSError:
        return NO_ENCODER
    return (hi << 8 | lo) & 0x0FFF


def read_buttons():
    """Bit k set when button k is down (a pressed switch pulls its pin to ground)."""
    mask = 0
    for k, pin in enumerate(buttons):
        if not pin.value():
            mask |= 1 << k
    return mask


def main():
    wdt = WDT(timeout=500)
    seq = 0
    deadline = time.ticks_ms()
    while True:
        frame = encode_frame(seq, read_encoder(azimuth_bus), read_encoder(elevation_bus), read_buttons())
        out.write(frame)
        seq = (seq + 1) & 0xFFFF
        led.value(seq >> 5 & 1)  # blinks at ~1.6 Hz while frames go out
        wdt.feed()
        deadline = time.ticks_add(deadline, PERIOD_MS)
        wait = time.ticks_diff(deadline, time.ticks_ms())
        if wait > 0:
            time.sleep_ms(wait)
        else:
            deadline = time.ticks_ms()


main()
