//! One controller at a time on a virtual rig.
//!
//! The rig belongs to the peer (UDP address) that RESETs it (a loop's
//! `activate`) or first READs/WRITEs it. Other peers' READ, WRITE and RESET are
//! refused (READ and RESET answered with `kind::BUSY`, WRITE dropped) and
//! their PING is answered with `BUSY`, so a second loop learns at `configure`
//! that the rig is taken. PING, INJECT and SHUTDOWN from anyone else are served
//! (tools and the process that started the rig). The owner releases the rig
//! with `kind::RELEASE` (the backend sends it when dropped) or by going silent
//! for `silence_s`: ten of the rig's comm timeouts, at least 0.5 s. A live loop
//! talks every period and its own supervisor faults after one comm timeout of
//! silence, so an owner that silent has ended or died; the 0.5 s floor covers a
//! machine that stalls the loop for 100 ms.

use std::net::SocketAddr;

use crate::protocol::kind;
use crate::RtError;

/// Part of the message of a refused connection (`classify` turns it into an input error).
pub const BUSY_MESSAGE: &str = "is serving another controller";

/// Who owns the rig.
#[derive(Debug, Clone)]
pub struct Owner {
    peer: Option<SocketAddr>,
    last_heard_ns: i64,
    silence_ns: i64,
}

/// What to do with a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    Serve,
    /// answer with `kind::BUSY` (READ, RESET, PING of another peer)
    Busy,
    /// drop without an answer (WRITE of another peer)
    Drop,
}

impl Owner {
    /// An owner released after `silence_s` without a request from it.
    pub fn new(comm_timeout_s: f64) -> Owner {
        let silence_s = (10.0 * comm_timeout_s).max(0.5);
        Owner { peer: None, last_heard_ns: 0, silence_ns: (silence_s * 1e9) as i64 }
    }

    /// The current owner, if any (released by silence at `now_ns`).
    pub fn owner(&mut self, now_ns: i64) -> Option<SocketAddr> {
        if self.peer.is_some() && now_ns - self.last_heard_ns > self.silence_ns {
            self.peer = None;
        }
        self.peer
    }

    /// Decides on a request of `kind_` from `peer` at `now_ns`.
    pub fn admit(&mut self, peer: SocketAddr, kind_: u16, now_ns: i64) -> Admit {
        let owner = self.owner(now_ns);
        let mine = owner == Some(peer);
        if mine {
            self.last_heard_ns = now_ns;
            if kind_ == kind::RELEASE || kind_ == kind::SHUTDOWN {
                self.peer = None;
            }
            return Admit::Serve;
        }
        match kind_ {
            kind::READ | kind::WRITE | kind::RESET if owner.is_none() => {
                self.peer = Some(peer);
                self.last_heard_ns = now_ns;
                Admit::Serve
            }
            kind::READ | kind::RESET => Admit::Busy,
            kind::WRITE => Admit::Drop,
            kind::PING if owner.is_some() => Admit::Busy,
            // a stranger's RELEASE does not release someone else's rig
            kind::RELEASE => Admit::Drop,
            _ => Admit::Serve,
        }
    }
}

/// A backend error from `configure`/`activate`: a rig taken by another
/// controller is a setup the user must change (an input error, exit code 2),
/// anything else a hardware error.
pub fn classify(message: String) -> RtError {
    if message.contains(BUSY_MESSAGE) {
        RtError::Input(message)
    } else {
        RtError::Hardware(message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_resetting_peer_owns_until_release_or_silence() {
        let a: SocketAddr = "127.0.0.1:1000".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:2000".parse().unwrap();
        let mut o = Owner::new(0.02); // released after 0.5 s of silence
        assert_eq!(o.admit(a, kind::PING, 0), Admit::Serve);
        assert_eq!(o.admit(a, kind::RESET, 1), Admit::Serve);
        assert_eq!(o.admit(b, kind::PING, 2), Admit::Busy);
        assert_eq!(o.admit(b, kind::RESET, 3), Admit::Busy);
        assert_eq!(o.admit(b, kind::READ, 4), Admit::Busy);
        assert_eq!(o.admit(b, kind::WRITE, 5), Admit::Drop);
        assert_eq!(o.admit(b, kind::RELEASE, 6), Admit::Drop);
        assert_eq!(o.admit(b, kind::INJECT, 7), Admit::Serve);
        // the owner keeps it while it talks
        assert_eq!(o.admit(a, kind::READ, 400_000_000), Admit::Serve);
        assert_eq!(o.admit(b, kind::READ, 800_000_000), Admit::Busy);
        // silent for more than 0.5 s: released, the next RESET takes it
        assert_eq!(o.admit(b, kind::RESET, 950_000_000), Admit::Serve);
        assert_eq!(o.admit(a, kind::READ, 960_000_000), Admit::Busy);
        // released explicitly
        assert_eq!(o.admit(b, kind::RELEASE, 970_000_000), Admit::Serve);
        assert_eq!(o.admit(a, kind::RESET, 980_000_000), Admit::Serve);
    }
}
