"""Benchmark: latency of the OpenIGTLink robot server (`pneumri serve`) on loopback.

    .venv/bin/python bench/bench_igtl.py [--commands 100] [--robot desai2011|cartesian-xyz]

1. command -> ACK: a client sends STRING CMD_nnnn PLANNING and waits for STRING ACK_nnnn,
   100 times; the reference, timed in the same run, is a plain TCP echo of the same bytes
   over loopback (the transport's own round trip): the ratio is what the server adds.
2. target accepted -> motion start: after STATUS TARGET 1, MOVE_TO_TARGET; "setpoint" is
   when the real-time loop runs on the new setpoint, "motion" when the encoder has moved
   by 2 counts towards it (pneumatic line and valve delays included); then STOP, and the
   next target (alternately 40 and 60 mm along the needle axis), 100 times.

The robot is the real-time loop of `desai2011` (or `--robot cartesian-xyz`: the targets along
its z axis, the loop ticking all three axes) on self-started virtual rigs.
"""

from __future__ import annotations

import argparse
import platform
import socket
import threading
import time

import numpy as np
import pyigtl

from pneumri.navigation import igtl
from pneumri.navigation.robot import RtRobot, load_robot
from pneumri.navigation.server import RobotServer


def stats(name: str, s: list[float]) -> None:
    a = np.array(s) * 1e3
    print(f"{name:34s} n={len(a):3d}  p50 {np.median(a):8.3f} ms  p99 {np.percentile(a, 99):8.3f} ms  max {a.max():8.3f} ms")


def recv_until(sock, reader, pred):
    while True:
        for m in reader.feed(sock.recv(65536)):
            if isinstance(m, igtl.Message) and pred(m):
                return m


def echo_reference(payload: bytes, n: int) -> list[float]:
    srv = socket.create_server(("127.0.0.1", 0))

    def serve():
        c, _ = srv.accept()
        with c:
            while data := c.recv(65536):
                c.sendall(data)

    threading.Thread(target=serve, daemon=True).start()
    s = socket.create_connection(srv.getsockname())
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        s.sendall(payload)
        got = b""
        while len(got) < len(payload):
            got += s.recv(65536)
        out.append(time.perf_counter() - t0)
    s.close()
    srv.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--commands", type=int, default=100)
    ap.add_argument("--robot", default="desai2011")
    args = ap.parse_args()
    n = args.commands
    print(f"bench_igtl: {platform.machine()}, {n} commands on loopback, robot {args.robot}")
    robot = RtRobot(load_robot(args.robot), backend="virtual", controller="pid")
    # the axis the targets move (along z of the robot frame)
    z_axis = int(np.argmax(robot.kinematics.directions[:, 2]))
    server = RobotServer(robot, port=0)
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    sock = socket.create_connection(server.address)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    reader = igtl.MessageReader()
    try:
        def command(k, phase):
            sock.sendall(pyigtl.StringMessage(phase, device_name=f"CMD_{k:04d}").pack())

        command(1, "START_UP")
        assert recv_until(sock, reader, lambda m: m.device == "START_UP").content.code == 1
        acks = []
        for k in range(n):
            t0 = time.perf_counter()
            command(100 + k, "PLANNING")
            recv_until(sock, reader, lambda m: m.device == f"ACK_{100 + k:04d}")
            acks.append(time.perf_counter() - t0)
        reference = echo_reference(pyigtl.StringMessage("PLANNING", device_name="CMD_0001").pack(), n)

        command(2, "CALIBRATION")
        sock.sendall(pyigtl.TransformMessage(np.eye(4), device_name="CLB_0002").pack())
        assert recv_until(sock, reader, lambda m: m.device == "CALIBRATION").content.code == 1
        count_m = robot.robot.rigs[0]["encoder.count_m"]
        to_setpoint, to_motion = [], []
        for k in range(n):
            goal_mm = 40.0 if k % 2 == 0 else 60.0
            command(1000 + k, "TARGETING")
            recv_until(sock, reader, lambda m: m.device == "TARGETING")
            sock.sendall(pyigtl.TransformMessage(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, goal_mm], [0, 0, 0, 1.0]]), device_name=f"TGT_{k:04d}").pack())
            assert recv_until(sock, reader, lambda m: m.device == "TARGET" and m.type == "STATUS").content.code == 1
            start = robot._run.state()["positions_m"][z_axis]
            direction = np.sign(goal_mm * 1e-3 - start)
            t0 = time.perf_counter()
            command(3000 + k, "MOVE_TO_TARGET")
            t_set = None
            while time.perf_counter() - t0 < 2.0:
                s = robot._run.state()
                if t_set is None and abs(s["setpoints_m"][z_axis] - goal_mm * 1e-3) < 1e-9:
                    t_set = time.perf_counter() - t0
                if (s["positions_m"][z_axis] - start) * direction >= 2 * count_m:
                    to_motion.append(time.perf_counter() - t0)
                    break
                time.sleep(0.0002)
            if t_set is not None:
                to_setpoint.append(t_set)
            command(5000 + k, "STOP")
            recv_until(sock, reader, lambda m: m.device == "STOP" and m.type == "STATUS")
        stats("command -> ACK", acks)
        stats("reference: TCP echo, same bytes", reference)
        print(f"{'ratio (p50)':34s} {np.median(acks) / np.median(reference):.1f}x the transport's round trip")
        stats("target -> setpoint in the loop", to_setpoint)
        stats("target -> 2 counts of motion", to_motion)
    finally:
        sock.close()
        server.stop()
        th.join(5)
        robot.close()


if __name__ == "__main__":
    main()
