"""The MCAP run log as a file: record order and times, schemas, the run record.

Every record is read in file order with the `mcap` package's stream reader (the
order a viewer plays them). Times are checked against the wall clock of this
test process (an independent clock) and against the loop's run-relative time
`t` of each record; the schemas against the messages they describe.
"""

from __future__ import annotations

import datetime
import json
import time
import tomllib

import pytest

import pneumri
from pneumri.rt.runner import run

# the safe hold ends quickly after the fault, and the comm timeout tolerates
# a descheduled rig process (see test_rt.py)
RIG = ["hardware.safety.safe_hold_s=0.1", "hardware.safety.comm_timeout_s=0.5",
       "hardware.safety.max_consecutive_overruns=100000"]
JSON_TYPES = {"string": str, "integer": int, "number": (int, float), "object": dict, "array": list,
              "boolean": bool, "null": type(None)}


def _records(path):
    """(topic, log_time, publish_time, schema (dict), message (dict)) of every message, in file order."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, out = {}, {}, []
    with open(path, "rb") as f:
        for rec in StreamReader(f, skip_magic=False, emit_chunks=False).records:
            if isinstance(rec, Schema):
                assert rec.encoding == "jsonschema"
                schemas[rec.id] = json.loads(rec.data) if rec.data else {}
            elif isinstance(rec, Channel):
                assert rec.message_encoding == "json"
                channels[rec.id] = (rec.topic, schemas[rec.schema_id])
            elif isinstance(rec, Message):
                topic, schema = channels[rec.channel_id]
                out.append((topic, rec.log_time, rec.publish_time, schema, json.loads(rec.data)))
    return out


def _matches(value, types) -> bool:
    types = types if isinstance(types, list) else [types]
    # JSON has no integer type of its own: a Python bool is not an integer here
    return any(isinstance(value, JSON_TYPES[t]) and not (t in ("integer", "number") and isinstance(value, bool))
               for t in types)


@pytest.fixture(scope="module")
def faulted_run(tmp_path_factory):
    """A run with every topic: run, ticks, a latched fault (virtual rig, injected
    encoder glitch) and the end record, between two readings of the wall clock."""
    d = tmp_path_factory.mktemp("log")
    prof = d / "hold.toml"
    prof.write_text("end_s = 1.5\n[[step]]\nt_s = 0.1\nsetpoint_mm = 1.0\n")
    log = d / "run.mcap"
    before = time.time_ns()
    r = run(pneumri.load_rig("desai2011", RIG), "smc2", str(prof), backend="virtual", log=log,
            faults=["encoder_glitch@0.6"])
    after = time.time_ns()
    assert r.run_info["fault"] == "encoder_jump", r.run_info["fault_message"]
    return log, before, after, r


def test_log_times_are_unix_epoch_and_never_decrease(faulted_run):
    log, before, after, _ = faulted_run
    recs = _records(log)
    topics = [r[0] for r in recs]
    assert topics[0] == "/pneumri/run" and topics[-1] == "/pneumri/end"
    assert {"/pneumri/tick", "/pneumri/fault"} <= set(topics)
    times = [r[1] for r in recs]
    assert all(a <= b for a, b in zip(times, times[1:])), "log times decrease somewhere in the file"
    # epoch-plausible: within the wall-clock interval the run took (no 1970)
    assert before <= times[0] and times[-1] <= after
    assert all(lt == pt for _, lt, pt, _, _ in recs)


def test_record_times_are_the_start_plus_run_time(faulted_run):
    log, _, _, r = faulted_run
    recs = _records(log)
    run_doc = recs[0][4]
    t0 = run_doc["start_unix_ns"]
    assert recs[0][1] == t0
    ticks = [x for x in recs if x[0] == "/pneumri/tick"]
    assert len(ticks) == r.run_info["ticks"]
    # integer nanoseconds: t0 (~1.8e18 ns) is beyond a float's exact range
    for _, log_time, _, _, tick in ticks:
        assert log_time == t0 + round(tick["t"] * 1e9), tick["tick"]
    fault = next(x for x in recs if x[0] == "/pneumri/fault")
    assert fault[1] == t0 + round(fault[4]["t"] * 1e9)
    # the end record comes after every tick, stamped with the last one's time
    assert recs[-1][1] == ticks[-1][1]
    # the ISO 8601 start is the same instant as the nanoseconds: Python's calendar
    # to the microsecond (integer arithmetic), the fraction's digits to the nanosecond
    utc = datetime.datetime.fromisoformat(run_doc["start_utc"])
    assert utc.tzinfo is not None and utc.utcoffset() == datetime.timedelta(0)
    epoch = datetime.datetime(1970, 1, 1, tzinfo=datetime.timezone.utc)
    assert (utc - epoch) // datetime.timedelta(microseconds=1) == t0 // 1000
    assert run_doc["start_utc"].endswith(f".{t0 % 10**9:09d}Z")
    # read_log keeps the run-relative time
    df = pneumri.read_log(log).to_pandas()
    assert 0.0 <= df["t_s"].iloc[0] < 0.002 and (df["t_s"].diff().iloc[1:] > 0).all()
    assert df["t_s"].tolist() == [t[4]["t"] for t in ticks]


def test_every_message_fits_its_schema(faulted_run):
    """Each schema names exactly the fields its messages carry, with their JSON types."""
    log, _, _, _ = faulted_run
    seen = set()
    for topic, _, _, schema, doc in _records(log):
        props = schema.get("properties")
        assert props, f"{topic}: schema without properties"
        assert set(doc) == set(props), (topic, set(doc) ^ set(props))
        for key in schema.get("required", []):
            assert key in doc, (topic, key)
        for key, value in doc.items():
            assert _matches(value, props[key]["type"]), (topic, key, value, props[key]["type"])
        seen.add(topic)
    assert seen == {"/pneumri/run", "/pneumri/tick", "/pneumri/fault", "/pneumri/end"}


def test_run_record_holds_the_rig_and_controller_as_used(faulted_run):
    log, _, _, _ = faulted_run
    doc = _records(log)[0][4]
    rig = tomllib.loads(doc["rig_toml"])
    # the overrides of this run, not the shipped file's values
    assert rig["hardware"]["safety"]["safe_hold_s"] == 0.1
    assert rig["hardware"]["safety"]["comm_timeout_s"] == 0.5
    assert rig["name"] == doc["rig"] == "desai2011"
    ctrl = tomllib.loads(doc["controller_toml"])
    assert ctrl["kind"] == "smc2" and doc["controller"] == "smc2"
    assert ctrl == pneumri.load_controller("smc2").params
    assert doc["backend"] == "virtual" and doc["address"]
    assert doc["software"] == "pneumri-rt " + _crate_version()
    assert doc["profile"]["end_s"] == 1.5 and doc["profile"]["steps"] == [[0.1, 0.001]]


def _crate_version() -> str:
    from importlib.metadata import version

    return version("pneumri")
