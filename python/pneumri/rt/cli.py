"""CLI of the real-time runner: `run`, `virtual-rig`, `log summary`, `log export`."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from pneumri.errors import InputError, RigFault


def register(sub) -> None:
    p = sub.add_parser("run", help="run a controller on a rig in real time (mock, virtual rig or Comedi DAQ)")
    p.add_argument("--rig", default="desai2011", help="built-in rig name or rig TOML file (default: desai2011)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override a rig value, e.g. --set hardware.safety.safe_hold_s=0.2 (repeatable)")
    p.add_argument("--backend", choices=["mock", "virtual", "comedi"], help="hardware backend (default: the rig file's hardware.backend)")
    p.add_argument("--address", help="virtual backend: connect to a running `pneumri virtual-rig` at HOST:PORT instead of starting one")
    p.add_argument("--controller", default="smc1", help="smc1, smc2, smc3, pid, or a controller TOML file")
    p.add_argument("--controller-set", dest="controller_overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--profile", default="fig6", help="fig6, or a profile file (CSV t_s,setpoint_mm or TOML)")
    p.add_argument("--hold-s", type=float, default=10.0, help="for a CSV profile: hold after the last row [s]")
    p.add_argument("--duration-s", type=float, help="cut the profile short after this many seconds")
    p.add_argument("--log", help="MCAP log file to write")
    p.add_argument("--fault", action="append", default=[], metavar="NAME@T_S[:PARAM]", help="(self-started virtual rig) inject a fault at plant time T_S: encoder_glitch, encoder_frozen, drop_replies, valve_stuck, nonfinite_force, encoder_offset")
    p.add_argument("--lockstep", action="store_true", help="virtual backend: one control period per exchange on a simulated clock (a self-started rig runs in lock-step; with --address the rig must be `pneumri virtual-rig --lockstep`): the encoder counts of `pneumri simulate`, tick for tick")
    p.add_argument("--tissue", choices=["auto", "on", "off"], default="auto", help="(self-started virtual rig) the rig's [tissue] phantom in front of the needle: auto = on for --profile insertion (default)")
    p.add_argument("--no-status", action="store_true", help="no live status line")
    p.add_argument("--json", action="store_true", help="print the run report as JSON")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("virtual-rig", help="serve the simulated plant over loopback UDP for `pneumri run --backend virtual`")
    p.add_argument("--rig", default="desai2011")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--address", default="127.0.0.1:47600", help="UDP address to listen on (port 0: pick a free one; default 127.0.0.1:47600)")
    p.add_argument("--fault", action="append", default=[], metavar="NAME@T_S[:PARAM]", help="inject a fault at plant time T_S of every run")
    p.add_argument("--lockstep", action="store_true", help="advance exactly one control period per WRITE instead of pacing to the wall clock (for `pneumri run --lockstep`)")
    p.add_argument("--tissue", action="store_true", help="put the rig's [tissue] phantom in front of the needle (the force sensor reads the needle force)")
    p.add_argument("--quiet", action="store_true", help="no 'stopped' line on stderr at the end (`pneumri run` starts its rig so)")
    p.set_defaults(func=cmd_virtual_rig)

    p = sub.add_parser("log", help="inspect a run log (MCAP)")
    lsub = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND")
    q = lsub.add_parser("summary", help="ticks, overruns, period statistics, faults, step metrics")
    q.add_argument("file")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_log_summary)
    q = lsub.add_parser("export", help="one row per tick as CSV or Parquet (trace.csv columns)")
    q.add_argument("file")
    q.add_argument("--format", choices=["csv", "parquet"], default="csv")
    q.add_argument("--out", required=True)
    q.set_defaults(func=cmd_log_export)


def _parse_fault(spec: str) -> tuple[str, float, float]:
    from pneumri import _core

    names = list(_core.RT_FAULT_NAMES)
    try:
        name, rest = spec.split("@", 1)
        at, _, param = rest.partition(":")
        t = float(at)
        value = float(param) if param else math.nan
    except ValueError:
        raise InputError(f"--fault: got {spec!r}; allowed: NAME@T_S[:PARAM] with NAME one of {', '.join(names)}") from None
    if name not in names:
        raise InputError(f"--fault: got {name!r}; allowed: one of {', '.join(names)}")
    return name, t, value


def cmd_virtual_rig(args) -> int:
    from pneumri import _core
    from pneumri.rig import load_rig

    rig = load_rig(args.rig, args.overrides)
    faults = [_parse_fault(f) for f in args.fault]
    server = _core.VirtualRig(rig._rig, args.address, args.lockstep, args.tissue)
    for name, t, param in faults:
        server.plan_fault(name, t, param)
    # the first line is machine-read by `pneumri run`
    print(f"virtual rig {rig.name} listening on {server.address}", flush=True)
    requests, plant_t = server.serve()
    if not args.quiet:
        print(f"virtual rig stopped after {requests} requests, plant time {plant_t:.3f} s", file=sys.stderr)
    return 0


def _out(text: str) -> None:
    """Prints to stdout; a reader that went away (`pneumri run --json | head`)
    is not an error: the rest of the output is dropped."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        # point stdout at /dev/null so the interpreter's final flush does not fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def start_virtual_rig(rig, faults: list[str] = (), timeout_s: float = 20.0, *, lockstep: bool = False, tissue: bool = False) -> tuple[subprocess.Popen, str, str]:
    """Starts `python -m pneumri virtual-rig` on a free loopback port with `rig`.
    Returns (process, address, rig file path to delete)."""
    fd, rig_path = tempfile.mkstemp(prefix="pneumri-rig-", suffix=".toml")
    with os.fdopen(fd, "w") as f:
        f.write(rig.to_toml())
    cmd = [sys.executable, "-m", "pneumri", "virtual-rig", "--rig", rig_path, "--address", "127.0.0.1:0", "--quiet"]
    for spec in faults:
        cmd += ["--fault", spec]
    cmd += ["--lockstep"] * lockstep + ["--tissue"] * tissue
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    if " listening on " not in line:
        proc.kill()
        os.unlink(rig_path)
        raise RigFault(f"the virtual rig did not start (exit code {proc.wait()})")
    return proc, line.strip().rsplit(" ", 1)[-1], rig_path


def stop_virtual_rig(proc: subprocess.Popen, address: str, rig_path: str) -> None:
    from pneumri import _core

    if proc.poll() is None:
        try:
            _core.virtual_rig_request(address, 5, timeout_s=0.5)  # SHUTDOWN
        except Exception:
            pass
        try:
            proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    if proc.stdout:
        proc.stdout.close()
    try:
        os.unlink(rig_path)
    except OSError:
        pass


def run(rig="desai2011", controller="smc1", profile="fig6", *, backend=None, address=None, log=None,
        duration_s=None, faults=(), status=False, lockstep=False, tissue=None) -> dict:
    """Runs `controller` on `rig` in real time and returns the run report (a dict).

    With `backend="virtual"` and no `address`, a virtual rig process is started
    for the run and stopped after it (in lock-step with `lockstep`, with the
    rig's phantom when `tissue`, None: for the insertion profile). A
    supervisor fault is reported in the dict (`fault`, `fault_message`), not raised.
    """
    from pneumri import _core
    from pneumri.controllers import load_controller
    from pneumri.profiles import load_profile
    from pneumri.rig import Rig, load_rig

    rig = rig if isinstance(rig, Rig) else load_rig(rig)
    ctrl = load_controller(controller)
    prof = load_profile(profile) if not hasattr(profile, "_profile") else profile
    chosen = backend or (rig["hardware.backend"] if _has(rig, "hardware.backend") else "mock")
    proc = None
    if chosen == "virtual" and address is None:
        from pneumri.simulation import tissue_active

        proc, address, rig_path = start_virtual_rig(rig, list(faults), lockstep=lockstep, tissue=tissue_active(prof, tissue))
    elif faults:
        raise InputError("--fault: only with a virtual rig started by this run (no --address); send faults to a running rig with its own --fault")
    try:
        return _core.rt_run(rig._rig, ctrl._cfg, prof._profile, backend=backend, address=address,
                            log=None if log is None else str(log), duration_s=duration_s, status=status,
                            controller_name=str(controller) if isinstance(controller, str) else ctrl.kind, lockstep=lockstep)
    finally:
        if proc is not None:
            stop_virtual_rig(proc, address, rig_path)


def _has(rig, key: str) -> bool:
    try:
        rig[key]
        return True
    except (KeyError, InputError):
        return False


def cmd_run(args) -> int:
    from pneumri.rig import load_rig

    rig = load_rig(args.rig, args.overrides)
    if args.address and args.fault:
        raise InputError("--fault: with --address the rig is not started here; pass --fault to `pneumri virtual-rig`")
    try:
        report = run(rig, args.controller if not args.controller_overrides else _ctrl(args), _profile(args),
                     backend=args.backend, address=args.address, log=args.log, duration_s=args.duration_s,
                     faults=args.fault, status=not args.no_status and not args.json, lockstep=args.lockstep,
                     tissue={"auto": None, "on": True, "off": False}[args.tissue])
    except RuntimeError as exc:
        if isinstance(exc, RigFault):
            raise
        raise RigFault(str(exc)) from exc
    for w in report["warnings"]:
        print(f"pneumri: warning: {w}", file=sys.stderr)
    if args.json:
        doc = {k: v for k, v in report.items() if k != "periods_s"}
        _out(json.dumps(doc, indent=2, default=_nan_none))
    else:
        _out(f"{report['backend']}: {report['ticks']}/{report['expected_ticks']} ticks, {report['overruns']} overruns, "
              f"period jitter p99 {report['jitter_p99_s'] * 1e6:.0f} us, max {report['jitter_max_s'] * 1e6:.0f} us"
              + (f" -> {args.log}" if args.log else ""))
    if report["fault"]:
        raise RigFault(report["fault_message"])
    return 0


def _ctrl(args):
    from pneumri.controllers import load_controller

    return load_controller(args.controller, args.controller_overrides)


def _profile(args):
    from pneumri.profiles import load_profile

    return load_profile(args.profile, args.hold_s)


def _nan_none(x):
    return None


def cmd_log_summary(args) -> int:
    from pneumri.rt.log import summary

    s = summary(args.file)
    if args.json:
        _out(json.dumps(s, indent=2, default=_nan_none, allow_nan=False) if _finite(s) else json.dumps(_clean(s), indent=2))
        return 0
    us = lambda v: "n/a" if v is None else f"{v * 1e3:.3f} ms"  # noqa: E731
    _out(f"{args.file}: {s['ticks']} ticks (expected {s['expected_ticks']}), {s['overruns']} overruns"
          + (", truncated (writer did not finish)" if s["truncated"] else ""))
    _out(f"period p50 {us(s['period_p50_s'])}, p99 {us(s['period_p99_s'])}, max {us(s['period_max_s'])}")
    for f in s["faults"]:
        _out(f"fault: {f['message']}")
    for st in s["steps"]:
        _out(f"step {st['from_mm']:.1f} -> {st['to_mm']:.1f} mm at {st['t_start_s']:.2f} s: final error {st['final_error_mm']:.3f} mm")
    return 0


def _finite(o) -> bool:
    try:
        json.dumps(o, allow_nan=False)
        return True
    except ValueError:
        return False


def _clean(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_clean(v) for v in o]
    return o


def cmd_log_export(args) -> int:
    from pneumri._output import atomic_output_file
    from pneumri.rt.log import read_log

    df = read_log(args.file)
    with atomic_output_file(args.out) as tmp:
        if args.format == "csv":
            df.to_csv(tmp, index=False, float_format="%.9g")
        else:
            df.to_parquet(tmp, index=False)
    print(f"{len(df)} ticks -> {Path(args.out)}")
    return 0
