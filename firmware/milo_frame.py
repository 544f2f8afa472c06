"""The handle's serial frame, in MicroPython (also imported by the tests, which check it against
``milo.robot.handle.encode_frame`` byte for byte).

A 10-byte little-endian payload, COBS-encoded, then a 0x00 delimiter (12 bytes on the wire):
magic 0x4D | seq u16 | azimuth counts u16 | elevation counts u16 | buttons u8 | CRC-16/CCITT-FALSE u16.
"""

import struct

MAGIC = 0x4D
NO_ENCODER = 0xFFFF


def crc16(data):
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data):
    """Consistent Overhead Byte Stuffing: the payload without any 0x00 byte."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out.extend(block)
            block = bytearray()
            continue
        block.append(byte)
        if len(block) == 254:
            out.append(255)
            out.extend(block)
            block = bytearray()
    out.append(len(block) + 1)
    out.extend(block)
    return bytes(out)


def encode_frame(seq, azimuth_counts, elevation_counts, buttons):
    """One frame, delimiter included."""
    body = struct.pack("<BHHHB", MAGIC, seq & 0xFFFF, azimuth_counts, elevation_counts, buttons)
    return cobs_encode(body + struct.pack("<H", crc16(body))) + b"\x00"
