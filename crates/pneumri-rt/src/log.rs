//! The run log: MCAP, written by a logger thread that drains the loop's
//! lock-free queue. Messages are JSON (message encoding `json`, schema
//! encoding `jsonschema`), which MCAP tools and the Python `mcap` package read
//! without generated code. Chunks are closed and the file flushed every
//! `FLUSH_EVERY_S` of run time, so a log whose writer was killed is readable up
//! to the last flush (a stream reader stops at the truncated tail).
//!
//! Topics: `/pneumri/run` (once: rig, controller, profile), `/pneumri/tick`
//! (one per tick), `/pneumri/fault` (each latched fault), `/pneumri/end` (once,
//! after a clean shutdown). Field list: docs/rt.md.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Duration;

use pneumri_core::{Sample, SIGNALS};

use crate::supervisor::FaultRecord;
use crate::RtError;

/// Run time between chunk flushes [s].
pub const FLUSH_EVERY_S: f64 = 0.1;

/// One tick as the loop saw it (SI units): the signals a simulation records
/// (`Sample`, named by `pneumri_core::SIGNALS`) and the loop's own.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickRecord {
    pub tick: u64,
    /// the simulator's signals, as measured on the rig (NaN where the rig has none)
    pub sample: Sample,
    /// measured period since the previous tick [s]
    pub period_s: f64,
    /// time from wake-up to the end of the write [s]
    pub work_s: f64,
    /// wake-up lateness after the deadline [s]
    pub latency_s: f64,
    /// unwrapped encoder counts
    pub encoder_counts: i64,
    /// force-sensor input [V]
    pub force_volts: f64,
    /// overruns since the start (cumulative)
    pub overruns: u64,
    /// 0 ok, 1 no data, 2 error
    pub read_status: u8,
    /// 0 ok, 1 safe_hold, 2 vented
    pub supervisor: u8,
}

/// The end-of-run summary.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EndRecord {
    pub ticks: u64,
    pub expected_ticks: u64,
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub dropped_records: u64,
    pub fault: bool,
}

/// What travels from the loop to the logger.
#[derive(Debug, Clone, Copy)]
pub enum LogItem {
    Tick(TickRecord),
    Fault(FaultRecord),
    End(EndRecord),
}

/// Tick fields in message order: (name, unit). Names of `pneumri_core::SIGNALS` where they exist.
/// The loop's own fields of a tick message, besides the `SIGNALS` of `Sample`.
pub const TICK_FIELDS: &[(&str, &str)] = pneumri_core::signals::LOOP_FIELDS;

fn tick_schema() -> String {
    let mut props = String::new();
    for (i, (name, unit)) in TICK_FIELDS.iter().chain(SIGNALS).enumerate() {
        if i > 0 {
            props.push(',');
        }
        let ty = match *name {
            "supervisor" => "\"string\"",
            "tick" | "encoder_counts" | "overruns" | "read_status" => "\"integer\"",
            _ => "[\"number\", \"null\"]",
        };
        let _ = write!(props, "\"{name}\":{{\"type\":{ty},\"description\":\"{unit}\"}}");
    }
    format!("{{\"title\":\"pneumri.Tick\",\"type\":\"object\",\"properties\":{{{props}}}}}")
}

const FAULT_SCHEMA: &str = r#"{"title":"pneumri.Fault","type":"object","properties":{"t":{"type":"number"},"tick":{"type":"integer"},"cause":{"type":"string"},"message":{"type":"string"},"value":{"type":["number","null"]},"limit":{"type":["number","null"]},"detail":{"type":"string"}}}"#;
const RUN_SCHEMA: &str = r#"{"title":"pneumri.Run","type":"object"}"#;
const END_SCHEMA: &str = r#"{"title":"pneumri.End","type":"object","properties":{"ticks":{"type":"integer"},"expected_ticks":{"type":"integer"},"overruns":{"type":"integer"},"skipped_ticks":{"type":"integer"},"dropped_records":{"type":"integer"},"fault":{"type":"boolean"}}}"#;

fn num(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v:e}");
    } else {
        out.push_str("null");
    }
}

/// JSON string literal.
pub fn json_str(s: &str) -> String {
    let mut o = String::with_capacity(s.len() + 2);
    o.push('"');
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            '\n' => o.push_str("\\n"),
            '\r' => o.push_str("\\r"),
            '\t' => o.push_str("\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(o, "\\u{:04x}", c as u32);
            }
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

fn tick_json(r: &TickRecord, out: &mut String) {
    out.clear();
    let state = match r.supervisor {
        0 => "ok",
        1 => "safe_hold",
        _ => "vented",
    };
    let _ = write!(out, "{{\"tick\":{},", r.tick);
    let timing = [("period", r.period_s), ("work", r.work_s), ("latency", r.latency_s), ("force_volts", r.force_volts)];
    let signals = SIGNALS.iter().map(|(name, _)| *name).zip(r.sample.values());
    for (k, v) in timing.into_iter().chain(signals) {
        let _ = write!(out, "\"{k}\":");
        num(out, v);
        out.push(',');
    }
    let _ = write!(
        out,
        "\"encoder_counts\":{},\"overruns\":{},\"read_status\":{},\"supervisor\":\"{state}\"}}",
        r.encoder_counts, r.overruns, r.read_status
    );
}

fn fault_json(f: &FaultRecord) -> String {
    let mut o = String::new();
    let _ = write!(o, "{{\"t\":");
    num(&mut o, f.t_s);
    let _ = write!(o, ",\"tick\":{},\"cause\":{},\"message\":{},\"value\":", f.tick, json_str(f.cause.as_str()), json_str(&f.message()));
    num(&mut o, f.value);
    o.push_str(",\"limit\":");
    num(&mut o, f.limit);
    let _ = write!(o, ",\"detail\":{}}}", json_str(f.detail));
    o
}

/// What the logger did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LogStats {
    pub ticks_written: u64,
    pub faults_written: u64,
}

/// Live one-line status on stderr.
struct StatusLine {
    last_ns: i64,
}

impl StatusLine {
    fn show(&mut self, r: &TickRecord) {
        let now = crate::clock::now_ns();
        if now - self.last_ns < 200_000_000 {
            return;
        }
        self.last_ns = now;
        let state = match r.supervisor {
            0 => "ok",
            1 => "SAFE HOLD",
            _ => "VENTED",
        };
        eprint!(
            "\r t {:7.2} s | x {:8.3} mm | xd {:8.3} mm | e {:+7.3} mm | overruns {} | {}   ",
            r.sample.t_s,
            r.sample.position_m * 1e3,
            r.sample.setpoint_m * 1e3,
            (r.sample.position_m - r.sample.setpoint_m) * 1e3,
            r.overruns,
            state
        );
    }
}

/// Creates the log file and the writer (before the loop starts, so a bad path
/// is an input error, not a fault).
pub struct McapLog {
    writer: mcap::Writer<BufWriter<File>>,
    tick_ch: u16,
    fault_ch: u16,
    end_ch: u16,
    seq: u32,
    last_flush_t: f64,
    buf: String,
}

impl McapLog {
    pub fn create(path: &Path, run_info_json: &str) -> Result<McapLog, RtError> {
        let file = File::create(path).map_err(|e| RtError::Io(format!("--log: cannot create {}: {e}", path.display())))?;
        let io = |e: mcap::McapError| RtError::Io(format!("{}: {e}", path.display()));
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("pneumri-rt ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(256 * 1024))
            .create(BufWriter::new(file))
            .map_err(io)?;
        let meta = BTreeMap::new();
        let s_run = writer.add_schema("pneumri.Run", "jsonschema", RUN_SCHEMA.as_bytes()).map_err(io)?;
        let s_tick = writer.add_schema("pneumri.Tick", "jsonschema", tick_schema().as_bytes()).map_err(io)?;
        let s_fault = writer.add_schema("pneumri.Fault", "jsonschema", FAULT_SCHEMA.as_bytes()).map_err(io)?;
        let s_end = writer.add_schema("pneumri.End", "jsonschema", END_SCHEMA.as_bytes()).map_err(io)?;
        let run_ch = writer.add_channel(s_run, "/pneumri/run", "json", &meta).map_err(io)?;
        let tick_ch = writer.add_channel(s_tick, "/pneumri/tick", "json", &meta).map_err(io)?;
        let fault_ch = writer.add_channel(s_fault, "/pneumri/fault", "json", &meta).map_err(io)?;
        let end_ch = writer.add_channel(s_end, "/pneumri/end", "json", &meta).map_err(io)?;
        let mut log = McapLog { writer, tick_ch, fault_ch, end_ch, seq: 0, last_flush_t: 0.0, buf: String::with_capacity(1024) };
        log.write(run_ch, 0, run_info_json.as_bytes())?;
        log.flush()?;
        Ok(log)
    }

    fn write(&mut self, channel_id: u16, time_ns: u64, data: &[u8]) -> Result<(), RtError> {
        self.seq += 1;
        let header = mcap::records::MessageHeader { channel_id, sequence: self.seq, log_time: time_ns, publish_time: time_ns };
        self.writer.write_to_known_channel(&header, data).map_err(|e| RtError::Io(e.to_string()))
    }

    /// Closes the current chunk and flushes the file.
    pub fn flush(&mut self) -> Result<(), RtError> {
        self.writer.flush().map_err(|e| RtError::Io(e.to_string()))
    }

    pub fn item(&mut self, item: &LogItem) -> Result<(), RtError> {
        match item {
            LogItem::Tick(r) => {
                let mut buf = std::mem::take(&mut self.buf);
                tick_json(r, &mut buf);
                let t_ns = (r.sample.t_s.max(0.0) * 1e9) as u64;
                self.write(self.tick_ch, t_ns, buf.as_bytes())?;
                self.buf = buf;
                if r.sample.t_s - self.last_flush_t >= FLUSH_EVERY_S {
                    self.last_flush_t = r.sample.t_s;
                    self.flush()?;
                }
            }
            LogItem::Fault(f) => {
                let j = fault_json(f);
                self.write(self.fault_ch, (f.t_s.max(0.0) * 1e9) as u64, j.as_bytes())?;
                self.flush()?;
            }
            LogItem::End(e) => {
                let j = format!(
                    "{{\"ticks\":{},\"expected_ticks\":{},\"overruns\":{},\"skipped_ticks\":{},\"dropped_records\":{},\"fault\":{}}}",
                    e.ticks, e.expected_ticks, e.overruns, e.skipped_ticks, e.dropped_records, e.fault
                );
                self.write(self.end_ch, (self.last_flush_t * 1e9) as u64, j.as_bytes())?;
            }
        }
        Ok(())
    }

    /// Writes the summary section and closes the file.
    pub fn finish(mut self) -> Result<(), RtError> {
        self.writer.finish().map_err(|e| RtError::Io(e.to_string()))?;
        let mut inner = self.writer.into_inner();
        inner.flush().map_err(|e| RtError::Io(e.to_string()))
    }
}

/// The logger thread: drains `rx` into `log` (if any) until the loop drops
/// its producer, showing the status line if asked.
pub fn spawn_logger(
    mut log: Option<McapLog>,
    mut rx: rtrb::Consumer<LogItem>,
    status: bool,
) -> std::thread::JoinHandle<Result<LogStats, RtError>> {
    std::thread::Builder::new()
        .name("pneumri-log".into())
        .spawn(move || {
            let mut stats = LogStats::default();
            let mut line = StatusLine { last_ns: 0 };
            let mut last_tick: Option<TickRecord> = None;
            let mut error: Option<RtError> = None;
            loop {
                let mut got = false;
                while let Ok(item) = rx.pop() {
                    got = true;
                    match &item {
                        LogItem::Tick(r) => {
                            stats.ticks_written += 1;
                            last_tick = Some(*r);
                            if status {
                                line.show(r);
                            }
                        }
                        LogItem::Fault(_) => stats.faults_written += 1,
                        LogItem::End(_) => {}
                    }
                    if let (Some(l), None) = (log.as_mut(), &error) {
                        if let Err(e) = l.item(&item) {
                            error = Some(e);
                        }
                    }
                }
                if !got {
                    if rx.is_abandoned() && rx.is_empty() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            if status {
                if let Some(r) = last_tick {
                    line.last_ns = 0;
                    line.show(&r);
                }
                eprintln!();
            }
            if let Some(e) = error {
                return Err(e);
            }
            if let Some(l) = log {
                l.finish()?;
            }
            Ok(stats)
        })
        .expect("spawn logger thread")
}
