//! Nodes: a member's behaviour as a plain struct that steps on (context, inputs) → outputs.
//!
//! A node declares its typed ports ([`Ports`]: which payloads of `cb-shm-types` it reads and
//! writes) and steps on a [`Bus`] that hands it its inputs and takes its outputs. It knows
//! nothing of how the bus moves samples: the same node runs
//!
//! * as a member process of a group in realtime or lockstep ([`crate::runner::run_member`],
//!   over iceoryx2 shared memory),
//! * beside the other members of a launch file in one process ([`crate::inprocess`], over
//!   in-memory queues, in a fixed order), and
//! * fed from a log ([`crate::inprocess::ReplayBus`]), to check that its outputs are a pure
//!   function of its inputs and state.
//!
//! Every piece of behaviour lives in the node (handshakes, resets and their seeds, timeouts,
//! safety holds): the runners only schedule, wait, beat and report. `docs/ARCHITECTURE.md`
//! lists the nodes and their ports.

use crate::ipc::{GroupContext, IpcError, Publisher, Subscriber};
use crate::launch::Mode;
use cb_shm_types::{member_state, Payload};
use std::any::{Any, TypeId};
use std::collections::VecDeque;

/// Errors of a [`Bus`].
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The node used a port it did not declare in [`Node::ports`].
    #[error("{direction} port `{type_name}` is not declared by this node")]
    Undeclared {
        /// `input` or `output`.
        direction: &'static str,
        /// The payload's versioned type name.
        type_name: &'static str,
    },
    /// The shared-memory transport failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Errors of a node's step.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Its bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The node's own logic failed (a KDR fit, a file it writes, …).
    #[error("{0}")]
    Node(String),
}

impl NodeError {
    /// A node failure from any displayable error, with its chain of causes.
    pub fn other(e: impl std::fmt::Display) -> Self {
        Self::Node(e.to_string())
    }
}

/// Whether a port carries samples into or out of the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// The node reads it.
    Input,
    /// The node writes it.
    Output,
}

/// The transport-side handle of an input (erased over the payload type).
pub(crate) trait ErasedInput {
    /// Takes the oldest queued sample into `slot` (an `Option<T>`).
    fn receive(&mut self, slot: &mut dyn Any) -> Result<(), BusError>;
    /// Whether a sample is queued.
    fn pending(&self) -> bool;
    /// Publishers connected to the topic.
    fn publishers(&self) -> usize;
    /// Samples lost (gaps in `seq`).
    fn missed(&self) -> u64;
}

/// The transport-side handle of an output (erased over the payload type).
pub(crate) trait ErasedOutput {
    /// Publishes `value` (a `T`) for `tick`; returns the stamp written, ns.
    fn publish(&mut self, value: &mut dyn Any, tick: u64) -> Result<u64, BusError>;
    /// Hands late subscribers the topic's history.
    fn refresh(&mut self) -> Result<(), BusError>;
}

type OpenInput = fn(&GroupContext, usize) -> Result<Box<dyn ErasedInput>, IpcError>;
type OpenOutput = fn(&GroupContext) -> Result<Box<dyn ErasedOutput>, IpcError>;

/// One declared port: a payload type and its direction.
#[derive(Clone, Copy)]
pub struct PortDecl {
    /// The payload's type.
    pub type_id: TypeId,
    /// Topic suffix (`cb/<group>/<topic>`).
    pub topic: &'static str,
    /// Versioned type name.
    pub type_name: &'static str,
    /// Input or output.
    pub direction: Direction,
    /// Queue length of an input, samples.
    pub depth: usize,
    pub(crate) open_input: OpenInput,
    pub(crate) open_output: OpenOutput,
    pub(crate) new_queue: fn(usize) -> Box<dyn Queue>,
    pub(crate) stamp: StampFn,
}

/// Sets a sample's header (erased): value, tick, seq, stamp ns.
pub(crate) type StampFn = fn(&mut dyn Any, u64, u64, u64);

impl std::fmt::Debug for PortDecl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:?} {} ({})",
            self.direction, self.topic, self.type_name
        )
    }
}

fn open_input<T: Payload>(
    ctx: &GroupContext,
    depth: usize,
) -> Result<Box<dyn ErasedInput>, IpcError> {
    Ok(Box::new(ctx.subscriber::<T>(depth)?))
}

fn open_output<T: Payload>(ctx: &GroupContext) -> Result<Box<dyn ErasedOutput>, IpcError> {
    Ok(Box::new(ctx.publisher::<T>()?))
}

fn new_queue<T: Payload + Send>(depth: usize) -> Box<dyn Queue> {
    Box::new(TypedQueue::<T> {
        q: VecDeque::with_capacity(depth.min(1024)),
        depth: depth.max(1),
        missed: 0,
    })
}

/// The ports a node declares: built once, before its first step.
#[derive(Debug, Clone, Default)]
pub struct Ports(Vec<PortDecl>);

impl Ports {
    /// No ports yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reads `T`, queueing up to `depth` samples.
    pub fn input<T: Payload + Send>(mut self, depth: usize) -> Self {
        self.0.push(PortDecl {
            type_id: TypeId::of::<T>(),
            topic: T::TOPIC,
            type_name: T::TYPE_NAME,
            direction: Direction::Input,
            depth,
            open_input: open_input::<T>,
            open_output: open_output::<T>,
            new_queue: new_queue::<T>,
            stamp: stamp_header::<T>,
        });
        self
    }

    /// Writes `T`.
    pub fn output<T: Payload + Send>(mut self) -> Self {
        self.0.push(PortDecl {
            type_id: TypeId::of::<T>(),
            topic: T::TOPIC,
            type_name: T::TYPE_NAME,
            direction: Direction::Output,
            depth: 0,
            open_input: open_input::<T>,
            open_output: open_output::<T>,
            new_queue: new_queue::<T>,
            stamp: stamp_header::<T>,
        });
        self
    }

    /// The declarations, in order.
    pub fn decls(&self) -> &[PortDecl] {
        &self.0
    }
}

/// Where a node's samples come from and go to. Object-safe; the typed calls are on
/// `dyn Bus` ([`receive`](trait.Bus.html#method.receive), [`publish`](trait.Bus.html#method.publish), …).
/// Implementations never allocate on a hard loop's path.
pub trait Bus {
    /// Takes the oldest queued sample of the input `topic` into `slot` (an `Option<T>`).
    fn receive_erased(&mut self, topic: TypeId, slot: &mut dyn Any) -> Result<(), BusError>;
    /// Publishes `value` (a `T`) on the output `topic` for `tick`; returns its stamp, ns.
    fn publish_erased(
        &mut self,
        topic: TypeId,
        value: &mut dyn Any,
        tick: u64,
    ) -> Result<u64, BusError>;
    /// Publishers of the input `topic` (0 for an undeclared one).
    fn publishers_erased(&self, topic: TypeId) -> usize;
    /// Samples of the input `topic` lost so far (0 for an undeclared one).
    fn missed_erased(&self, topic: TypeId) -> u64;
    /// Whether any input has a queued sample.
    fn any_pending(&self) -> bool;
    /// Hands subscribers that came late the history of every output (a no-op where nobody
    /// can come late).
    fn refresh(&mut self) -> Result<(), BusError> {
        Ok(())
    }
}

impl dyn Bus + '_ {
    /// The oldest queued sample of `T`, or `None`.
    #[inline]
    pub fn receive<T: Payload>(&mut self) -> Result<Option<T>, BusError> {
        let mut slot: Option<T> = None;
        self.receive_erased(TypeId::of::<T>(), &mut slot)
            .map_err(|e| name_port::<T>(e, "input"))?;
        Ok(slot)
    }

    /// Drains `T`'s queue; the newest sample, if any came.
    #[inline]
    pub fn latest<T: Payload>(&mut self) -> Result<Option<T>, BusError> {
        let mut newest = None;
        while let Some(v) = self.receive::<T>()? {
            newest = Some(v);
        }
        Ok(newest)
    }

    /// Publishes `value` for `tick` (the bus sets the header's tick, seq and stamp); returns
    /// the stamp, ns.
    #[inline]
    pub fn publish<T: Payload>(&mut self, value: T, tick: u64) -> Result<u64, BusError> {
        let mut v = value;
        self.publish_erased(TypeId::of::<T>(), &mut v, tick)
            .map_err(|e| name_port::<T>(e, "output"))
    }

    /// Publishers of `T` connected now.
    pub fn publishers<T: Payload>(&self) -> usize {
        self.publishers_erased(TypeId::of::<T>())
    }

    /// Samples of `T` lost so far.
    pub fn missed<T: Payload>(&self) -> u64 {
        self.missed_erased(TypeId::of::<T>())
    }
}

fn name_port<T: Payload>(e: BusError, direction: &'static str) -> BusError {
    match e {
        BusError::Undeclared { .. } => BusError::Undeclared {
            direction,
            type_name: T::TYPE_NAME,
        },
        e => e,
    }
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activity {
    /// Nothing to do: no input it could act on.
    Idle,
    /// It acted (took input, published).
    Active,
    /// It has finished its run (a clock master at its duration, a node at the end of its work).
    Done,
}

/// What a runner tells a node at each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepContext {
    /// The group's timing mode.
    pub mode: Mode,
    /// Wall time since the node's last active step, ns (0 in one process, where time is
    /// the group's alone).
    pub idle_ns: u64,
    /// Realtime: periods skipped since the last step (an overrun), else 0.
    pub skipped: u64,
}

/// Realtime: before each step, wait briefly for a fresh sample of the input the node follows,
/// and keep the period in phase with that sample's publisher.
#[derive(Debug, Clone, Copy)]
pub struct Follow {
    /// Wake this long before the followed publisher's next expected sample, ns.
    pub lead_ns: u64,
    /// Longest wait for it, ns; past it the node steps without.
    pub wait_ns: u64,
    /// Largest phase correction per period, ns.
    pub phase_step_ns: u64,
    /// Name of the histogram of (arrival − publication), in the latency report.
    pub histogram: &'static str,
}

/// Realtime: after each step, wait briefly for the answer to what the node just published.
#[derive(Debug, Clone, Copy)]
pub struct Answer {
    /// Longest wait, ns.
    pub wait_ns: u64,
    /// Names of the histograms of (arrival − the node's publication) and (arrival − the
    /// answer's publication), in the latency report; an empty name is not reported.
    pub histograms: [&'static str; 2],
}

/// How a node is scheduled.
#[derive(Debug, Clone, Copy)]
pub enum Timing {
    /// Steps when input comes: in realtime the runner naps between polls (soft members); in
    /// lockstep it spins, yields and naps ([`crate::lockstep`]).
    Event,
    /// Its step waits on its own device, bounded (the hardware bridge on the robot link, the
    /// robot emulator on its socket): the runner steps it back to back, in either mode.
    SelfPaced,
    /// A hard loop: an absolute-deadline period.
    Periodic {
        /// Period, ns.
        period_ns: u64,
        /// Follow a publisher's phase (a controller follows its robot source's state).
        follow: Option<Follow>,
        /// Wait for the answer to each step (a robot source waits for its controller's command).
        answer: Option<Answer>,
    },
}

/// The answer a realtime node waited for ([`Node::poll_answer`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Answered {
    /// When the node published what was answered, ns (monotonic).
    pub sent_ns: u64,
    /// When the answer was published, ns (monotonic).
    pub answer_ns: u64,
}

/// A member's behaviour. See the module docs.
pub trait Node: Send {
    /// The ports it reads and writes.
    fn ports(&self) -> Ports;

    /// One step: take what input it acts on, publish what follows. Never blocks; in a hard
    /// node, never allocates.
    fn step(&mut self, cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError>;

    /// How it is scheduled in `mode` ([`Timing::Periodic`] applies in realtime only: in
    /// lockstep a periodic node steps on input).
    fn timing(&self, _mode: Mode) -> Timing {
        Timing::Event
    }

    /// Realtime [`Follow`]: takes a fresh sample of the followed input if one came, keeps it
    /// for the next step, and returns its publication stamp, ns.
    fn poll_trigger(&mut self, _bus: &mut dyn Bus) -> Option<u64> {
        None
    }

    /// Realtime [`Answer`]: whether the answer to the last step is still expected (false: do
    /// not wait, e.g. before a peer answered once).
    fn expects_answer(&self) -> bool {
        false
    }

    /// Realtime [`Answer`]: takes the answer to the last step if it came.
    fn poll_answer(&mut self, _bus: &mut dyn Bus) -> Option<Answered> {
        None
    }

    /// Its state for the heartbeat ([`member_state`]).
    fn health(&self) -> u32 {
        member_state::RUNNING
    }

    /// Its progress for the heartbeat and the loop statistics (ticks, episodes, …).
    fn progress(&self) -> u64 {
        0
    }

    /// A line to print, off the hard path (a lockstep handshake given up, …).
    fn take_notice(&mut self) -> Option<String> {
        None
    }

    /// Histograms the node records itself, for the latency report (the runner adds those of
    /// its loop).
    fn histograms(&self) -> Vec<(&'static str, &crate::histogram::Histogram)> {
        Vec::new()
    }

    /// Counters for the latency report, by name.
    fn counters(&self, _bus: &dyn Bus) -> Vec<(&'static str, u64)> {
        Vec::new()
    }

    /// Counters that must stay zero in a healthy run (packets a link refused as forged or
    /// stale, …), each handed to `each` by name: any non-zero one makes the run `degraded`,
    /// with an event naming it. Their sum goes out live in the loop statistics
    /// (`LoopStats::refused`, so `cb status` shows it), and each is written to the latency
    /// report as `alarms`. Called from the hard loop once a second: it must not allocate.
    /// Default: none.
    fn alarms(&self, each: &mut dyn FnMut(&'static str, u64)) {
        let _ = each;
    }

    /// Whether, as a lockstep clock master, it waits for the group's recorders
    /// ([`crate::pacing`]).
    fn paced(&self) -> bool {
        false
    }

    /// The member is stopping (SIGTERM, its supervisor gone, the run's end): its last outputs,
    /// while its ports are still open, put the robot in the node's safe state (a controller's
    /// damping command, a hardware bridge's e-stop). The process runner calls it once after the last
    /// step; the in-process runner, which drives no robot, does not. Default: nothing.
    fn stop(&mut self, _bus: &mut dyn Bus) -> Result<(), NodeError> {
        Ok(())
    }

    /// After the run, its ports closed: final files, a closing line.
    fn finish(&mut self) -> Result<Option<String>, NodeError> {
        Ok(None)
    }

    /// A copy to go on from here in another group (`cb experiment` gives one exploration to
    /// several learners). `None`: this node cannot be copied.
    fn fork(&self) -> Option<Box<dyn Node>> {
        None
    }

    /// For downcasting to the concrete node.
    fn as_any(&self) -> &dyn Any;
    /// For downcasting to the concrete node.
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

/// Writes a [`Node`] impl's two downcasting methods, [`Node::as_any`] and
/// [`Node::as_any_mut`] (each returns `self`): `cb_runtime::node_downcast!();` in the impl.
#[macro_export]
macro_rules! node_downcast {
    () => {
        fn as_any(&self) -> &dyn ::std::any::Any {
            self
        }
        fn as_any_mut(&mut self) -> &mut dyn ::std::any::Any {
            self
        }
    };
}

// The iceoryx2 ports as erased bus handles.

impl<T: Payload> ErasedInput for Subscriber<T> {
    fn receive(&mut self, slot: &mut dyn Any) -> Result<(), BusError> {
        if let Some(s) = slot.downcast_mut::<Option<T>>() {
            *s = Subscriber::receive(self)?;
        }
        Ok(())
    }
    fn pending(&self) -> bool {
        self.has_samples()
    }
    fn publishers(&self) -> usize {
        Subscriber::publishers(self)
    }
    fn missed(&self) -> u64 {
        Subscriber::missed(self)
    }
}

impl<T: Payload> ErasedOutput for Publisher<T> {
    fn publish(&mut self, value: &mut dyn Any, tick: u64) -> Result<u64, BusError> {
        match value.downcast_mut::<T>() {
            Some(v) => Ok(Publisher::publish(self, *v, tick)?),
            None => Ok(0),
        }
    }
    fn refresh(&mut self) -> Result<(), BusError> {
        Ok(self.update_connections()?)
    }
}

/// A node's ports over iceoryx2: what a member process steps on.
pub struct IoxBus {
    inputs: Vec<(TypeId, Box<dyn ErasedInput>)>,
    outputs: Vec<(TypeId, Box<dyn ErasedOutput>)>,
}

impl IoxBus {
    /// Opens every port of `ports` in the group behind `ctx`.
    pub fn open(ctx: &GroupContext, ports: &Ports) -> Result<Self, BusError> {
        let mut bus = Self {
            inputs: Vec::new(),
            outputs: Vec::new(),
        };
        for d in ports.decls() {
            match d.direction {
                Direction::Input => bus.inputs.push((d.type_id, (d.open_input)(ctx, d.depth)?)),
                Direction::Output => bus.outputs.push((d.type_id, (d.open_output)(ctx)?)),
            }
        }
        Ok(bus)
    }

    fn input(&self, t: TypeId) -> Option<&dyn ErasedInput> {
        self.inputs
            .iter()
            .find(|(id, _)| *id == t)
            .map(|(_, p)| p.as_ref())
    }
}

/// The error of a bus asked for an input the node did not declare (the typed call names it).
pub(crate) const UNDECLARED_IN: BusError = BusError::Undeclared {
    direction: "input",
    type_name: "?",
};
/// The error of a bus asked for an output the node did not declare.
pub(crate) const UNDECLARED_OUT: BusError = BusError::Undeclared {
    direction: "output",
    type_name: "?",
};

impl Bus for IoxBus {
    #[inline]
    fn receive_erased(&mut self, topic: TypeId, slot: &mut dyn Any) -> Result<(), BusError> {
        match self.inputs.iter_mut().find(|(id, _)| *id == topic) {
            Some((_, p)) => p.receive(slot),
            None => Err(UNDECLARED_IN),
        }
    }
    #[inline]
    fn publish_erased(
        &mut self,
        topic: TypeId,
        value: &mut dyn Any,
        tick: u64,
    ) -> Result<u64, BusError> {
        match self.outputs.iter_mut().find(|(id, _)| *id == topic) {
            Some((_, p)) => p.publish(value, tick),
            None => Err(UNDECLARED_OUT),
        }
    }
    fn publishers_erased(&self, topic: TypeId) -> usize {
        self.input(topic).map_or(0, |p| p.publishers())
    }
    fn missed_erased(&self, topic: TypeId) -> u64 {
        self.input(topic).map_or(0, |p| p.missed())
    }
    fn any_pending(&self) -> bool {
        self.inputs.iter().any(|(_, p)| p.pending())
    }
    fn refresh(&mut self) -> Result<(), BusError> {
        for (_, p) in &mut self.outputs {
            p.refresh()?;
        }
        Ok(())
    }
}

// In-memory queues, for the in-process runner and replay.

/// A queue of one payload type (erased), for in-memory buses.
pub(crate) trait Queue: Send {
    fn push(&mut self, value: &dyn Any);
    fn pop_into(&mut self, slot: &mut dyn Any);
    fn len(&self) -> usize;
    fn missed(&self) -> u64;
    fn boxed_clone(&self) -> Box<dyn Queue>;
}

struct TypedQueue<T> {
    q: VecDeque<T>,
    depth: usize,
    missed: u64,
}

impl<T: Payload + Send> Queue for TypedQueue<T> {
    fn push(&mut self, value: &dyn Any) {
        if let Some(v) = value.downcast_ref::<T>() {
            if self.q.len() >= self.depth {
                // As iceoryx2's safe overflow: the oldest sample goes.
                self.q.pop_front();
                self.missed += 1;
            }
            self.q.push_back(*v);
        }
    }
    fn pop_into(&mut self, slot: &mut dyn Any) {
        if let Some(s) = slot.downcast_mut::<Option<T>>() {
            *s = self.q.pop_front();
        }
    }
    fn len(&self) -> usize {
        self.q.len()
    }
    fn missed(&self) -> u64 {
        self.missed
    }
    fn boxed_clone(&self) -> Box<dyn Queue> {
        Box::new(TypedQueue {
            q: self.q.clone(),
            depth: self.depth,
            missed: self.missed,
        })
    }
}

/// Sets the header of a sample published on an in-memory bus: tick, seq and a stamp.
pub(crate) fn stamp_header<T: Payload>(value: &mut dyn Any, tick: u64, seq: u64, stamp: u64) {
    if let Some(v) = value.downcast_mut::<T>() {
        let h = v.header_mut();
        h.tick = tick;
        h.seq = seq;
        h.stamp_ns = stamp;
    }
}
