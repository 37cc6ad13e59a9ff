"""OpenIGTLink codec against an independent implementation (pyigtl) and the CRC's check value."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from pneumri.navigation import igtl
from pneumri.navigation.kinematics import (
    CartesianRobot,
    rigid_transform_error,
    robot_to_scanner_mm,
    scanner_to_robot_m,
)

pyigtl = pytest.importorskip("pyigtl")


def _pyigtl_decode(raw: bytes):
    header = pyigtl.MessageBase.parse_header(raw[: igtl.HEADER_SIZE])
    msg = pyigtl.MessageBase.create_message(header["message_type"])
    msg.unpack(header, raw[igtl.HEADER_SIZE :])
    return header, msg


def test_crc64_has_the_ecma182_check_value():
    # the standard check value of CRC-64/ECMA-182 (as OpenIGTLink uses it)
    assert igtl.crc64(b"123456789") == 0x6C40DF5F0B497347
    assert igtl.crc64(b"") == 0


def test_crc_agrees_with_pyigtl_on_random_bodies():
    rng = np.random.default_rng(5)
    for n in [1, 7, 58, 300]:
        body = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert igtl.crc64(body) == pyigtl.messages.CRC64(body)


def test_string_from_pyigtl_decodes():
    raw = pyigtl.StringMessage("MOVE_TO_TARGET", device_name="CMD_0042", timestamp=1.5e9 + 0.25).pack()
    m = igtl.decode(raw)
    assert (m.type, m.device, m.content) == ("STRING", "CMD_0042", "MOVE_TO_TARGET")
    assert abs(m.timestamp_s - (1.5e9 + 0.25)) < 1e-6


def test_transform_round_trips_through_pyigtl_both_ways():
    theta = 0.3
    t = np.array([[np.cos(theta), -np.sin(theta), 0, 12.5], [np.sin(theta), np.cos(theta), 0, -3.0], [0, 0, 1, 100.0], [0, 0, 0, 1]])
    ours = igtl.decode(pyigtl.TransformMessage(t, device_name="TGT_0007").pack())
    assert ours.type == "TRANSFORM" and ours.device == "TGT_0007"
    assert np.allclose(ours.content, t, atol=1e-5)
    header, theirs = _pyigtl_decode(igtl.encode(igtl.Message("TRANSFORM", "ACK_0007", t)))
    assert header["device_name"] == "ACK_0007"
    assert np.allclose(theirs.matrix, t, atol=1e-5)


def test_string_encoded_here_is_read_by_pyigtl():
    header, theirs = _pyigtl_decode(igtl.encode(igtl.Message("STRING", "ACK_0001", "START_UP")))
    assert header["message_type"] == "STRING" and theirs.string == "START_UP"


def test_status_layout_is_the_specifications():
    raw = igtl.encode(igtl.Message("STATUS", "TARGET", igtl.Status(10, -3, "TARGET", "out of reach")))
    body = raw[igtl.HEADER_SIZE :]
    code, sub = struct.unpack(">Hq", body[:10])
    assert (code, sub) == (10, -3)
    assert body[10:30].rstrip(b"\0") == b"TARGET"
    assert body[30:] == b"out of reach\0"
    # header: version 1, type and device null-padded, size and CRC of this body
    version, mtype, dev, _, size, crc = struct.unpack(">H12s20sQQQ", raw[:58])
    assert version == 1 and mtype.rstrip(b"\0") == b"STATUS" and dev.rstrip(b"\0") == b"TARGET"
    assert size == len(body) and crc == igtl.crc64(body)
    back = igtl.decode(raw)
    assert back.content == igtl.Status(10, -3, "TARGET", "out of reach")


@pytest.mark.parametrize(
    "mangle, status",
    [
        (lambda r: r[:-1] + bytes([r[-1] ^ 1]), igtl.STATUS_CHECKSUM_ERROR),  # bad CRC
        (lambda r: r[:2] + b"BOGUS\0\0\0\0\0\0\0" + r[14:], igtl.STATUS_UNKNOWN_INSTRUCTION),  # unknown type
        (lambda r: r[:-3], igtl.STATUS_UNKNOWN_INSTRUCTION),  # truncated body
    ],
)
def test_malformed_messages_are_errors_not_crashes(mangle, status):
    raw = mangle(igtl.encode(igtl.Message("STRING", "CMD_0001", "STOP")))
    with pytest.raises(igtl.MessageError) as e:
        igtl.decode(raw)
    assert e.value.status == status


def test_reader_cuts_a_stream_and_skips_a_bad_message():
    good = [igtl.encode(igtl.Message("STRING", f"CMD_{i:04d}", "PLANNING")) for i in range(3)]
    bad = bytearray(good[1])
    bad[-1] ^= 0xFF  # CRC no longer matches
    stream = good[0] + bytes(bad) + good[2]
    reader = igtl.MessageReader()
    out = []
    for i in range(0, len(stream), 5):  # byte dribble, as TCP may deliver
        out += reader.feed(stream[i : i + 5])
    assert [type(o).__name__ for o in out] == ["Message", "MessageError", "Message"]
    assert [o.device for o in out if isinstance(o, igtl.Message)] == ["CMD_0000", "CMD_0002"]


def test_query_messages_have_empty_bodies():
    for t in ("GET_STATUS", "GET_TRANS"):
        m = igtl.decode(igtl.encode(igtl.Message(t, "CURRENT_POSITION")))
        assert m.type == t and m.content is None


# ---- kinematics and frames ------------------------------------------------

def _xyz(limit=0.15):
    return CartesianRobot(np.zeros(3), np.zeros(3), np.eye(3), np.array([[0.0, limit]] * 3))


def test_inverse_kinematics_inverts_the_forward_map():
    r = _xyz()
    q = np.array([0.01, 0.05, 0.12])
    got, residual = r.inverse(r.tip(q))
    assert np.allclose(got, q) and np.linalg.norm(residual) < 1e-15


def test_one_axis_robot_reports_the_off_axis_part_as_residual():
    r = CartesianRobot(np.zeros(3), np.zeros(3), np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.15]]))
    reach = r.reach([0.003, -0.004, 0.05], tolerance_m=0.5e-3)
    assert not reach.reachable and abs(reach.residual_m - 0.005) < 1e-12
    assert abs(reach.q_m[0] - 0.05) < 1e-12
    assert r.reach([0.0, 0.0, 0.05], 0.5e-3).reachable
    far = r.reach([0.0, 0.0, 5.0], 0.5e-3)
    assert not far.reachable and "limits" in far.why


def test_rigid_transform_checks():
    c, s = np.cos(0.4), np.sin(0.4)
    rot = np.array([[1, 0, 0, 5.0], [0, c, -s, 2.0], [0, s, c, -1.0], [0, 0, 0, 1]])
    assert rigid_transform_error(rot) == ""
    scaled = rot.copy()
    scaled[:3, :3] *= 1.1
    assert "orthonormal" in rigid_transform_error(scaled)
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    assert "determinant" in rigid_transform_error(mirror)
    bad_row = np.eye(4)
    bad_row[3, 0] = 1.0
    assert "last row" in rigid_transform_error(bad_row)
    nan = np.eye(4)
    nan[0, 3] = np.nan
    assert "non-finite" in rigid_transform_error(nan)


def test_scanner_and_robot_frames_are_inverse():
    c, s = np.cos(1.0), np.sin(1.0)
    cal = np.array([[c, 0, s, 10.0], [0, 1, 0, -20.0], [-s, 0, c, 30.0], [0, 0, 0, 1]])
    p_robot = np.array([0.02, 0.03, 0.04])
    ras = robot_to_scanner_mm(cal, p_robot)
    assert np.allclose(scanner_to_robot_m(cal, ras), p_robot)
    # a pure translation moves a point by that many mm
    assert np.allclose(robot_to_scanner_mm(np.eye(4) + np.pad(np.array([[1.0], [2.0], [3.0]]), ((0, 1), (3, 0))), [0, 0, 0]), [1, 2, 3])
