"""OpenIGTLink version 1 messages: the header, STRING, TRANSFORM and STATUS.

The wire format (all integers and floats big-endian):

header, 58 bytes::

    version     uint16      1
    type        char[12]    e.g. "STRING", "TRANSFORM", "STATUS", "GET_STATUS"
    device name char[20]    e.g. "CMD_0001", "CURRENT_POSITION"
    timestamp   uint64      seconds << 32 | fraction of a second (units of 2**-32 s)
    body size   uint64      bytes that follow the header
    CRC         uint64      CRC-64 (ECMA-182 polynomial, no reflection, no final xor) of the body

bodies::

    STRING      encoding uint16 (3: US-ASCII, 106: UTF-8), length uint16, bytes
    TRANSFORM   12 float32: the rotation's columns (R11 R21 R31, R12 R22 R32, R13 R23 R33)
                then the translation (TX TY TZ) in mm
    STATUS      code uint16, subcode int64, error name char[20], status text (null-terminated)
    GET_*       empty

`decode` raises `MessageError` for anything that is not a well-formed message of
these kinds (bad CRC, unknown type, a body of the wrong size, text that is not
what its encoding says); a server answers or ignores it and carries on.
`MessageReader` cuts a TCP byte stream into messages.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass, field

import numpy as np

HEADER_SIZE = 58
HEADER = struct.Struct(">H12s20sQQQ")
VERSION = 1

#: body types this module encodes and decodes
TYPES = ("STRING", "TRANSFORM", "STATUS", "GET_STATUS", "GET_TRANS", "GET_TRANSFOR", "GET_STRING")
#: the largest body accepted: a STATUS text or STRING of a few kB is plenty for the robot protocol [bytes]
MAX_BODY = 1 << 16

ENCODING_ASCII = 3
ENCODING_UTF8 = 106

# STATUS codes of the OpenIGTLink specification used by the robot protocol
STATUS_OK = 1
STATUS_CONFIG_ERROR = 10
STATUS_NOT_READY = 13
STATUS_HARDWARE_FAILURE = 18
STATUS_UNKNOWN_INSTRUCTION = 12
STATUS_CHECKSUM_ERROR = 9

_ECMA182 = 0x42F0E1EBA9EA3693
_MASK64 = (1 << 64) - 1


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 56
        for _ in range(8):
            crc = ((crc << 1) ^ _ECMA182) if crc & (1 << 63) else (crc << 1)
            crc &= _MASK64
        table.append(crc)
    return table


_TABLE = _crc_table()


def crc64(data: bytes) -> int:
    """CRC-64 with the ECMA-182 polynomial, MSB first, zero initial value and no final xor
    (the check value of b"123456789" is 0x6C40DF5F0B497347)."""
    crc = 0
    for b in data:
        crc = ((crc << 8) & _MASK64) ^ _TABLE[((crc >> 56) ^ b) & 0xFF]
    return crc


class MessageError(ValueError):
    """A message that is not well formed; `status` is the STATUS code that describes it."""

    def __init__(self, message: str, status: int = STATUS_UNKNOWN_INSTRUCTION):
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class Message:
    """One OpenIGTLink message. `content` is the decoded body:
    STRING -> str; TRANSFORM -> 4x4 numpy array (mm); STATUS -> `Status`; GET_* -> None."""

    type: str
    device: str
    content: object = None
    timestamp_s: float = field(default_factory=time.time)


@dataclass(frozen=True)
class Status:
    """A STATUS body."""

    code: int
    subcode: int = 0
    error_name: str = ""
    text: str = ""


def _timestamp(seconds: float) -> int:
    whole = int(math.floor(seconds))
    frac = int(round((seconds - whole) * (1 << 32)))
    if frac >= 1 << 32:
        whole, frac = whole + 1, 0
    return (whole & 0xFFFFFFFF) << 32 | frac


def _fixed(text: str, size: int, what: str) -> bytes:
    raw = text.encode("ascii")
    if len(raw) > size:
        raise MessageError(f"{what}: {text!r} is longer than {size} characters")
    return raw.ljust(size, b"\0")


def _unfixed(raw: bytes, what: str) -> str:
    try:
        return raw.split(b"\0", 1)[0].decode("ascii")
    except UnicodeDecodeError:
        raise MessageError(f"{what}: not ASCII") from None


def encode_body(msg: Message) -> bytes:
    """The body bytes of `msg`."""
    if msg.type == "STRING":
        text = str(msg.content)
        try:
            raw, enc = text.encode("ascii"), ENCODING_ASCII
        except UnicodeEncodeError:
            raw, enc = text.encode("utf-8"), ENCODING_UTF8
        if len(raw) > 0xFFFF:
            raise MessageError("STRING: text longer than 65535 bytes")
        return struct.pack(">HH", enc, len(raw)) + raw
    if msg.type == "TRANSFORM":
        m = np.asarray(msg.content, dtype=float)
        if m.shape != (4, 4):
            raise MessageError(f"TRANSFORM: a 4x4 matrix is needed, got shape {m.shape}")
        values = [*m[:3, 0], *m[:3, 1], *m[:3, 2], *m[:3, 3]]
        return struct.pack(">12f", *values)
    if msg.type == "STATUS":
        s = msg.content if isinstance(msg.content, Status) else Status(int(msg.content))
        return struct.pack(">Hq", s.code, s.subcode) + _fixed(s.error_name, 20, "STATUS error name") + s.text.encode("utf-8") + b"\0"
    if msg.type.startswith("GET_"):
        return b""
    raise MessageError(f"type: {msg.type!r} is not one of {', '.join(TYPES)}")


def encode(msg: Message) -> bytes:
    """The whole message: header and body."""
    body = encode_body(msg)
    header = HEADER.pack(VERSION, _fixed(msg.type, 12, "type"), _fixed(msg.device, 20, "device name"),
                         _timestamp(msg.timestamp_s), len(body), crc64(body))
    return header + body


@dataclass(frozen=True)
class Header:
    version: int
    type: str
    device: str
    timestamp_s: float
    body_size: int
    crc: int


def decode_header(raw: bytes) -> Header:
    if len(raw) != HEADER_SIZE:
        raise MessageError(f"header: {len(raw)} bytes, a header has {HEADER_SIZE}")
    version, mtype, device, stamp, size, crc = HEADER.unpack(raw)
    if version not in (1, 2):
        raise MessageError(f"header: version {version}; this server speaks version 1 (and reads 2's header)")
    if size > MAX_BODY:
        raise MessageError(f"header: body of {size} bytes; at most {MAX_BODY} are accepted", STATUS_CONFIG_ERROR)
    seconds = (stamp >> 32) + (stamp & 0xFFFFFFFF) / float(1 << 32)
    return Header(version, _unfixed(mtype, "type"), _unfixed(device, "device name"), seconds, size, crc)


def decode_body(header: Header, body: bytes) -> Message:
    """The message of a decoded header and its body (checks size and CRC)."""
    if len(body) != header.body_size:
        raise MessageError(f"{header.type} {header.device}: body of {len(body)} bytes, the header says {header.body_size}")
    if crc64(body) != header.crc:
        raise MessageError(f"{header.type} {header.device}: CRC mismatch", STATUS_CHECKSUM_ERROR)
    t, dev = header.type, header.device
    if t == "STRING":
        if len(body) < 4:
            raise MessageError(f"STRING {dev}: body of {len(body)} bytes, at least 4 needed")
        enc, n = struct.unpack(">HH", body[:4])
        if len(body) != 4 + n:
            raise MessageError(f"STRING {dev}: length field {n}, body holds {len(body) - 4} bytes")
        codec = {ENCODING_ASCII: "ascii", ENCODING_UTF8: "utf-8"}.get(enc)
        if codec is None:
            raise MessageError(f"STRING {dev}: encoding {enc}; allowed: 3 (US-ASCII) or 106 (UTF-8)")
        try:
            content = body[4:].decode(codec)
        except UnicodeDecodeError:
            raise MessageError(f"STRING {dev}: text is not {codec}") from None
    elif t == "TRANSFORM":
        if len(body) != 48:
            raise MessageError(f"TRANSFORM {dev}: body of {len(body)} bytes, a transform has 48")
        v = struct.unpack(">12f", body)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = v[0:3], v[3:6], v[6:9], v[9:12]
        content = m
    elif t == "STATUS":
        if len(body) < 30:
            raise MessageError(f"STATUS {dev}: body of {len(body)} bytes, at least 30 needed")
        code, sub = struct.unpack(">Hq", body[:10])
        content = Status(code, sub, _unfixed(body[10:30], "STATUS error name"), body[30:].split(b"\0", 1)[0].decode("utf-8", "replace"))
    elif t.startswith("GET_"):
        content = None
    else:
        raise MessageError(f"type: {t!r} is not one of {', '.join(TYPES)}")
    return Message(t, dev, content, header.timestamp_s)


def decode(raw: bytes) -> Message:
    """One whole message (header and body)."""
    return decode_body(decode_header(raw[:HEADER_SIZE]), raw[HEADER_SIZE:])


class MessageReader:
    """Cuts a byte stream into messages: `feed(data)` returns the messages completed,
    each a `Message` or a `MessageError` for a malformed one (whose bytes are skipped
    as its header says, so that the stream stays in step)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._header: Header | None = None

    def feed(self, data: bytes) -> list[Message | MessageError]:
        self._buf += data
        out: list[Message | MessageError] = []
        while True:
            if self._header is None:
                if len(self._buf) < HEADER_SIZE:
                    return out
                raw = bytes(self._buf[:HEADER_SIZE])
                try:
                    self._header = decode_header(raw)
                except MessageError as exc:
                    # a header we cannot trust: its body size is unknown, so drop what we have
                    self._buf.clear()
                    out.append(exc)
                    return out
                del self._buf[:HEADER_SIZE]
            h = self._header
            if len(self._buf) < h.body_size:
                return out
            body = bytes(self._buf[: h.body_size])
            del self._buf[: h.body_size]
            self._header = None
            try:
                out.append(decode_body(h, body))
            except MessageError as exc:
                out.append(exc)
