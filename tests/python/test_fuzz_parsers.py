"""Property tests of the rig, controller and profile parsers (issue 9): whatever
the file or the overrides hold, they parse or raise `InputError` naming a field;
never another exception, never a Rust panic."""

from __future__ import annotations

import math
import os
import tempfile
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pneumri import _core
from pneumri.errors import InputError
from pneumri.force._toml import dumps
from pneumri.profiles import load_profile
from pneumri.rig import load_rig

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

RIG = tomllib.loads(_core.Rig.builtin_toml("desai2011"))
CONTROLLER = tomllib.loads(_core.ControllerConfig.builtin_toml("smc1"))


def _leaves(table: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        out += _leaves(v, key + ".") if isinstance(v, dict) else [key]
    return out


RIG_KEYS = _leaves(RIG)

#: TOML values of every type, the dangerous floats included
toml_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, 1e-9, 1e9, -1.0]),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.booleans(),
    st.text(max_size=12),
    st.lists(st.floats(allow_nan=True), max_size=4),
    st.dictionaries(st.text("abcxyz_", min_size=1, max_size=5), st.integers(-(2**63), 2**63 - 1), max_size=2),
)


def _toml_literal(v) -> str:
    """One value as TOML source text (the --set syntax)."""
    return dumps({"v": v}).split("=", 1)[1].strip()


def _names(msg: str, key: str) -> bool:
    parts = key.split(".")
    return any(p in msg for p in parts)


@SETTINGS
@given(key=st.one_of(st.sampled_from(RIG_KEYS), st.text("abcdefghijklmnopqrstuvwxyz._", min_size=1, max_size=20)), value=toml_values)
def test_any_rig_override_parses_or_names_the_key(key, value):
    try:
        literal = _toml_literal(value)
    except Exception:
        return  # not representable as TOML: nothing a user could type
    try:
        load_rig("desai2011", [f"{key}={literal}"])
    except InputError as exc:
        assert _names(str(exc), key) or "--set" in str(exc), str(exc)


@SETTINGS
@given(raw=st.text(max_size=40))
def test_any_raw_override_text_parses_or_is_an_input_error(raw):
    try:
        load_rig("desai2011", [f"piston.mass_kg={raw}"])
    except InputError as exc:
        assert "mass_kg" in str(exc) or "--set" in str(exc), str(exc)


@st.composite
def mutated_tables(draw, base: dict):
    """`base` with some leaves replaced, deleted or added: (table, names touched)."""
    table = tomllib.loads(dumps(base))  # a deep copy
    touched = []
    for _ in range(draw(st.integers(1, 3))):
        keys = _leaves(table)
        if not keys:
            break
        key = draw(st.sampled_from(keys))
        *path, leaf = key.split(".")
        node = table
        for p in path:
            node = node[p]
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "replace":
            node[leaf] = draw(toml_values)
        elif action == "delete":
            del node[leaf]
        else:
            leaf = draw(st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8))
            node[leaf] = draw(toml_values)
        touched.append(leaf)
        touched += path
    return table, touched


def _parse_file(text: str, loader, suffix: str):
    fd, path = tempfile.mkstemp(suffix=suffix)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        return loader(path)
    finally:
        os.unlink(path)


@SETTINGS
@given(mutated=mutated_tables(RIG))
def test_a_mutated_rig_file_parses_or_names_a_field(mutated):
    table, touched = mutated
    try:
        text = dumps(table)
    except Exception:
        return
    try:
        _parse_file(text, load_rig, ".toml")
    except InputError as exc:
        assert any(name in str(exc) for name in touched), (touched, str(exc))


@SETTINGS
@given(mutated=mutated_tables(CONTROLLER))
def test_a_mutated_controller_file_parses_or_names_a_field(mutated):
    from pneumri.controllers import load_controller

    table, touched = mutated
    try:
        text = dumps(table)
    except Exception:
        return
    try:
        _parse_file(text, load_controller, ".toml")
    except InputError as exc:
        assert any(name in str(exc) for name in touched) or "kind" in str(exc), (touched, str(exc))


@SETTINGS
@given(data=st.binary(max_size=200))
def test_arbitrary_bytes_as_a_rig_file_are_an_input_error(data):
    fd, path = tempfile.mkstemp(suffix=".toml")
    try:
        os.write(fd, data)
        os.close(fd)
        with pytest.raises(InputError, match="rig|pneumri"):
            load_rig(path)
    finally:
        os.unlink(path)


cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(",\n\"", max_size=6),
                  st.sampled_from(["", "1e308", "-1", "0", "0.5", "10", "nan", "inf"]))


@SETTINGS
@given(rows=st.lists(st.lists(cells, min_size=1, max_size=3), max_size=6),
       header=st.sampled_from(["t_s,setpoint_mm", "setpoint_mm,t_s", "t_s", "time,x", ""]),
       hold=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.5, 1e-9, 600.0])))
def test_any_csv_profile_parses_or_names_a_field(rows, header, hold):
    text = header + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    try:
        prof = _parse_file(text, lambda p: load_profile(p, hold), ".csv")
    except InputError as exc:
        assert any(w in str(exc) for w in ("t_s", "setpoint_mm", "profile", "hold")), str(exc)
    else:
        assert math.isfinite(prof.end_s) and all(math.isfinite(t) and math.isfinite(x) for t, x in prof.steps)


step_tables = st.fixed_dictionaries({"t_s": toml_values, "setpoint_mm": toml_values})


@SETTINGS
@given(end=toml_values, steps=st.lists(step_tables, min_size=1, max_size=4),
       extra=st.dictionaries(st.sampled_from(["name", "speed", "end", "step_s"]), toml_values, max_size=1))
def test_any_toml_profile_parses_or_names_a_field(end, steps, extra):
    try:
        text = dumps({"end_s": end, **extra, "step": steps})
    except Exception:
        return
    try:
        prof = _parse_file(text, load_profile, ".toml")
    except InputError as exc:
        assert any(w in str(exc) for w in ("end_s", "t_s", "setpoint_mm", "step", "profile", "name", "speed", "end")), str(exc)
    else:
        assert math.isfinite(prof.end_s) and prof.end_s > 0


def test_a_toml_profile_without_steps_is_an_input_error():
    import subprocess
    import sys

    code = ("from pneumri.profiles import load_profile\nimport sys\n"
            "from pneumri.errors import InputError\n"
            "try:\n    load_profile(sys.argv[1])\nexcept InputError as e:\n    print(e); sys.exit(2)\n")
    fd, path = tempfile.mkstemp(suffix=".toml")
    os.write(fd, b"end_s = 2.0\nstep = []\n")
    os.close(fd)
    try:
        p = subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, timeout=60)
    finally:
        os.unlink(path)
    assert p.returncode == 2 and "step" in p.stdout
