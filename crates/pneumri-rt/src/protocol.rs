//! The virtual rig's wire protocol (docs/rt.md): fixed-size little-endian UDP
//! datagrams on loopback.
//!
//! Request, loop → rig, 32 bytes:
//! `magic u32 = 0x5152_4E50 ("PNRQ") | version u16 = 2 | kind u16 | seq u32 | arg u32 | a f64 | b f64`
//!
//! Reply, rig → loop, 88 bytes:
//! `magic u32 = 0x5052_4E50 ("PNRP") | version u16 = 2 | kind u16 | seq u32 | counter u32 (24-bit raw, wraps) |
//!  t_s f64 | force_v f64 | x_true_m f64 | v_true_m_s f64 | p1_pa f64 | p2_pa f64 | friction_n f64 |
//!  valve1_pa f64 | valve2_pa f64`
//!
//! Version 2 added the valve outlet pressures (the valves' monitor outputs).
//! Datagrams of another version or length are ignored, so a loop and a rig of
//! different versions do not talk (the loop reports the rig as not answering).

pub const REQUEST_MAGIC: u32 = u32::from_le_bytes(*b"PNRQ");
pub const REPLY_MAGIC: u32 = u32::from_le_bytes(*b"PNRP");
pub const VERSION: u16 = 2;
pub const REQUEST_LEN: usize = 32;
pub const REPLY_LEN: usize = 88;

/// Request kinds.
pub mod kind {
    /// sample the plant now and reply with the state
    pub const READ: u16 = 1;
    /// valve voltages a (valve 1), b (valve 2) [V]; no reply
    pub const WRITE: u16 = 2;
    /// inject fault `arg` (see `fault`) with parameter a, at plant time b (NaN: now); acknowledged
    pub const INJECT: u16 = 3;
    /// restart the plant at t = 0 from its initial state, clear faults; acknowledged
    pub const RESET: u16 = 4;
    /// the rig process exits; acknowledged
    pub const SHUTDOWN: u16 = 5;
    /// is anyone there; acknowledged with the current state
    pub const PING: u16 = 6;
    /// (reply only) refused: the rig serves another controller (`rig_owner`)
    pub const BUSY: u16 = 7;
    /// the owner lets the rig go; no reply
    pub const RELEASE: u16 = 8;
}

/// Fault codes for `kind::INJECT`.
pub mod fault {
    /// one reading offset by `a` counts (default 2000 = 25.4 mm)
    pub const ENCODER_GLITCH: u32 = 1;
    /// the counter stops changing
    pub const ENCODER_FROZEN: u32 = 2;
    /// the rig stops replying (it keeps running)
    pub const DROP_REPLIES: u32 = 3;
    /// the valves ignore new commands
    pub const VALVE_STUCK: u32 = 4;
    /// the force input reads NaN
    pub const NONFINITE_FORCE: u32 = 5;
    /// the encoder reads `a` metres more than the truth from now on (a soft-limit test)
    pub const ENCODER_OFFSET: u32 = 6;

    /// (name, code) of every fault, as the CLI spells them.
    pub const NAMES: &[(&str, u32)] = &[
        ("encoder_glitch", ENCODER_GLITCH),
        ("encoder_frozen", ENCODER_FROZEN),
        ("drop_replies", DROP_REPLIES),
        ("valve_stuck", VALVE_STUCK),
        ("nonfinite_force", NONFINITE_FORCE),
        ("encoder_offset", ENCODER_OFFSET),
    ];

    pub fn code(name: &str) -> Option<u32> {
        NAMES.iter().find(|(n, _)| *n == name).map(|(_, c)| *c)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    pub kind: u16,
    pub seq: u32,
    pub arg: u32,
    pub a: f64,
    pub b: f64,
}

impl Request {
    pub fn encode(&self, buf: &mut [u8; REQUEST_LEN]) {
        buf[0..4].copy_from_slice(&REQUEST_MAGIC.to_le_bytes());
        buf[4..6].copy_from_slice(&VERSION.to_le_bytes());
        buf[6..8].copy_from_slice(&self.kind.to_le_bytes());
        buf[8..12].copy_from_slice(&self.seq.to_le_bytes());
        buf[12..16].copy_from_slice(&self.arg.to_le_bytes());
        buf[16..24].copy_from_slice(&self.a.to_le_bytes());
        buf[24..32].copy_from_slice(&self.b.to_le_bytes());
    }

    pub fn decode(buf: &[u8]) -> Option<Request> {
        if buf.len() != REQUEST_LEN || u32_at(buf, 0) != REQUEST_MAGIC || u16_at(buf, 4) != VERSION {
            return None;
        }
        Some(Request { kind: u16_at(buf, 6), seq: u32_at(buf, 8), arg: u32_at(buf, 12), a: f64_at(buf, 16), b: f64_at(buf, 24) })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reply {
    pub kind: u16,
    pub seq: u32,
    /// raw 24-bit counter
    pub counter: u32,
    pub t_s: f64,
    pub force_v: f64,
    pub x_true_m: f64,
    pub v_true_m_s: f64,
    pub p1_pa: f64,
    pub p2_pa: f64,
    pub friction_n: f64,
    /// valve 1 outlet pressure (its actual-pressure monitor), gauge [Pa]
    pub valve1_pa: f64,
    /// valve 2 outlet pressure, gauge [Pa]
    pub valve2_pa: f64,
}

impl Reply {
    pub fn encode(&self, buf: &mut [u8; REPLY_LEN]) {
        buf[0..4].copy_from_slice(&REPLY_MAGIC.to_le_bytes());
        buf[4..6].copy_from_slice(&VERSION.to_le_bytes());
        buf[6..8].copy_from_slice(&self.kind.to_le_bytes());
        buf[8..12].copy_from_slice(&self.seq.to_le_bytes());
        buf[12..16].copy_from_slice(&self.counter.to_le_bytes());
        for (i, v) in [self.t_s, self.force_v, self.x_true_m, self.v_true_m_s, self.p1_pa, self.p2_pa, self.friction_n, self.valve1_pa, self.valve2_pa].iter().enumerate() {
            buf[16 + 8 * i..24 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
    }

    pub fn decode(buf: &[u8]) -> Option<Reply> {
        if buf.len() != REPLY_LEN || u32_at(buf, 0) != REPLY_MAGIC || u16_at(buf, 4) != VERSION {
            return None;
        }
        let f = |i: usize| f64_at(buf, 16 + 8 * i);
        Some(Reply {
            kind: u16_at(buf, 6),
            seq: u32_at(buf, 8),
            counter: u32_at(buf, 12),
            t_s: f(0),
            force_v: f(1),
            x_true_m: f(2),
            v_true_m_s: f(3),
            p1_pa: f(4),
            p2_pa: f(5),
            friction_n: f(6),
            valve1_pa: f(7),
            valve2_pa: f(8),
        })
    }
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}
fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes(b[i..i + 4].try_into().unwrap())
}
fn f64_at(b: &[u8], i: usize) -> f64 {
    f64::from_le_bytes(b[i..i + 8].try_into().unwrap())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_layout() {
        let r = Request { kind: kind::WRITE, seq: 7, arg: 0, a: 4.5, b: -1.25 };
        let mut buf = [0u8; REQUEST_LEN];
        r.encode(&mut buf);
        assert_eq!(&buf[0..4], b"PNRQ");
        assert_eq!(buf[6], 2);
        assert_eq!(f64::from_le_bytes(buf[16..24].try_into().unwrap()), 4.5);
        assert_eq!(Request::decode(&buf), Some(r));
        assert_eq!(Request::decode(&buf[..31]), None);
        let p = Reply { kind: kind::READ, seq: 9, counter: 0xff_fffe, t_s: 1.0, force_v: 0.5, x_true_m: 0.01, valve1_pa: 2.5e5, valve2_pa: 3.0e5, ..Reply::default() };
        let mut out = [0u8; REPLY_LEN];
        p.encode(&mut out);
        assert_eq!(&out[0..4], b"PNRP");
        // version 2: the valve outlet pressures are the last two f64
        assert_eq!(u16_at(&out, 4), 2);
        assert_eq!(f64_at(&out, 72), 2.5e5);
        assert_eq!(f64_at(&out, 80), 3.0e5);
        // a version-1 reply (72 bytes) is not understood
        assert_eq!(Reply::decode(&out[..72]), None);
        assert_eq!(Reply::decode(&out), Some(p));
    }
}
