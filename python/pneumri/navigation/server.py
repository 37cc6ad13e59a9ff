"""The robot side of the phase-based OpenIGTLink robot protocol (NA-MIC prostate-robot style).

The navigation software sends commands as STRING messages named ``CMD_nnnn`` whose
text is a phase; the robot answers each with STRING ``ACK_nnnn`` (same text, same
number) and STATUS ``CURRENT_STATUS`` (code 1, error name = the phase), then what the
phase asks for:

================  ==========================================================================
phase             then
================  ==========================================================================
START_UP          STATUS START_UP: 1 when the hardware is up, 13 (not ready) when it is not
PLANNING          nothing more
CALIBRATION       TRANSFORM CLB_nnnn from the client is echoed as TRANSFORM ACK_nnnn, then
                  STATUS CALIBRATION: 1, or 10 when it is not a rigid transform
TARGETING         STATUS TARGETING: 1, or 13 without a valid calibration; TRANSFORM TGT_nnnn
                  is echoed as ACK_nnnn, then STATUS TARGET 1 and TRANSFORM TARGET (the target
                  as the robot will reach it), or STATUS TARGET 10 when out of reach
MOVE_TO_TARGET    TRANSFORM CURRENT_POSITION at 10 Hz while moving, then STATUS
                  MOVE_TO_TARGET 1 on arrival and a final CURRENT_POSITION; 13 when there is no
                  accepted target, the robot is in MANUAL, or it is not up (after EMERGENCY
                  or a fault, until a START_UP)
MANUAL            STATUS MANUAL 1; holds position and refuses motion until another phase
STOP              stops and holds where it is; STATUS STOP 1 (also mid-move)
EMERGENCY         the supervisor's safe state at once; STATUS EMERGENCY 1 (also mid-move)
================  ==========================================================================

GET_TRANS / GET_STATUS queries for CURRENT_POSITION / CURRENT_STATUS are answered; a
fault of the robot during a move is STATUS CURRENT_STATUS 18 with the fault's cause as
text; a client that disconnects mid-move stops the motion (hold), and the next client can
connect. A malformed message is answered with a STATUS naming what was wrong and never
moves the robot.

The robot itself is a `Robot`: axis positions in, measured positions and faults out.
`RobotServer.serve_forever` runs the protocol over one TCP client at a time.
"""

from __future__ import annotations

import re
import select
import socket
import time
from dataclasses import dataclass
from typing import Iterator, Protocol

import numpy as np

from pneumri.navigation import igtl
from pneumri.navigation.kinematics import CartesianRobot, rigid_transform_error, robot_to_scanner_mm, scanner_to_robot_m

PHASES = ("START_UP", "PLANNING", "CALIBRATION", "TARGETING", "MOVE_TO_TARGET", "MANUAL", "STOP", "EMERGENCY")
#: CURRENT_POSITION messages while moving [s] (10 Hz)
POSITION_PERIOD_S = 0.1
#: how often the server looks at the robot and the socket [s]
POLL_S = 0.02

_NUMBERED = re.compile(r"^(CMD|CLB|TGT)_(\d{1,16})$")


@dataclass(frozen=True)
class RobotState:
    #: measured axis positions [m]
    q_m: np.ndarray
    #: every axis at rest within its controller's tolerance of its setpoint
    settled: bool
    #: the supervisor's fault cause and message, or None
    fault: str | None = None


class Robot(Protocol):
    """What the server needs of a robot (the real-time loop of N axes)."""

    kinematics: CartesianRobot

    def start_up(self) -> bool:
        """Bring the hardware up; True when it is ready to move."""

    def move_to(self, q_m: np.ndarray) -> None:
        """New axis setpoints [m]."""

    def hold(self) -> None:
        """Stop: every axis holds where it is now."""

    def emergency(self) -> None:
        """The supervisor's safe state, at once."""

    def state(self) -> RobotState:
        """Measured positions, whether settled, a fault."""


class ProtocolSession:
    """The protocol's state for one client; `handle` takes a message and returns the replies.
    Independent of the transport, so that it is testable message by message."""

    def __init__(self, robot: Robot, reach_tolerance_m: float = 0.5e-3):
        self.robot = robot
        self.reach_tolerance_m = reach_tolerance_m
        self.phase = "PLANNING"
        self.calibration: np.ndarray | None = None
        self.target_q: np.ndarray | None = None
        self.moving = False
        self._last_position_s = -np.inf
        self._fault_reported = False
        #: after EMERGENCY the robot is in its safe state until a START_UP brings it up again
        self.safe_state = False

    # -- replies -----------------------------------------------------------------------------
    @staticmethod
    def _status(device: str, code: int, name: str = "", text: str = "") -> igtl.Message:
        return igtl.Message("STATUS", device, igtl.Status(code, 0, name[:20], text))

    def _tip_pose(self, q_m) -> np.ndarray:
        """The needle tip as a pose in the scanner frame (mm): the robot frame's orientation."""
        cal = self.calibration if self.calibration is not None else np.eye(4)
        pose = np.array(cal, dtype=float)
        pose[:3, 3] = robot_to_scanner_mm(cal, self.robot.kinematics.tip(q_m))
        return pose

    def current_position(self) -> igtl.Message:
        return igtl.Message("TRANSFORM", "CURRENT_POSITION", self._tip_pose(self.robot.state().q_m))

    # -- messages ----------------------------------------------------------------------------
    def handle(self, msg: igtl.Message | igtl.MessageError) -> list[igtl.Message]:
        return list(self.handle_steps(msg))

    def handle_steps(self, msg: igtl.Message | igtl.MessageError) -> Iterator[igtl.Message]:
        """The replies to `msg` one by one, each as soon as it is known (for the socket)."""
        m = None if isinstance(msg, igtl.MessageError) else _NUMBERED.match(msg.device)
        if m and msg.type == "STRING" and m.group(1) == "CMD":
            yield from self._command_steps(m.group(2), str(msg.content).strip())
        else:
            yield from self._handle_other(msg)

    def _handle_other(self, msg: igtl.Message | igtl.MessageError) -> list[igtl.Message]:
        if isinstance(msg, igtl.MessageError):
            return [self._status("CURRENT_STATUS", msg.status, "MALFORMED", str(msg))]
        if msg.type.startswith("GET_"):
            if msg.device == "CURRENT_POSITION" or msg.type in ("GET_TRANS", "GET_TRANSFOR"):
                return [self.current_position()]
            return [self._status("CURRENT_STATUS", igtl.STATUS_OK, self.phase)]
        m = _NUMBERED.match(msg.device)
        if msg.type == "STRING" and m and m.group(1) == "CMD":
            return self._command(m.group(2), str(msg.content).strip())
        if msg.type == "TRANSFORM" and m and m.group(1) == "CLB":
            return self._calibration(m.group(2), msg.content)
        if msg.type == "TRANSFORM" and m and m.group(1) == "TGT":
            return self._target(m.group(2), msg.content)
        return [self._status("CURRENT_STATUS", igtl.STATUS_UNKNOWN_INSTRUCTION, "UNKNOWN",
                             f"{msg.type} {msg.device!r}: expected STRING CMD_nnnn, TRANSFORM CLB_nnnn or TGT_nnnn, or a GET_ query")]

    def _command(self, number: str, phase: str) -> list[igtl.Message]:
        return list(self._command_steps(number, phase))

    def _command_steps(self, number: str, phase: str) -> Iterator[igtl.Message]:
        """The replies to a command, in order; the ACK and CURRENT_STATUS are yielded before
        the phase's work (a START_UP that brings the hardware up takes a second or more)."""
        yield igtl.Message("STRING", f"ACK_{number}", phase)
        if phase not in PHASES:
            yield self._status("CURRENT_STATUS", igtl.STATUS_UNKNOWN_INSTRUCTION, phase[:20],
                               f"unknown phase {phase!r}; allowed: {', '.join(PHASES)}")
            return
        yield self._status("CURRENT_STATUS", igtl.STATUS_OK, phase)
        if phase == "EMERGENCY":
            self.robot.emergency()
            self.moving = False
            self.safe_state = True
            self.phase = phase
            yield self._status("EMERGENCY", igtl.STATUS_OK, "EMERGENCY")
            return
        if phase == "STOP":
            self.robot.hold()
            self.moving = False
            self.phase = phase
            yield self._status("STOP", igtl.STATUS_OK, "STOP")
            return
        if phase == "MOVE_TO_TARGET":
            # not ready (13): nothing to move to, MANUAL, or the hardware is not up (the safe
            # state after EMERGENCY, a latched fault, no START_UP yet) -- not a new hardware
            # failure (18), which is reported when a fault happens during a move
            fault = self.robot.state().fault
            why = ("the robot is in MANUAL" if self.phase == "MANUAL"
                   else "no target has been accepted" if self.target_q is None
                   else "the robot is in its safe state after EMERGENCY; send START_UP" if self.safe_state
                   else f"the robot is not ready ({fault}); send START_UP" if fault is not None
                   else "")
            if why:
                yield self._status("MOVE_TO_TARGET", igtl.STATUS_NOT_READY, "MOVE_TO_TARGET", why)
                return
            self.phase = phase
            self.robot.move_to(self.target_q)
            self.moving = True
            self._fault_reported = False
            self._last_position_s = -np.inf
            return
        # any other phase ends a move: hold where the robot is
        if self.moving:
            self.robot.hold()
            self.moving = False
        self.phase = phase
        if phase == "START_UP":
            up = self.robot.start_up()
            if up:
                self.safe_state = False
            yield self._status("START_UP", igtl.STATUS_OK if up else igtl.STATUS_NOT_READY, "START_UP",
                               "" if up else "the hardware is not ready")
        elif phase == "MANUAL":
            self.robot.hold()
            yield self._status("MANUAL", igtl.STATUS_OK, "MANUAL")
        elif phase == "TARGETING":
            if self.calibration is None:
                yield self._status("TARGETING", igtl.STATUS_NOT_READY, "TARGETING", "no valid calibration received")
            else:
                yield self._status("TARGETING", igtl.STATUS_OK, "TARGETING")

    def _calibration(self, number: str, matrix) -> list[igtl.Message]:
        out = [igtl.Message("TRANSFORM", f"ACK_{number}", matrix)]
        why = rigid_transform_error(matrix)
        if why:
            return out + [self._status("CALIBRATION", igtl.STATUS_CONFIG_ERROR, "CALIBRATION", f"not a rigid transform: {why}")]
        self.calibration = np.array(matrix, dtype=float)
        self.target_q = None  # a target was in the old frame
        return out + [self._status("CALIBRATION", igtl.STATUS_OK, "CALIBRATION")]

    def _target(self, number: str, matrix) -> list[igtl.Message]:
        out = [igtl.Message("TRANSFORM", f"ACK_{number}", matrix)]
        if self.calibration is None or self.phase != "TARGETING":
            why = "no valid calibration received" if self.calibration is None else f"targets are taken in TARGETING, the robot is in {self.phase}"
            return out + [self._status("TARGET", igtl.STATUS_NOT_READY, "TARGET", why)]
        m = np.asarray(matrix, dtype=float)
        if not np.all(np.isfinite(m)):
            return out + [self._status("TARGET", igtl.STATUS_CONFIG_ERROR, "TARGET", "non-finite target")]
        tip = scanner_to_robot_m(self.calibration, m[:3, 3])
        reach = self.robot.kinematics.reach(tip, self.reach_tolerance_m)
        if not reach.reachable:
            return out + [self._status("TARGET", igtl.STATUS_CONFIG_ERROR, "TARGET", f"out of reach: {reach.why}")]
        self.target_q = reach.q_m
        return out + [self._status("TARGET", igtl.STATUS_OK, "TARGET"), igtl.Message("TRANSFORM", "TARGET", self._tip_pose(reach.q_m))]

    # -- time ----------------------------------------------------------------------------------
    def poll(self, now_s: float) -> list[igtl.Message]:
        """What the robot has to say at `now_s` without being asked: positions while moving,
        arrival, a fault."""
        if not self.moving:
            return []
        state = self.robot.state()
        if state.fault is not None:
            self.moving = False
            if self._fault_reported:
                return []
            self._fault_reported = True
            return [self._status("CURRENT_STATUS", igtl.STATUS_HARDWARE_FAILURE, "HARDWARE_FAILURE", state.fault)]
        out = []
        if state.settled:
            self.moving = False
            return [self._status("MOVE_TO_TARGET", igtl.STATUS_OK, "MOVE_TO_TARGET"), self.current_position()]
        if now_s - self._last_position_s >= POSITION_PERIOD_S:
            self._last_position_s = now_s
            out.append(self.current_position())
        return out

    def disconnected(self) -> None:
        """The client went away: a move stops and holds."""
        if self.moving:
            self.robot.hold()
            self.moving = False


class RobotServer:
    """One navigation client at a time over TCP; a later client waits until the first leaves."""

    def __init__(self, robot: Robot, host: str = "127.0.0.1", port: int = 18944, reach_tolerance_m: float = 0.5e-3):
        self.robot = robot
        self.reach_tolerance_m = reach_tolerance_m
        self.listener = socket.create_server((host, port))
        self.listener.settimeout(POLL_S)
        self._stop = False

    @property
    def address(self) -> tuple[str, int]:
        return self.listener.getsockname()[:2]

    def stop(self) -> None:
        self._stop = True

    def serve_forever(self) -> None:
        session: ProtocolSession | None = None
        try:
            while not self._stop:
                try:
                    conn, _ = self.listener.accept()
                except (socket.timeout, BlockingIOError):
                    continue
                # the protocol's state (calibration, target) lives as long as the server
                if session is None:
                    session = ProtocolSession(self.robot, self.reach_tolerance_m)
                self._serve_client(conn, session)
        finally:
            self.listener.close()

    @staticmethod
    def _send(conn: socket.socket, msg: igtl.Message) -> None:
        conn.setblocking(True)
        conn.sendall(igtl.encode(msg))
        conn.setblocking(False)

    def _serve_client(self, conn: socket.socket, session: ProtocolSession) -> None:
        reader = igtl.MessageReader()
        # replies are several small messages: without TCP_NODELAY, Nagle's algorithm holds each
        # one until the client's (delayed, ~40 ms) ACK of the previous one
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        try:
            while not self._stop:
                readable, _, _ = select.select([conn], [], [], POLL_S)
                replies: list[igtl.Message] = []
                if readable:
                    try:
                        data = conn.recv(65536)
                    except (ConnectionResetError, BlockingIOError):
                        data = b""
                    if not data:
                        break
                    for msg in reader.feed(data):
                        for r in session.handle_steps(msg):
                            self._send(conn, r)
                replies += session.poll(time.monotonic())
                for r in replies:
                    self._send(conn, r)
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            session.disconnected()
            conn.close()
