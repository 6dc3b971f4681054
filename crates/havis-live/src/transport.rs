//! iceoryx2 plumbing shared by the three processes: node, streams, waits.
//!
//! # Design
//! Every process creates one node and, before opening anything, removes the stale resources
//! of dead nodes (a process killed with SIGKILL leaves its node behind; iceoryx2 also cleans
//! dead nodes when a node is created, this makes it explicit and reports the count). A stream
//! ([`Stream`]) is a publish-subscribe service `<prefix>/<leaf>` plus an event service
//! `<prefix>/<leaf>/ready`, opened with the same settings by every party ([`open_sensor`],
//! [`open_command`]); `open_or_create` lets the processes start in any order. Publishers use
//! iceoryx2's default overflow strategy: a slow subscriber loses its oldest samples (and counts
//! the gap), it never blocks the loop.
//!
//! Waiting is event-driven: the publishing end ([`Outlet`]) notifies the event service after
//! every sample, and the loop's receiving ends ([`Waiter`]) block on a listener of it when the
//! sample is not there yet, instead of spinning and yielding (which, with `--rt`, took both
//! cores at 10 kHz and starved the monitor). Choices, each for a reason:
//! - the block is `ppoll(2)` on the listener's file descriptor (then `try_wait` consumes the
//!   notification), not `Listener::timed_wait`: that one sets `SO_RCVTIMEO`, which Linux
//!   counts in jiffies (4 ms at this kernel's HZ = 250), far too coarse for a 100 us deadline;
//!   nor a `WaitSet`, which allocates on every wait. `ppoll`'s timeout is a high-resolution
//!   timer, and the roles ask for a timer slack of 1 ns ([`precise_timers`]);
//! - no lost wake-up: a notification sent between the condition check and the block stays in
//!   the socket and `ppoll` returns at once (a stale one only costs one more check);
//! - a signal during the block ends it (`EINTR`; `ppoll` is never restarted, whatever
//!   `SA_RESTART` says), and one landing between the stop-flag check and the block is seen
//!   after at most [`Waiter::SLICE`] (10 ms): every wait still ends promptly on SIGINT/TERM/HUP;
//! - an optional spin budget (`havis live --spin-us`, [`default_spin_us`]: 0, or 50 us with
//!   `--rt`) busy-polls around the instant the peer's sample is expected before blocking.
//!   Measured on this 2-core VM shared with four other builds (30 s runs, load average 7-11;
//!   `CHANGELOG.md`, "Live loop", has the full table): without `--rt` a spin takes
//!   CPU from the peer and the other builds; at 2 kHz, spin 0 / 20 / 50 us gave p99 205 /
//!   312 / 310 us and 740 / 2 065 / 1 658 misses in one series, 117 / 169 / 395 us and
//!   1 274 / 585 / 2 413 in another: a higher p99 with any spin, no steady gain in misses, so
//!   the default is to block at once. With `--rt` a blocked task is woken about 50 us late in
//!   this VM: at 10 kHz,
//!   spin 0 gave p50 / p99 94 / 177 us and 17 463 misses of 300 000, spin 50 4.7 / 75 us and
//!   8 828, with less CPU (plant 58 % instead of 80 %: a blocked wake-up costs more than the
//!   spin) and the monitor still logging every sample; spin 100 (10 s) cut the misses further
//!   but held the plant's core 94 % of the time and the monitor lost 42 % of its samples.
//!   Hence 50 us with `--rt`. Against main's spinning waits, `--rt` at 10 kHz now misses
//!   more deadlines (2.4 % against 0.36 %) but no longer starves the monitor or runs into
//!   the real-time throttling (max 4.3 ms against 51 ms).
//!
//! Signals are not iceoryx2's business here (its handler is disabled): the process that runs a
//! role owns SIGINT/SIGTERM/SIGHUP and hands every role a stop flag ([`Stop`]), which every
//! wait polls. [`refuse_second`] keeps a second plant or controller off a service in use.

use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSub;

use crate::{CommandSample, SensorSample};

/// The iceoryx2 service flavour used throughout (inter-process, single-threaded ports).
pub type Svc = ipc::Service;
/// Sensor subscriber.
pub type SensorSub = Subscriber<Svc, SensorSample, ()>;
/// Command subscriber.
pub type CommandSub = Subscriber<Svc, CommandSample, ()>;
/// An event service (the "sample published" wake-ups of a stream).
pub type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;
/// Notifier of an event service.
pub type Notifier = iceoryx2::port::notifier::Notifier<Svc>;
/// Listener of an event service.
pub type Listener = iceoryx2::port::listener::Listener<Svc>;
/// The sensor stream.
pub type SensorStream = Stream<SensorSample>;
/// The command stream.
pub type CommandStream = Stream<CommandSample>;
/// Sensor publishing end.
pub type SensorOutlet = Outlet<SensorSample>;
/// Command publishing end.
pub type CommandOutlet = Outlet<CommandSample>;

/// Default service prefix of a role started on its own (`havis live plant` ...); `havis live`
/// gives its three processes `havis/live/<its pid>`, so concurrent runs never meet.
pub const DEFAULT_PREFIX: &str = "havis/live";

/// The stop flag every role polls (set by the signal handler of the process).
pub type Stop = &'static std::sync::atomic::AtomicBool;

/// Whether `stop` is set.
pub fn stopped(stop: Stop) -> bool {
    stop.load(std::sync::atomic::Ordering::Relaxed)
}
/// Largest subscriber buffer (the monitor's): a whole lockstep digest run fits.
pub const MAX_BUFFER: usize = 8192;
/// Subscriber buffer of the loop's own ends (controller, plant).
pub const LOOP_BUFFER: usize = 64;
/// Subscribers per service: the loop end, the monitor, a Python reader, one spare.
pub const MAX_SUBSCRIBERS: usize = 4;
/// Default spin budget of a wait, us, of an ordinary process (`havis live --spin-us`; the
/// measurements behind it are in this module's `# Design`): block at once.
pub const DEFAULT_SPIN_US: u64 = 0;
/// Default spin budget of a wait, us, with `--rt` (real-time, pinned): 50 us.
pub const RT_SPIN_US: u64 = 50;

/// The default spin budget, us: [`RT_SPIN_US`] for a real-time run, else [`DEFAULT_SPIN_US`].
pub fn default_spin_us(rt: bool) -> u64 {
    if rt {
        RT_SPIN_US
    } else {
        DEFAULT_SPIN_US
    }
}
/// Largest spin budget accepted, us (a whole period at 1 kHz).
pub const MAX_SPIN_US: u64 = 1000;
/// How long a publishing process stays after its last sample: the samples a subscriber has
/// not taken yet go away with the publisher. 200 ms covers a monitor draining a whole
/// 6000-step lockstep run (about 20 ms here) ten times over.
pub const LINGER: Duration = Duration::from_millis(200);

/// The live roles' error ([`crate::error::LiveError`]) under its earlier name.
pub use crate::error::LiveError as IpcError;

fn err<E: core::fmt::Debug>(what: &str) -> impl FnOnce(E) -> IpcError + '_ {
    move |e| IpcError::ipc(what, e)
}

/// A node named `name`, after removing the resources of dead nodes; returns the number of
/// dead nodes cleaned up.
pub fn node(name: &str) -> Result<(Node<Svc>, usize), IpcError> {
    set_log_level(LogLevel::Error);
    let cleaned = cleanup_dead_nodes();
    let n = NodeName::new(name).map_err(err("node name"))?;
    let node = NodeBuilder::new()
        .name(&n)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("create node"))?;
    Ok((node, cleaned))
}

/// Remove the stale resources of every dead node (bounded: 100 ms per node); returns how many
/// were removed.
pub fn cleanup_dead_nodes() -> usize {
    let mut cleaned = 0usize;
    let _ = Node::<Svc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            if view.blocking_remove_stale_resources(Duration::from_millis(100)).is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    });
    cleaned
}

fn service_name(prefix: &str, leaf: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(&format!("{prefix}/{leaf}")).map_err(err("service name"))
}

/// Open (or create) the publish-subscribe service `<prefix>/<leaf>` of payload `T`, with the
/// settings every havis service shares (buffers, no history, safe overflow).
fn open_service<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    prefix: &str,
    leaf: &str,
) -> Result<PubSub<Svc, T, ()>, IpcError> {
    node.service_builder(&service_name(prefix, leaf)?)
        .publish_subscribe::<T>()
        .max_publishers(2)
        .max_subscribers(MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(MAX_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::ipc(format!("open {leaf} service"), e))
}

/// One stream of the loop: the publish-subscribe service `<prefix>/<leaf>` and its event
/// service `<prefix>/<leaf>/ready`, notified after every sample.
pub struct Stream<T: core::fmt::Debug + ZeroCopySend + 'static> {
    /// The samples.
    pub data: PubSub<Svc, T, ()>,
    /// The "a sample was published" notifications.
    pub ready: EventService,
    leaf: &'static str,
}

fn open_stream<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    prefix: &str,
    leaf: &'static str,
) -> Result<Stream<T>, IpcError> {
    let data = open_service(node, prefix, leaf)?;
    let ready = node
        .service_builder(&service_name(prefix, &format!("{leaf}/ready"))?)
        .event()
        .max_notifiers(2)
        .max_listeners(MAX_SUBSCRIBERS)
        .open_or_create()
        .map_err(|e| IpcError::ipc(format!("open {leaf}/ready event service"), e))?;
    Ok(Stream { data, ready, leaf })
}

/// Open (or create) `<prefix>/sensor` and `<prefix>/sensor/ready`.
pub fn open_sensor(node: &Node<Svc>, prefix: &str) -> Result<SensorStream, IpcError> {
    open_stream(node, prefix, "sensor")
}

/// Open (or create) `<prefix>/command` and `<prefix>/command/ready`.
pub fn open_command(node: &Node<Svc>, prefix: &str) -> Result<CommandStream, IpcError> {
    open_stream(node, prefix, "command")
}

impl<T: core::fmt::Debug + ZeroCopySend + 'static> Stream<T> {
    /// The publishing end: a publisher and a notifier.
    pub fn outlet(&self) -> Result<Outlet<T>, IpcError> {
        let leaf = self.leaf;
        let publ = self.data.publisher_builder().create().map_err(|e| IpcError::ipc(format!("{leaf} publisher"), e))?;
        let ready = self.ready.notifier_builder().create().map_err(|e| IpcError::ipc(format!("{leaf} notifier"), e))?;
        Ok(Outlet { publ, ready, errors: 0 })
    }

    /// The receiving end of a loop role: a subscriber of `buffer` samples and its [`Waiter`].
    /// The listener comes first, so that a peer that sees the subscriber also wakes it.
    pub fn inlet(
        &self,
        buffer: usize,
        spin: Duration,
        stop: Stop,
    ) -> Result<(Subscriber<Svc, T, ()>, Waiter), IpcError> {
        let leaf = self.leaf;
        let listener =
            self.ready.listener_builder().create().map_err(|e| IpcError::ipc(format!("{leaf} listener"), e))?;
        let sub = self
            .data
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| IpcError::ipc(format!("{leaf} subscriber"), e))?;
        Ok((sub, Waiter::new(listener, spin, stop)))
    }
}

/// The publishing end of a stream: every sample sent is followed by a notification.
pub struct Outlet<T: core::fmt::Debug + ZeroCopySend + 'static> {
    publ: Publisher<Svc, T, ()>,
    ready: Notifier,
    /// Samples that could not be sent, or whose notification failed.
    pub errors: u64,
}

impl<T: core::fmt::Debug + ZeroCopySend + 'static> Outlet<T> {
    /// Publish `value`, then wake the listeners (no allocation; failures are counted).
    pub fn send(&mut self, value: T) {
        let sent = match self.publ.loan_uninit() {
            Ok(l) => l.write_payload(value).send().is_ok(),
            Err(_) => false,
        };
        let woke = self.ready.notify().is_ok();
        if !(sent && woke) {
            self.errors = self.errors.saturating_add(1);
        }
    }
}

/// Refuse to become the second publisher of a service: `count` is its publishers now (dead
/// nodes already removed by [`node`]), `what` names the role (`"plant"`).
pub fn refuse_second(count: usize, what: &str, prefix: &str, leaf: &str) -> Result<(), IpcError> {
    if count > 0 {
        return Err(IpcError::ServiceInUse { role: what.to_owned(), prefix: prefix.to_owned(), leaf: leaf.to_owned() });
    }
    Ok(())
}

/// Poll `done()` every `every` (sleeping in between) until it holds or `deadline`; returns
/// whether it held. For the start-up waits (peers appearing), not the per-sample path.
pub fn poll_until(deadline: Instant, every: Duration, mut done: impl FnMut() -> bool) -> bool {
    loop {
        if done() {
            return true;
        }
        let now = Instant::now();
        if now >= deadline {
            return false;
        }
        std::thread::sleep(every.min(deadline - now));
    }
}

/// Sleep until `t`, spinning its last `spin` (the OS wakes a sleeper some microseconds late;
/// the spun part absorbs that at the price of CPU).
pub fn sleep_until(t: Instant, spin: Duration) {
    let now = Instant::now();
    if t > now + spin {
        std::thread::sleep(t - now - spin);
    }
    while Instant::now() < t {
        core::hint::spin_loop();
    }
}

/// Ask for a timer slack of 1 ns (Linux rounds an ordinary process's sleeps and poll timeouts
/// up by 50 us by default; real-time processes have none). Best effort: a refusal only costs
/// punctuality.
pub fn precise_timers() {
    // SAFETY: prctl(PR_SET_TIMERSLACK, n) takes an integer and touches no memory.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0);
    }
}

/// CPU time (user + system) this process has used so far.
pub fn cpu_time() -> Duration {
    // SAFETY: getrusage writes one rusage into the zeroed value it is given.
    let ru = unsafe {
        let mut ru: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut ru);
        ru
    };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec.max(0) as u64, (t.tv_usec.clamp(0, 999_999) as u32) * 1000);
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// The receiving end's wake-up: a [`Listener`] of the peer's event service, whose notifier
/// fires after every sample it publishes. A wait polls its condition, spins for at most
/// `spin` around the instant the sample is expected, and otherwise blocks in `ppoll(2)` on
/// the listener's file descriptor (woken by the notification, the deadline or a signal).
pub struct Waiter {
    listener: Listener,
    fd: libc::c_int,
    spin: Duration,
    stop: Stop,
    /// Failed `ppoll` calls or listener errors (the wait then sleeps [`Waiter::BACKOFF`]).
    pub errors: u64,
    /// Times the wait blocked in the OS.
    pub blocks: u64,
}

impl Waiter {
    /// Longest single block: a signal that lands between the stop check and `ppoll` is seen
    /// after at most this long.
    pub const SLICE: Duration = Duration::from_millis(10);
    /// Pause after a failed block, so that a broken listener degrades to polling, not spinning.
    pub const BACKOFF: Duration = Duration::from_micros(100);

    /// A waiter on `listener`, spinning at most `spin` per wait, cut short by `stop`.
    pub fn new(listener: Listener, spin: Duration, stop: Stop) -> Self {
        // SAFETY: the descriptor is only read while `listener`, which owns it, is alive (both
        // are fields of this value).
        let fd = unsafe { listener.file_descriptor().native_handle() };
        Self { listener, fd, spin, stop, errors: 0, blocks: 0 }
    }

    /// The spin budget of a wait.
    pub fn spin(&self) -> Duration {
        self.spin
    }

    /// Wait until `done()` holds, `deadline` passes or the stop flag is set; returns whether
    /// `done()` held (it is polled at least once, and after every wake-up). From `spin_from`
    /// on, for at most the spin budget, `done()` is polled in a busy loop; outside that window
    /// the wait blocks.
    pub fn until(&mut self, spin_from: Instant, deadline: Instant, mut done: impl FnMut() -> bool) -> bool {
        let spin_end = spin_from + self.spin;
        loop {
            if done() {
                return true;
            }
            if stopped(self.stop) {
                return false;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            if now >= spin_from && now < spin_end {
                core::hint::spin_loop();
                continue;
            }
            // Before the spin window, block until it opens (without one, until the deadline).
            let wake = if now < spin_from && !self.spin.is_zero() { spin_from.min(deadline) } else { deadline };
            self.block((wake - now).min(Self::SLICE));
        }
    }

    /// Block until the listener is notified, `t` passes or a signal arrives; consume the
    /// notification.
    fn block(&mut self, t: Duration) {
        self.blocks = self.blocks.saturating_add(1);
        let mut pfd = libc::pollfd { fd: self.fd, events: libc::POLLIN, revents: 0 };
        // `ppoll` takes nanoseconds (a high-resolution timer); `t` is never zero here.
        let ts = libc::timespec { tv_sec: t.as_secs() as libc::time_t, tv_nsec: t.subsec_nanos() as libc::c_long };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change (null).
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if rc > 0 {
            if pfd.revents & libc::POLLIN != 0 && self.listener.try_wait(|_| {}).is_ok() {
                return;
            }
        } else if rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR) {
            return;
        }
        self.errors = self.errors.saturating_add(1);
        std::thread::sleep(Self::BACKOFF);
    }
}

/// Counts sequence gaps of one stream: a jump forward by `n > 1` adds `n - 1`; a jump back
/// (the publisher restarted) starts a new run without counting.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GapCounter {
    last: Option<u64>,
    /// Samples missing in the sequence so far.
    pub gaps: u64,
    /// Restarts (sequence went back).
    pub restarts: u32,
}

impl GapCounter {
    /// Fold in the next received sequence number.
    pub fn see(&mut self, seq: u64) {
        match self.last {
            Some(l) if seq > l.saturating_add(1) => self.gaps = self.gaps.saturating_add(seq - l - 1),
            Some(l) if seq <= l => self.restarts = self.restarts.saturating_add(1),
            _ => {}
        }
        self.last = Some(seq);
    }
    /// Forget the last sequence number (a new session starts).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wait_ends_with_the_sample_the_deadline_or_the_stop_flag() {
        static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
        let (node, _) = node("havis-test-waiter").unwrap();
        let prefix = format!("havis-test/waiter/{}", std::process::id());
        let stream = open_sensor(&node, &prefix).unwrap();
        let (sub, mut w) = stream.inlet(LOOP_BUFFER, Duration::ZERO, &STOP).unwrap();
        let mut out = stream.outlet().unwrap();
        let far = Instant::now() + Duration::from_secs(3600);
        let mut got = None;
        let mut take = || {
            if let Ok(Some(x)) = sub.receive() {
                got = Some(x.seq);
            }
            got.is_some()
        };
        // A past deadline: one check, no block.
        let now = Instant::now();
        assert!(!w.until(now, now, &mut take));
        assert_eq!(w.blocks, 0);
        out.send(SensorSample { seq: 7, ..SensorSample::default() });
        assert!(w.until(Instant::now(), far, &mut take));
        assert_eq!(got, Some(7));
        assert_eq!(out.errors, 0);
        // The stop flag ends a wait that would otherwise block for an hour.
        STOP.store(true, std::sync::atomic::Ordering::Relaxed);
        assert!(!w.until(Instant::now(), far, || false));
        assert_eq!(w.errors, 0);
    }

    #[test]
    fn gaps_are_counted_and_restarts_are_not_gaps() {
        let mut g = GapCounter::default();
        for s in [0, 1, 2, 5, 6, 10, 0, 1, 3] {
            g.see(s);
        }
        assert_eq!(g.gaps, 2 + 3 + 1);
        assert_eq!(g.restarts, 1);
    }
}
