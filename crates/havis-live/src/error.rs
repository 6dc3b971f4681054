//! The errors of the live roles, typed.
//!
//! # Design
//! One enum, [`LiveError`], for everything a plant, controller or monitor run can fail on,
//! so a caller decides by kind, not by matching text: `havis live` and its roles exit 4 for
//! a peer that never appeared ([`LiveError::NoPeer`]), 5 for a service already in use
//! ([`LiveError::ServiceInUse`]) and 1 for the rest. Each variant's `Display` is the message
//! the role prints (the role, what it was doing, the cause once); iceoryx2's errors are kept
//! as their `Debug` text (they have no `Display`). The OS's refusals of real-time scheduling
//! are not errors (the run goes on without them): [`RtRefusal`], reported by `rt::RtReport`.

use std::fmt;

/// What a live role failed on.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// An iceoryx2 call failed: what was being made (`"create node"`, `"sensor subscriber"`,
    /// ...) and the library's error.
    #[error("{what}: {detail}")]
    Ipc {
        /// What the call was for.
        what: String,
        /// iceoryx2's error, as its `Debug` text.
        detail: String,
    },
    /// The peer a role waits for at its start never appeared on the service; nothing ran.
    #[error(
        "{role}: no {peer} on service '{prefix}' within {timeout_s:.1} s ({counts}); nothing run. Start `havis \
         live {peer}` with the same --service, or use `havis live`"
    )]
    NoPeer {
        /// The role that waited (`"plant"`, `"controller"`).
        role: &'static str,
        /// The role it waited for.
        peer: &'static str,
        /// The service prefix.
        prefix: String,
        /// How long it waited, s.
        timeout_s: f64,
        /// The publisher and subscriber counts it saw, in words.
        counts: String,
    },
    /// Another process already publishes on the service this role would publish on.
    #[error(
        "{role}: service '{prefix}/{leaf}' already has a publisher (another {role} is running on --service \
         {prefix}); stop it or give this run its own --service"
    )]
    ServiceInUse {
        /// The role refused (`"plant"`, `"controller"`).
        role: String,
        /// The service prefix.
        prefix: String,
        /// The stream (`"sensor"`, `"command"`).
        leaf: String,
    },
    /// The role's plant, controller or sampling loop could not be built (`what`: `"rig"`,
    /// `"plant"`, `"controller"`, `"loop"`); `detail` names the parameter.
    #[error("{what}: {detail}")]
    Setup {
        /// What was being built.
        what: &'static str,
        /// Why it was refused.
        detail: String,
    },
    /// The monitor's log or output directory: what failed (the log's path, `"mcap write"`,
    /// `"monitor"`) and why.
    #[error("{what}: {detail}")]
    Output {
        /// What was written.
        what: String,
        /// The cause, once.
        detail: String,
    },
}

impl LiveError {
    /// An [`LiveError::Ipc`] from an iceoryx2 error.
    pub fn ipc(what: impl Into<String>, e: impl fmt::Debug) -> Self {
        Self::Ipc { what: what.into(), detail: format!("{e:?}") }
    }

    /// A [`LiveError::Setup`].
    pub fn setup(what: &'static str, e: impl fmt::Display) -> Self {
        Self::Setup { what, detail: e.to_string() }
    }

    /// A [`LiveError::Output`].
    pub fn output(what: impl Into<String>, e: impl fmt::Display) -> Self {
        Self::Output { what: what.into(), detail: e.to_string() }
    }

    /// The process exit code of a role that failed with this error: 4 for a peer that never
    /// appeared, 5 for a service in use, 1 otherwise (0, 2 and 3 are a good run, a refused
    /// command line and a run that lost its peer).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::NoPeer { .. } => 4,
            Self::ServiceInUse { .. } => 5,
            _ => 1,
        }
    }
}

/// The OS's refusal of one real-time request (`mlockall`, `sched_setscheduler`,
/// `sched_setaffinity`): its error and a hint for the common causes.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RtRefusal {
    /// The call failed with this OS error (its text) and hint (may be empty).
    #[error("{error}{hint}")]
    Os {
        /// The OS's error text (`Operation not permitted (os error 1)`).
        error: String,
        /// What usually causes it, or "".
        hint: &'static str,
    },
    /// The CPU asked for is beyond the affinity set's size.
    #[error("CPU {0} out of range")]
    CpuOutOfRange(usize),
}
