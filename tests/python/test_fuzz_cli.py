"""Fuzz suite of the CLI (issue 9): bad input of every kind, on every subcommand.

Each case runs `pneumri ...` in a scratch directory that holds some of the
user's own files (and the case's input files) and asserts what the project
promises for bad input (docs/outputs.md, docs/limits.md):

- exit code 2 (an input error, not a run fault);
- a one-line message naming the flag, field or path, and what is allowed;
- no Python traceback and no Rust panic;
- nothing left behind: no output directory, no temporary file;
- every file that was there before byte-identical afterwards.

Cases run in-process through `pneumri.cli.main(argv)` (fast); the ones that a
crash of the Rust core could take down (an abort, a panic) run as a
subprocess; so do the cases whose fix is in the Rust core (`core=True`), where
a regression would be a panic or an abort.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from pneumri.cli import main



# -- the scratch directory ----------------------------------------------------

#: the user's own files in every scratch directory (must survive every case)
USER_FILES = {
    "notes.txt": b"my notes, do not lose\n",
    "results/keep.csv": b"t_s,x\n0,1\n",
    "results/.hidden": b"\x00\x01\x02",
    "out_full/mine.txt": b"a user's file in a non-empty directory\n",
}


def _rig_text() -> str:
    from pneumri import _core

    return _core.Rig.builtin_toml("desai2011")


def _controller_text() -> str:
    from pneumri import _core

    return _core.ControllerConfig.builtin_toml("smc1")


def _replace_key(text: str, key: str, value: str) -> str:
    """`text` with the line `key = ...` (first one) set to `value`."""
    new, n = re.subn(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text, count=1)
    assert n == 1, key
    return new


def _sensor_text() -> str:
    import numpy as np

    from pneumri.force import _toml
    from pneumri.force.model import PrandtlIshlinskii
    from pneumri.force.sensor import SensorModel

    hyst = {a: PrandtlIshlinskii([0.0], [1.0]) for a in ("fx_n", "fy_n", "fz_n")}
    model = SensorModel(["ch0_v", "ch1_v", "ch2_v", "ch3_v"], np.ones((3, 4)), np.zeros(3), hyst)
    return _toml.dumps(model.to_dict()) + "\n"


def _input_files() -> dict[str, bytes]:
    """name -> content of every input file a case may name (written on demand)."""
    rig = _rig_text()
    ctrl = _controller_text()
    sensor = _sensor_text()
    latin1 = "# Rig beschrieben von Jürgen, Größe in mm\n".encode("latin-1")
    binary = bytes(range(256)) * 4
    files: dict[str, bytes] = {
        "empty.toml": b"",
        "empty.csv": b"",
        "binary.toml": binary,
        "binary.csv": binary,
        "dir_input": None,  # a directory where a file is expected (made below)
        # rig files
        "rig_latin1.toml": latin1 + rig.encode(),
        "rig_utf16.toml": rig.encode("utf-16"),
        "prof_utf16.csv": "t_s,setpoint_mm\n0.5,10\n".encode("utf-16"),
        "fit_utf16.csv": "t_s,response\n0,0\n".encode("utf-16"),
        "fit_truncated.csv": b"t_s,response\n" + b"".join(b"%g,%g\n" % (i * 0.01, 0.0 if i < 5 else 1.0) for i in range(30)) + b"0.31,",
        "fit_huge.csv": b"t_s,response\n" + b"".join(b"%g,1\n" % (i * 1e-5) for i in range(300_000)) + b"3.1,oops\n",
        "rig_truncated.toml": rig.encode()[: len(rig) // 2 - 7],
        "rig_nan.toml": _replace_key(rig, "mass_kg", "nan").encode(),
        "rig_inf.toml": _replace_key(rig, "stroke_m", "inf").encode(),
        "rig_wrong_type.toml": _replace_key(rig, "mass_kg", '"heavy"').encode(),
        "rig_negative.toml": _replace_key(rig, "mass_kg", "-0.675").encode(),
        "rig_unknown_key.toml": (rig + "\n[piston2]\nmass_kg = 1.0\n").encode(),
        "rig_array.toml": _replace_key(rig, "mass_kg", "[0.675]").encode(),
        "rig_huge.toml": b"# padding\n" * 300_000 + rig.encode() + b"\n[bogus]\nx = 1\n",
        "rig_backend_serial.toml": _replace_key(rig, "backend", '"serial"').encode(),
        # controller files
        "ctrl_latin1.toml": "# Regler für Jürgen\n".encode("latin-1") + ctrl.encode(),
        "ctrl_truncated.toml": ctrl.encode()[: len(ctrl) // 3],
        "ctrl_nan.toml": _replace_key(ctrl, "amplitude_pa", "nan").encode(),
        "ctrl_wrong_type.toml": _replace_key(ctrl, "amplitude_pa", "true").encode(),
        "ctrl_negative.toml": _replace_key(ctrl, "amplitude_pa", "-1.0").encode(),
        "ctrl_unknown_kind.toml": _replace_key(ctrl, "kind", '"smc9"').encode(),
        "ctrl_huge.toml": b"# padding\n" * 300_000 + b"kind = 3\n",
        # profiles
        "prof_latin1.csv": "# Profil für Jürgen\nt_s,setpoint_mm\n0.5,10\n".encode("latin-1"),
        "prof_header_only.csv": b"t_s,setpoint_mm\n",
        "prof_bad_header.csv": b"time,position\n0.5,10\n",
        "prof_truncated.csv": b"t_s,setpoint_mm\n0.5,",
        "prof_nan.csv": b"t_s,setpoint_mm\n0.5,nan\n",
        "prof_inf_time.csv": b"t_s,setpoint_mm\ninf,10\n",
        "prof_text.csv": b"t_s,setpoint_mm\n0.5,ten\n",
        "prof_out_of_stroke.csv": b"t_s,setpoint_mm\n0.5,1000\n",
        "prof_negative.csv": b"t_s,setpoint_mm\n0.5,-5\n",
        "prof_backwards.csv": b"t_s,setpoint_mm\n2.0,10\n1.0,20\n",
        "prof_three_fields.csv": b"t_s,setpoint_mm\n0.5,10,99\n",
        "prof_huge.csv": b"t_s,setpoint_mm\n" + b"".join(b"%d,10\n" % (i + 1) for i in range(200_000)) + b"x,y\n",
        "prof_ok.csv": b"t_s,setpoint_mm\n0.2,10\n",
        "prof_nan.toml": b"end_s = nan\n[[step]]\nt_s = 0.5\nsetpoint_mm = 10.0\n",
        "prof_wrong_type.toml": b'end_s = "late"\n[[step]]\nt_s = 0.5\nsetpoint_mm = 10.0\n',
        "prof_missing_end.toml": b"[[step]]\nt_s = 0.5\nsetpoint_mm = 10.0\n",
        "prof_unknown_key.toml": b"end_s = 2.0\nspeed = 3\n[[step]]\nt_s = 0.5\nsetpoint_mm = 10.0\n",
        "prof_end_before.toml": b"end_s = 0.1\n[[step]]\nt_s = 0.5\nsetpoint_mm = 10.0\n",
        "prof_empty_steps.toml": b"end_s = 2.0\nstep = []\n",
        "prof_end_huge.toml": b"end_s = 1e12\n[[step]]\nt_s = 0.5\nsetpoint_mm = 10.0\n",
        "prof_truncated.toml": b"end_s = 2.0\n[[step]]\nt_s = 0.",
        # step-response data for fit-foptd
        "fit_header_only.csv": b"t_s,response\n",
        "fit_text.csv": b"t_s,response\n" + b"".join(b"%g,abc\n" % (i * 0.01) for i in range(20)),
        "fit_nan.csv": b"t_s,response\n" + b"".join(b"%g,nan\n" % (i * 0.01) for i in range(20)),
        "fit_missing_column.csv": b"t_s,y\n" + b"".join(b"%g,1\n" % (i * 0.01) for i in range(20)),
        "fit_few.csv": b"t_s,response\n0,0\n0.1,1\n0.2,1\n",
        "fit_zero.csv": b"t_s,response\n" + b"".join(b"%g,0\n" % (i * 0.01) for i in range(50)),
        "fit_negative.csv": b"t_s,response\n" + b"".join(b"%g,%g\n" % (i * 0.01, 0.0 if i < 5 else -1.0) for i in range(50)),
        "fit_noise.csv": _noise_csv(),
        "fit_backwards.csv": b"t_s,response\n" + b"".join(b"%g,%g\n" % (1 - i * 0.01, 0.0 if i < 5 else 1.0) for i in range(50)),
        "fit_latin1.csv": "# Sprungantwort, Jürgen\n".encode("latin-1") + b"t_s,response\n0,0\n",
        "fit_three_fields.csv": b"t_s,response\n" + b"".join(b"%g,%g\n" % (i * 0.01, 0.0 if i < 5 else 1.0) for i in range(30)) + b"0.5,1,7\n",
        # force data
        "force_fit_text.csv": b"input,output\n" + b"1,x\n" * 30,
        "force_fit_one_column.csv": b"input\n" + b"1\n" * 30,
        "force_fit_inf.csv": b"input,output\n" + b"1,2\n" * 10 + b"inf,2\n" + b"1,2\n" * 10,
        "cal_no_channels.csv": b"t_s,fx_n,fy_n,fz_n\n0,1,2,3\n",
        "cal_text.csv": b"t_s,ch0_v,ch1_v,ch2_v,ch3_v,fx_n,fy_n,fz_n\n0,a,b,c,d,1,2,3\n",
        "sensor_ok.toml": sensor.encode(),
        "sensor_nan_offset.toml": re.sub(r"(?m)^offset_n = .*$", "offset_n = [nan, 0.0, 0.0]", sensor).encode(),
        "sensor_wrong_type.toml": re.sub(r"(?m)^offset_n = .*$", 'offset_n = "zero"', sensor).encode(),
        "sensor_short_offset.toml": re.sub(r"(?m)^offset_n = .*$", "offset_n = [0.0]", sensor).encode(),
        "sensor_bad_format.toml": sensor.replace("pneumri-force-sensor", "something-else").encode(),
        "sensor_truncated.toml": sensor.encode()[: len(sensor) // 2],
        "sensor_latin1.toml": "# Sensor von Jürgen\n".encode("latin-1") + sensor.encode(),
        "raw_ok.csv": b"t_s,ch0_v,ch1_v,ch2_v,ch3_v\n0,1,2,3,4\n0.1,1,2,3,4\n",
        "raw_missing_channel.csv": b"t_s,ch0_v,ch1_v\n0,1,2\n",
        "raw_nan.csv": b"t_s,ch0_v,ch1_v,ch2_v,ch3_v\n0,nan,2,3,4\n",
        "raw_header_only.csv": b"t_s,ch0_v,ch1_v,ch2_v,ch3_v\n",
        # MRI
        "rois_latin1.toml": "# Bereiche, Jürgen\n".encode("latin-1") + b"[regions]\n",
        "rois_truncated.toml": b"[regions.signal]\nrect = [1, 2,",
        "rois_wrong_type.toml": b'[regions]\nsignal = "everywhere"\nnoise = 3\n',
        "rois_nan.toml": b"[regions.signal]\nrect = [nan, 0, 10, 10]\n[regions.noise]\nrect = [0, 0, 5, 5]\n",
        "image_text.dcm": b"this is not a DICOM file\n",
        "rois_ok.toml": (Path(__file__).resolve().parents[2] / "examples" / "mri_rois.toml").read_bytes(),
        # logs
        "log_text.mcap": b"t_s,x\n0,1\n",
    }
    return files


def _noise_csv() -> bytes:
    import numpy as np

    rng = np.random.default_rng(7)
    y = rng.uniform(0.0, 1.0, 200)
    y[0] = 0.0
    y[-30:] = 1.0 + rng.normal(0.0, 0.05, 30)  # ends near 1, but no step response in between
    y[1:-30] = rng.uniform(-1.0, 2.0, 169)
    return b"t_s,response\n" + b"".join(b"%g,%g\n" % (i * 0.01, v) for i, v in enumerate(y))


_FILES: dict[str, bytes] | None = None


def input_files() -> dict[str, bytes]:
    global _FILES
    if _FILES is None:
        _FILES = _input_files()
    return _FILES


def prepare(scratch: Path, argv: list[str]) -> None:
    for rel, content in USER_FILES.items():
        p = scratch / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content)
    files = input_files()
    for arg in argv:
        for part in re.split(r"[=,]", arg):
            if part in files:
                if files[part] is None:
                    (scratch / part).mkdir(exist_ok=True)
                else:
                    (scratch / part).write_bytes(files[part])


def snapshot(root: Path) -> dict[str, str]:
    """relative path -> content hash ('dir' for directories) of everything under `root`."""
    out = {}
    for dirpath, dirs, names in os.walk(root):
        for d in dirs:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = "dir"
        for n in names:
            p = os.path.join(dirpath, n)
            with open(p, "rb") as f:
                out[os.path.relpath(p, root)] = hashlib.sha256(f.read()).hexdigest()
    return out


# -- the cases ----------------------------------------------------------------

@dataclass
class Case:
    id: str
    argv: list[str]
    #: the message must contain one of these (the flag, field or path)
    names: tuple[str, ...]
    core: bool = False  # fixed in the Rust core: run as a subprocess
    subprocess: bool = False  # a crash could take pytest down
    marks: list = field(default_factory=list)


CASES: list[Case] = []


def case(id: str, argv: str | list[str], *names: str, core: bool = False, sub: bool = False) -> None:
    args = argv.split() if isinstance(argv, str) else list(argv)
    CASES.append(Case(id, args, names, core=core, subprocess=sub or core))


FAST = ["--hold-s", "0.5", "--profile", "prof_ok.csv"]

# ---- the list ----
case("issue-out-dot", "simulate --out .", "--out", "working directory")
case("issue-out-empty", ["simulate", "--out", ""], "--out")
case("issue-out-dotdot", "simulate --out ..", "--out")
case("issue-out-nonempty-dir", "simulate --out out_full", "--out", "out_full")
case("issue-out-onto-file", "simulate --out notes.txt", "--out", "notes.txt")
case("issue-out-root", "simulate --out /", "--out")
case("issue-mri-report-out-dot", "mri report --baseline image_text.dcm image_text.dcm --rois rois_truncated.toml --out .", "--out")
for cmd in ("compare", "sweep", "step-response", "line-response"):
    case(f"issue-{cmd}-out-nonempty-dir", f"{cmd} --out out_full", "--out", "out_full")
case("issue-hold-1e12", "simulate --hold-s 1e12 --profile prof_ok.csv --out o", "--hold-s")
case("issue-hold-1e308", "simulate --hold-s 1e308 --profile prof_ok.csv --out o", "--hold-s")
case("issue-dt-1e-12", "step-response --dt-s 1e-12 --out o", "--dt-s")
case("issue-profile-step-empty", "simulate --profile prof_empty_steps.toml --out o", "step", "profile", core=True)
case("issue-connect-timeout-nan", "run --backend virtual --set hardware.virtual.connect_timeout_s=nan --duration-s 0.2 --no-status", "connect_timeout_s", core=True)
case("issue-binary-rig", "simulate --rig binary.toml --out o", "binary.toml")
case("issue-latin1-rig", "simulate --rig rig_latin1.toml --out o", "rig_latin1.toml")
case("issue-latin1-controller", "simulate --controller ctrl_latin1.toml --out o", "ctrl_latin1.toml")
case("issue-latin1-profile", "simulate --profile prof_latin1.csv --out o", "prof_latin1.csv")
case("issue-latin1-fit-csv", "fit-foptd fit_latin1.csv", "fit_latin1.csv")
case("issue-out-proc", "simulate --out /proc/pneumri-out", "--out", "/proc")
case("issue-out-sys", "simulate --out /sys/pneumri-out", "--out", "/sys")
case("issue-out-below-file", "simulate --out notes.txt/run", "--out", "notes.txt")
case("issue-calibrate-out-dir", "force calibrate cal_text.csv --out results", "--out", "results")
case("issue-log-export-out-dir", "log export log_text.mcap --out results", "--out", "results")
case("issue-compare-dup", "compare --controllers smc1,smc1 --out o", "--controllers")
case("issue-compare-dup-path", "compare --controllers smc1,ctrl_dup/smc1.toml --out o", "--controllers")
case("issue-compare-comma", "compare --controllers , --out o", "--controllers")
case("issue-compare-empty", ["compare", "--controllers", "", "--out", "o"], "--controllers")
case("issue-sweep-seed-negative", "sweep --seed -5 --out o", "--seed")
case("issue-fit-empty-csv", "fit-foptd empty.csv", "empty.csv")
case("issue-fit-text-csv", "fit-foptd fit_text.csv", "fit_text.csv", "response")
case("issue-line-linear-long", "line-response --model linear --duration-s 1e6 --out o", "--duration-s")
case("issue-sweep-random-huge", "sweep --random 1000000000 --out o", "--random")
case("issue-line-cells-huge", "line-response --cells 1000000 --out o", "--cells")
case("issue-step-distributed-tiny-dt", "step-response --line-model distributed --dt-s 1e-9 --out o", "--dt-s")
case("issue-line-step-negative", "line-response --step-kpa -500 --out o", "--step-kpa")
case("issue-fit-noise", "fit-foptd fit_noise.csv", "response")
case("issue-fit-zero", "fit-foptd fit_zero.csv", "response")
case("issue-fit-negative-step", "fit-foptd fit_negative.csv", "response")
case("issue-mass-1e308", "simulate --set piston.mass_kg=1e308 --out o", "mass_kg", core=True)
case("issue-amplitude-1e308", "simulate --controller-set amplitude_pa=1e308 --out o", "amplitude_pa", core=True)
case("issue-diameter-1e-9", "simulate --set line.inner_diameter_m=1e-9 --out o", "inner_diameter_m", core=True)
case("issue-stroke-1e308", "simulate --set cylinder.stroke_m=1e308 --out o", "stroke_m", core=True)
case("issue-simulate-backend-serial", "simulate --rig rig_backend_serial.toml --out o", "backend", core=True)
case("issue-simulate-inverted-soft-limits", "simulate --set hardware.safety.soft_min_m=0.15 --set hardware.safety.soft_max_m=0.01 --out o", "soft_m", core=True)
case("issue-simulate-unknown-safety-key", "simulate --set hardware.safety.bogus_key=1.0 --out o", "bogus_key", core=True)
case("issue-simulate-rt-priority", "simulate --set hardware.rt_priority=500 --out o", "rt_priority", core=True)
case("issue-three-field-row", "simulate --profile prof_three_fields.csv --out o", "prof_three_fields.csv", "line 2")
case("issue-mri-snr-frame-negative", "mri snr image_text.dcm --signal-roi 0,0,4,4 --noise-roi 4,4,8,8 --frame -1", "--frame")
case("issue-fault-glitch-negative", "run --backend virtual --fault encoder_glitch@-5 --no-status", "--fault")
case("issue-fault-glitch-nan", "run --backend virtual --fault encoder_glitch@nan --no-status", "--fault")
case("issue-virtual-address-garbage", ["run", "--backend", "virtual", "--set", 'hardware.virtual.address="not an address"', "--duration-s", "0.2", "--no-status"], "address", core=True)
case("issue-run-address-garbage", "run --backend virtual --address garbage --no-status", "--address")
case("issue-run-fault-bogus", "run --backend virtual --fault bogus@1 --no-status", "--fault", "bogus")
case("issue-log-below-file", "run --backend mock --log notes.txt/x.mcap --no-status", "--log", "notes.txt")
case("issue-line-length-huge", "line-response --length-m 1e308 --out o", "--length-m")
case("issue-force-convert-nan-offset", "force convert sensor_nan_offset.toml raw_ok.csv", "offset_n")
case("issue-comedi-valve-channels", "run --backend comedi --set hardware.comedi.valve_channels=[0] --no-status", "valve_channels", core=True)
case("issue-profile-end-huge", "simulate --profile prof_end_huge.toml --out o", "end_s", core=True)

# ---- files of every kind, on every command that reads them ----
RIG_FILES = {
    "empty.toml": ("empty.toml", "rig"), "binary.toml": ("binary.toml",), "rig_latin1.toml": ("rig_latin1.toml",),
    "rig_truncated.toml": ("rig_truncated.toml", "rig"), "rig_nan.toml": ("mass_kg",), "rig_inf.toml": ("stroke_m",),
    "rig_wrong_type.toml": ("mass_kg",), "rig_negative.toml": ("mass_kg",), "rig_unknown_key.toml": ("piston2",),
    "rig_array.toml": ("mass_kg",), "rig_huge.toml": ("bogus", "rig"), "dir_input": ("dir_input",),
    "missing.toml": ("missing.toml",), "rig_utf16.toml": ("rig_utf16.toml",),
}
RIG_COMMANDS = {
    "simulate": "simulate --out o", "compare": "compare --out o", "sweep": "sweep --out o",
    "step-response": "step-response --out o", "line-response": "line-response --out o",
    "run": "run --backend mock --no-status", "virtual-rig": "virtual-rig --address 127.0.0.1:0 --quiet",
}
for fname, names in RIG_FILES.items():
    for cmd, base in RIG_COMMANDS.items():
        case(f"rig-{cmd}-{fname}", f"{base} --rig {fname}", *names)

CONTROLLER_FILES = {
    "empty.toml": ("empty.toml", "kind", "controller"), "binary.toml": ("binary.toml",), "ctrl_latin1.toml": ("ctrl_latin1.toml",),
    "ctrl_truncated.toml": ("ctrl_truncated.toml", "controller"), "ctrl_nan.toml": ("amplitude_pa",),
    "ctrl_wrong_type.toml": ("amplitude_pa",), "ctrl_negative.toml": ("amplitude_pa",), "ctrl_unknown_kind.toml": ("kind", "smc9"),
    "ctrl_huge.toml": ("kind",), "dir_input": ("dir_input",), "missing.toml": ("missing.toml",),
}
for fname, names in CONTROLLER_FILES.items():
    case(f"controller-simulate-{fname}", f"simulate --out o --controller {fname}", *names)
    case(f"controller-run-{fname}", f"run --backend mock --no-status --controller {fname}", *names)
    case(f"controller-compare-{fname}", f"compare --out o --controllers smc1,{fname}", *names)

PROFILE_FILES = {
    "empty.csv": ("empty", "profile"), "binary.csv": ("binary.csv",), "prof_latin1.csv": ("prof_latin1.csv",),
    "prof_header_only.csv": ("profile", "row"), "prof_bad_header.csv": ("header", "t_s"), "prof_truncated.csv": ("prof_truncated.csv", "line 2", "profile"),
    "prof_nan.csv": ("setpoint_mm",), "prof_inf_time.csv": ("t_s",), "prof_text.csv": ("setpoint_mm",),
    "prof_out_of_stroke.csv": ("setpoint_mm",), "prof_negative.csv": ("setpoint_mm",), "prof_backwards.csv": ("t_s",),
    "prof_three_fields.csv": ("prof_three_fields.csv",), "prof_huge.csv": ("prof_huge.csv", "t_s", "profile"),
    "prof_nan.toml": ("end_s",), "prof_wrong_type.toml": ("end_s",), "prof_missing_end.toml": ("end_s",),
    "prof_unknown_key.toml": ("speed",), "prof_end_before.toml": ("end_s",), "prof_truncated.toml": ("profile",),
    "empty.toml": ("end_s", "profile"), "binary.toml": ("binary.toml",), "dir_input": ("dir_input",), "missing.csv": ("missing.csv",),
    "prof_utf16.csv": ("prof_utf16.csv",),
}
PROFILE_COMMANDS = {"simulate": "simulate --out o", "compare": "compare --out o --controllers smc1", "sweep": "sweep --out o --controllers smc1 --random 0",
                    "run": "run --backend mock --no-status"}
for fname, names in PROFILE_FILES.items():
    for cmd, base in PROFILE_COMMANDS.items():
        case(f"profile-{cmd}-{fname}", f"{base} --profile {fname}", *names)

FIT_FILES = {
    "empty.csv": ("empty.csv",), "binary.csv": ("binary.csv",), "fit_header_only.csv": ("t_s", "samples"),
    "fit_text.csv": ("response",), "fit_nan.csv": ("response",), "fit_missing_column.csv": ("response",),
    "fit_few.csv": ("t_s", "samples"), "fit_backwards.csv": ("t_s",), "fit_three_fields.csv": ("fit_three_fields.csv",),
    "dir_input": ("dir_input",), "missing.csv": ("missing.csv",), "fit_utf16.csv": ("fit_utf16.csv",),
    "fit_truncated.csv": ("response",), "fit_huge.csv": ("response",),
}
for fname, names in FIT_FILES.items():
    case(f"fit-foptd-{fname}", f"fit-foptd {fname}", *names)
case("fit-foptd-threshold-nan", "fit-foptd fit_zero.csv --delay-threshold nan", "--delay-threshold")
case("fit-foptd-threshold-big", "fit-foptd fit_zero.csv --delay-threshold 2", "--delay-threshold")

FORCE_CASES = {
    "fit-empty": ("force fit empty.csv --out m.toml", "empty.csv"),
    "fit-binary": ("force fit binary.csv --out m.toml", "binary.csv"),
    "fit-text": ("force fit force_fit_text.csv --out m.toml", "output"),
    "fit-one-column": ("force fit force_fit_one_column.csv --out m.toml", "output"),
    "fit-inf": ("force fit force_fit_inf.csv --out m.toml", "input"),
    "fit-missing": ("force fit missing.csv --out m.toml", "missing.csv"),
    "fit-out-existing": ("force fit force_fit_text.csv --out notes.txt", "notes.txt"),
    "fit-out-dir": ("force fit force_fit_text.csv --out results", "results"),
    "fit-out-proc": ("force fit force_fit_text.csv --out /proc/m.toml", "/proc"),
    "fit-operators-zero": ("force fit force_fit_text.csv --out m.toml --operators 0", "--operators"),
    "fit-holdout-big": ("force fit force_fit_text.csv --out m.toml --holdout 5", "--holdout"),
    "calibrate-empty": ("force calibrate empty.csv --out s.toml", "empty.csv"),
    "calibrate-binary": ("force calibrate binary.csv --out s.toml", "binary.csv"),
    "calibrate-no-channels": ("force calibrate cal_no_channels.csv --out s.toml", "ch"),
    "calibrate-text": ("force calibrate cal_text.csv --out s.toml", "ch0_v"),
    "calibrate-out-existing": ("force calibrate cal_text.csv --out notes.txt", "notes.txt"),
    "calibrate-out-below-file": ("force calibrate cal_text.csv --out notes.txt/s.toml", "notes.txt"),
    "convert-sensor-empty": ("force convert empty.toml raw_ok.csv", "format"),
    "convert-sensor-binary": ("force convert binary.toml raw_ok.csv", "binary.toml"),
    "convert-sensor-latin1": ("force convert sensor_latin1.toml raw_ok.csv", "sensor_latin1.toml"),
    "convert-sensor-truncated": ("force convert sensor_truncated.toml raw_ok.csv", "sensor_truncated.toml"),
    "convert-sensor-wrong-type": ("force convert sensor_wrong_type.toml raw_ok.csv", "offset_n"),
    "convert-sensor-short-offset": ("force convert sensor_short_offset.toml raw_ok.csv", "offset_n"),
    "convert-sensor-bad-format": ("force convert sensor_bad_format.toml raw_ok.csv", "format"),
    "convert-sensor-dir": ("force convert dir_input raw_ok.csv", "dir_input"),
    "convert-raw-empty": ("force convert sensor_ok.toml empty.csv", "empty.csv"),
    "convert-raw-binary": ("force convert sensor_ok.toml binary.csv", "binary.csv"),
    "convert-raw-missing-channel": ("force convert sensor_ok.toml raw_missing_channel.csv", "ch2_v"),
    "convert-raw-nan": ("force convert sensor_ok.toml raw_nan.csv", "ch0_v"),
    "convert-raw-header-only": ("force convert sensor_ok.toml raw_header_only.csv", "rows"),
    "convert-out-existing": ("force convert sensor_ok.toml raw_ok.csv --out notes.txt", "notes.txt"),
    "convert-out-dir": ("force convert sensor_ok.toml raw_ok.csv --out results", "results"),
}
for cid, (argv, name) in FORCE_CASES.items():
    case(f"force-{cid}", argv, name)

SNR = "mri snr image_text.dcm --signal-roi 0,0,4,4 --noise-roi 4,4,8,8"
MRI_CASES = {
    "snr-image-text": (SNR, "image_text.dcm"),
    "snr-image-empty": ("mri snr empty.csv --signal-roi 0,0,4,4 --noise-roi 4,4,8,8", "empty.csv"),
    "snr-image-binary": ("mri snr binary.toml --signal-roi 0,0,4,4 --noise-roi 4,4,8,8", "binary.toml"),
    "snr-image-missing": ("mri snr missing.dcm --signal-roi 0,0,4,4 --noise-roi 4,4,8,8", "missing.dcm"),
    "snr-frame2-negative": ("mri snr image_text.dcm image_text.dcm --method difference --signal-roi 0,0,4,4 --frame2 -3", "--frame2"),
    "snr-roi-text": ("mri snr image_text.dcm --signal-roi a,b,c,d --noise-roi 4,4,8,8", "--signal-roi"),
    "snr-roi-nan": ("mri snr image_text.dcm --signal-roi nan,0,4,4 --noise-roi 4,4,8,8", "--signal-roi"),
    "snr-min-pixels-zero": (SNR + " --min-pixels 0", "--min-pixels"),
    "snr-rois-latin1": ("mri snr image_text.dcm --rois rois_latin1.toml", "rois_latin1.toml"),
    "snr-rois-binary": ("mri snr image_text.dcm --rois binary.toml", "binary.toml"),
    "snr-rois-truncated": ("mri snr image_text.dcm --rois rois_truncated.toml", "rois_truncated.toml"),
    "snr-rois-wrong-type": ("mri snr image_text.dcm --rois rois_wrong_type.toml", "signal", "regions"),
    "snr-rois-nan": ("mri snr image_text.dcm --rois rois_nan.toml", "signal", "rect"),
    "snr-rois-empty": ("mri snr image_text.dcm --rois empty.toml", "regions", "--rois"),
    "report-out-nonempty": ("mri report --baseline image_text.dcm image_text.dcm --rois rois_nan.toml --out out_full", "out_full"),
    "report-out-file": ("mri report --baseline image_text.dcm image_text.dcm --rois rois_nan.toml --out notes.txt", "notes.txt"),
    "report-rois-binary": ("mri report --baseline image_text.dcm image_text.dcm --rois binary.toml --out o", "binary.toml"),
    "report-frame-negative": ("mri report --baseline image_text.dcm image_text.dcm --rois rois_nan.toml --out o --frame -2", "--frame"),
    "report-threshold-nan": ("mri report --baseline image_text.dcm image_text.dcm --rois rois_ok.toml --out o --threshold nan", "threshold"),
    "report-threshold-negative": ("mri report --baseline image_text.dcm image_text.dcm --rois rois_ok.toml --out o --threshold -5", "threshold"),
    "report-baseline-text": ("mri report --baseline image_text.dcm image_text.dcm --rois rois_ok.toml --out o", "image_text.dcm"),
    "report-baseline-binary": ("mri report --baseline binary.toml image_text.dcm --rois rois_ok.toml --out o", "binary.toml"),
    "report-condition-missing": ("mri report --baseline image_text.dcm missing.dcm --rois rois_ok.toml --out o", "dcm"),
    "report-labels-empty": ("mri report --baseline image_text.dcm image_text.dcm --rois rois_ok.toml --out o --labels a,", "--labels"),
}
for cid, (argv, *names) in MRI_CASES.items():
    case(f"mri-{cid}", argv, *names)

LOG_CASES = {
    "summary-text": ("log summary log_text.mcap", "log_text.mcap"),
    "summary-empty": ("log summary empty.csv", "empty.csv"),
    "summary-binary": ("log summary binary.csv", "binary.csv"),
    "summary-missing": ("log summary missing.mcap", "missing.mcap"),
    "summary-dir": ("log summary dir_input", "dir_input"),
    "export-text": ("log export log_text.mcap --out x.csv", "log_text.mcap"),
    "export-binary": ("log export binary.csv --out x.csv", "binary.csv"),
    "export-out-existing": ("log export log_text.mcap --out notes.txt", "notes.txt"),
    "export-out-empty": (["log", "export", "log_text.mcap", "--out", ""], "--out"),
    "export-out-proc": ("log export log_text.mcap --out /proc/x.csv", "/proc"),
}
for cid, (argv, *names) in LOG_CASES.items():
    case(f"log-{cid}", argv, *names)

# ---- numbers: NaN, inf, negative, zero, absurdly large ----
NUMBER_FLAGS = [
    ("simulate --out o", "--hold-s", ["nan", "inf", "-1", "0", "1e308"]),
    ("compare --out o --controllers smc1", "--hold-s", ["nan", "-inf", "1e12"]),
    ("sweep --out o --controllers smc1", "--hold-s", ["nan", "1e12"]),
    ("sweep --out o --controllers smc1", "--spread", ["nan", "-0.1", "1", "inf"]),
    ("sweep --out o --controllers smc1", "--random", ["-1", "1000001"]),
    ("sweep --out o --controllers smc1", "--seed", ["-1", str(2**64)]),
    ("step-response --out o", "--duration-s", ["nan", "inf", "0", "-1", "1e6"]),
    ("step-response --out o", "--dt-s", ["nan", "0", "-1e-4", "1", "1e-7"]),
    ("line-response --out o", "--length-m", ["nan", "0", "-9", "inf", "1e4"]),
    ("line-response --out o", "--diameter-mm", ["nan", "0", "-1", "1e-6", "1e6"]),
    ("line-response --out o", "--mean-pressure-kpa-abs", ["nan", "0", "-101", "1e9"]),
    ("line-response --out o", "--end-volume-cm3", ["nan", "0", "-20", "1e12"]),
    ("line-response --out o", "--step-kpa", ["nan", "0", "-380", "inf", "1e9"]),
    ("line-response --out o", "--duration-s", ["nan", "0", "-1", "1e6"]),
    ("line-response --out o", "--cells", ["0", "1", "-5", "10001"]),
    ("line-response --out o --model linear", "--duration-s", ["1e7", "inf"]),
    ("run --backend mock --no-status", "--duration-s", ["nan", "0", "-1", "1e9"]),
    ("run --backend mock --no-status", "--hold-s", ["nan", "1e12"]),
    ("mri report --baseline image_text.dcm image_text.dcm --rois rois_nan.toml --out o", "--frame", ["-1"]),
    ("mri snr image_text.dcm --signal-roi 0,0,4,4 --noise-roi 4,4,8,8", "--frame", ["-5"]),
]
for base, flag, values in NUMBER_FLAGS:
    for v in values:
        case(f"number-{base.split()[0]}{flag}={v}", base.split() + [flag, v], flag)

FAULT_SPECS = ["encoder_glitch@inf", "encoder_glitch@-0.1", "encoder_glitch@1e9", "encoder_glitch@1:nan",
               "encoder_glitch", "@1", "nofault@1", "valve_stuck@x"]
for spec in FAULT_SPECS:
    case(f"fault-run-{spec}", ["run", "--backend", "virtual", "--no-status", "--fault", spec], "--fault")
    case(f"fault-virtual-rig-{spec}", ["virtual-rig", "--address", "127.0.0.1:0", "--quiet", "--fault", spec], "--fault")
for addr in ["garbage", "127.0.0.1", "127.0.0.1:99999", "127.0.0.1:-1", ":47600", "host name:1", "127.0.0.1:0"]:
    case(f"address-run-{addr}", ["run", "--backend", "virtual", "--no-status", "--address", addr], "--address")
for addr in ["garbage", "127.0.0.1:70000"]:
    case(f"address-virtual-rig-{addr}", ["virtual-rig", "--quiet", "--address", addr], "--address")

# ---- overrides ----
SET_CASES = {
    "no-equals": ("piston.mass_kg", "--set"),
    "unknown-key": ("piston.mass_lb=1", "mass_lb"),
    "nan": ("piston.mass_kg=nan", "mass_kg"),
    "text": ("piston.mass_kg=heavy", "mass_kg"),
    "negative": ("piston.mass_kg=-1", "mass_kg"),
    "table": ("piston=3", "piston"),
    "cells-huge": ("line.cells=100000", "cells"),
    "cells-zero": ("line.cells=0", "cells"),
}
for cid, (value, name) in SET_CASES.items():
    case(f"set-simulate-{cid}", ["simulate", "--out", "o", "--set", value], name)
    case(f"set-run-{cid}", ["run", "--backend", "mock", "--no-status", "--set", value], name)
for cid, (value, name) in {"nan": ("amplitude_pa=nan", "amplitude_pa"), "unknown": ("gain_x=1", "gain_x"),
                           "no-equals": ("amplitude_pa", "--controller-set"), "negative": ("boundary_layer_m=-1", "boundary_layer_m")}.items():
    case(f"controller-set-simulate-{cid}", ["simulate", "--out", "o", "--controller-set", value], name)
    case(f"controller-set-run-{cid}", ["run", "--backend", "mock", "--no-status", "--controller-set", value], name)

# ---- a run that fails on its input leaves no --log (nor its temporary) ----
case("log-run-bad-rig-value", "run --backend mock --no-status --set hardware.rt_priority=500 --log new/run.mcap", "rt_priority")
case("log-run-bad-controller", "run --backend mock --no-status --controller ctrl_nan.toml --log run.mcap", "amplitude_pa")
case("log-run-bad-profile", "run --backend mock --no-status --profile prof_out_of_stroke.csv --log run.mcap", "setpoint_mm")

# ---- output targets of every command ----
OUTPUT_COMMANDS = {
    "simulate": ["simulate", *FAST, "--out"],
    "compare": ["compare", *FAST, "--controllers", "smc1", "--out"],
    "sweep": ["sweep", *FAST, "--controllers", "smc1", "--random", "0", "--out"],
    "step-response": ["step-response", "--out"],
    "line-response": ["line-response", "--out"],
    "mri-report": ["mri", "report", "--baseline", "image_text.dcm", "image_text.dcm", "--rois", "rois_nan.toml", "--out"],
}
BAD_DIR_TARGETS = {
    "dot": (".", "working directory"), "dotdot": ("..", "--out"), "empty": ("", "--out"), "root": ("/", "root"),
    "file": ("notes.txt", "notes.txt"), "below-file": ("notes.txt/x", "notes.txt"), "nonempty": ("results", "results"),
    "proc": ("/proc/self/pneumri", "/proc"), "sys": ("/sys/pneumri", "/sys"), "dev": ("/dev/pneumri", "/dev"),
}
for cmd, argv in OUTPUT_COMMANDS.items():
    for tid, (target, name) in BAD_DIR_TARGETS.items():
        case(f"out-{cmd}-{tid}", argv + [target], name)
FILE_OUTPUT_COMMANDS = {
    "force-fit": ["force", "fit", "force_fit_text.csv", "--out"],
    "force-calibrate": ["force", "calibrate", "cal_text.csv", "--out"],
    "force-convert": ["force", "convert", "sensor_ok.toml", "raw_ok.csv", "--out"],
    "log-export": ["log", "export", "log_text.mcap", "--out"],
    "run-log": ["run", "--backend", "mock", "--no-status", *FAST, "--log"],
}
BAD_FILE_TARGETS = {
    "empty": ("", "--"), "root": ("/", "root"), "file": ("notes.txt", "notes.txt"), "dir": ("results", "results"),
    "below-file": ("notes.txt/x", "notes.txt"), "proc": ("/proc/pneumri.out", "/proc"), "dot": (".", "directory"),
}
for cmd, argv in FILE_OUTPUT_COMMANDS.items():
    for tid, (target, name) in BAD_FILE_TARGETS.items():
        case(f"out-{cmd}-{tid}", argv + [target], name)


def _params():
    return [pytest.param(c, id=c.id) for c in CASES]


def test_there_are_enough_cases():
    assert len(CASES) >= 150 + 60
    assert len({c.id for c in CASES}) == len(CASES), "case ids must be unique"


#: how a message says what is allowed ("not a DICOM file" says a DICOM file is)
ALLOWED_WORDS = ("allowed", "expected", "invalid choice", "required", "must", "not a ", "not valid", "give ", "define ")


def _run_subprocess(argv: list[str], cwd: Path) -> tuple[int, str]:
    env = dict(os.environ, PYTHONFAULTHANDLER="0", RUST_BACKTRACE="0")
    p = subprocess.run([sys.executable, "-m", "pneumri", *argv], cwd=cwd, capture_output=True, text=True, timeout=120, env=env)
    return p.returncode, p.stderr


def _run_inprocess(argv: list[str], capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code if isinstance(exc.code, int) else 2
    return code, capsys.readouterr().err


@pytest.mark.parametrize("c", _params())
def test_bad_input(c: Case, tmp_path, monkeypatch, capsys):
    scratch = tmp_path / "work"
    scratch.mkdir()
    prepare(scratch, c.argv)
    if "ctrl_dup/smc1.toml" in c.argv[-3:] or any("ctrl_dup/" in a for a in c.argv):
        (scratch / "ctrl_dup").mkdir()
        (scratch / "ctrl_dup" / "smc1.toml").write_text(_controller_text())
    before = snapshot(scratch)
    monkeypatch.chdir(scratch)
    if c.subprocess or c.argv[0] == "virtual-rig":
        code, err = _run_subprocess(c.argv, scratch)
    else:
        code, err = _run_inprocess(c.argv, capsys)
    assert "Traceback" not in err and "panicked" not in err, err
    assert code == 2, f"exit {code}, expected 2 (input error); stderr: {err[-600:]}"
    assert "error" in err, err
    lower = err.lower()
    assert any(n.lower() in lower for n in c.names), f"message names none of {c.names}: {err[-600:]}"
    assert any(w in lower for w in ALLOWED_WORDS), f"message does not say what is allowed: {err[-600:]}"
    after = snapshot(scratch)
    assert after == before, f"files changed or left behind: {sorted(set(after.items()) ^ set(before.items()))}"
