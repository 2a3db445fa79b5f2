//! The in-process runner: every node of a group in one process, over in-memory queues, in
//! lockstep.
//!
//! The members step in the order they were added (a launch file's start order), round after
//! round; a round in which no node acts ends the run as [`RunEnd::Stalled`]. Each node sees
//! its inputs in the order the multi-process lockstep group delivers them, because there the
//! handshakes (a node that holds its output until a peer answers; a clock master that waits
//! for the answer to its tick) leave no other order: the same launch file and seed give the same
//! bytes here and there (a test holds it).
//!
//! [`ReplayBus`] feeds one node recorded inputs and collects its outputs (`cb replay`).

use crate::clock::monotonic_ns;
use crate::launch::Mode;
use crate::node::{
    Activity, Bus, BusError, Direction, Node, NodeError, PortDecl, Queue, StampFn, StepContext,
    UNDECLARED_IN, UNDECLARED_OUT,
};
use std::any::{Any, TypeId};

/// One topic of an in-process group.
struct Topic {
    type_id: TypeId,
    stamp: StampFn,
    new_queue: fn(usize) -> Box<dyn Queue>,
    publishers: usize,
    seq: u64,
    /// (member index, its queue).
    subscribers: Vec<(usize, Box<dyn Queue>)>,
}

impl Topic {
    fn boxed_clone(&self) -> Topic {
        Topic {
            type_id: self.type_id,
            stamp: self.stamp,
            new_queue: self.new_queue,
            publishers: self.publishers,
            seq: self.seq,
            subscribers: self
                .subscribers
                .iter()
                .map(|(m, q)| (*m, q.boxed_clone()))
                .collect(),
        }
    }
}

/// One member of an in-process group.
struct Member {
    name: String,
    node: Box<dyn Node>,
    clock_master: bool,
    done: bool,
    /// (payload type, topic index) of its inputs and outputs.
    inputs: Vec<(TypeId, usize)>,
    outputs: Vec<(TypeId, usize)>,
}

/// How a [`InProcessGroup::run_until`] ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunEnd {
    /// A clock master finished (named).
    Finished(String),
    /// The stop condition held.
    Stopped,
    /// A whole round went by without any node acting: nothing more can happen.
    Stalled,
}

/// Errors of an in-process group.
#[derive(Debug, thiserror::Error)]
pub enum GroupError {
    /// A member's node failed.
    #[error("member `{member}`: {source}")]
    Node {
        /// The member.
        member: String,
        /// What failed.
        source: NodeError,
    },
    /// A member cannot be copied ([`Node::fork`]).
    #[error("member `{0}` cannot be forked")]
    Fork(String),
    /// No member has this name.
    #[error("no member is named `{0}`")]
    NoMember(String),
    /// A replacement node declares other ports than the member's.
    #[error("the node put in the place of member `{0}` declares other ports")]
    Ports(String),
    /// Two members share a name.
    #[error("two members are named `{0}`")]
    Duplicate(String),
}

/// Every node of a group in one process (see the module docs).
#[derive(Default)]
pub struct InProcessGroup {
    members: Vec<Member>,
    topics: Vec<Topic>,
}

impl InProcessGroup {
    /// An empty group.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `node` as member `name`; a `clock_master` ends the run when it is done. Members
    /// step in the order they are added.
    pub fn add(
        &mut self,
        name: &str,
        node: Box<dyn Node>,
        clock_master: bool,
    ) -> Result<(), GroupError> {
        if self.members.iter().any(|m| m.name == name) {
            return Err(GroupError::Duplicate(name.into()));
        }
        let idx = self.members.len();
        let (mut inputs, mut outputs) = (Vec::new(), Vec::new());
        for d in node.ports().decls() {
            let t = self.topic_of(d);
            match d.direction {
                Direction::Input => {
                    let q = (d.new_queue)(d.depth);
                    self.topics[t].subscribers.push((idx, q));
                    inputs.push((d.type_id, t));
                }
                Direction::Output => {
                    self.topics[t].publishers += 1;
                    outputs.push((d.type_id, t));
                }
            }
        }
        self.members.push(Member {
            name: name.into(),
            node,
            clock_master,
            done: false,
            inputs,
            outputs,
        });
        Ok(())
    }

    fn topic_of(&mut self, d: &PortDecl) -> usize {
        if let Some(i) = self.topics.iter().position(|t| t.type_id == d.type_id) {
            return i;
        }
        self.topics.push(Topic {
            type_id: d.type_id,
            stamp: d.stamp,
            new_queue: d.new_queue,
            publishers: 0,
            seq: 0,
            subscribers: Vec::new(),
        });
        self.topics.len() - 1
    }

    /// Puts `node` in the place of member `name`'s node; it must declare the same ports.
    pub fn replace(&mut self, name: &str, node: Box<dyn Node>) -> Result<(), GroupError> {
        let m = self
            .members
            .iter_mut()
            .find(|m| m.name == name)
            .ok_or_else(|| GroupError::NoMember(name.into()))?;
        let key = |n: &dyn Node| -> Vec<(TypeId, bool)> {
            n.ports()
                .decls()
                .iter()
                .map(|d| (d.type_id, d.direction == Direction::Input))
                .collect()
        };
        if key(m.node.as_ref()) != key(node.as_ref()) {
            return Err(GroupError::Ports(name.into()));
        }
        m.node = node;
        Ok(())
    }

    /// Member names, in step order.
    pub fn member_names(&self) -> Vec<&str> {
        self.members.iter().map(|m| m.name.as_str()).collect()
    }

    /// The node of member `name`, as its concrete type.
    pub fn node<T: 'static>(&self, name: &str) -> Option<&T> {
        self.members
            .iter()
            .find(|m| m.name == name)
            .and_then(|m| m.node.as_any().downcast_ref())
    }

    /// The node of member `name`, as its concrete type, mutable.
    pub fn node_mut<T: 'static>(&mut self, name: &str) -> Option<&mut T> {
        self.members
            .iter_mut()
            .find(|m| m.name == name)
            .and_then(|m| m.node.as_any_mut().downcast_mut())
    }

    /// The first node of type `T`, mutable.
    pub fn find_mut<T: 'static>(&mut self) -> Option<&mut T> {
        self.members
            .iter_mut()
            .find_map(|m| m.node.as_any_mut().downcast_mut())
    }

    /// The first node of type `T`.
    pub fn find<T: 'static>(&self) -> Option<&T> {
        self.members
            .iter()
            .find_map(|m| m.node.as_any().downcast_ref())
    }

    /// Steps member `i` once.
    fn step_member(&mut self, i: usize) -> Result<Activity, GroupError> {
        let cx = StepContext {
            mode: Mode::Lockstep,
            idle_ns: 0,
            skipped: 0,
        };
        let Self { members, topics } = self;
        let m = &mut members[i];
        let mut view = View {
            topics,
            member: i,
            inputs: &m.inputs,
            outputs: &m.outputs,
        };
        let act = m.node.step(&cx, &mut view).map_err(|e| GroupError::Node {
            member: m.name.clone(),
            source: e,
        })?;
        if let Some(n) = m.node.take_notice() {
            eprintln!("[{}] {n}", m.name);
        }
        Ok(act)
    }

    /// Runs until a clock master is done, nothing moves, or `stop` (asked after every step)
    /// holds.
    pub fn run_until(
        &mut self,
        mut stop: impl FnMut(&InProcessGroup) -> bool,
    ) -> Result<RunEnd, GroupError> {
        loop {
            let mut moved = false;
            for i in 0..self.members.len() {
                if self.members[i].done {
                    continue;
                }
                match self.step_member(i)? {
                    Activity::Active => moved = true,
                    Activity::Idle => {}
                    Activity::Done => {
                        self.members[i].done = true;
                        if self.members[i].clock_master {
                            return Ok(RunEnd::Finished(self.members[i].name.clone()));
                        }
                        moved = true;
                    }
                }
                if stop(self) {
                    return Ok(RunEnd::Stopped);
                }
            }
            if !moved {
                return Ok(RunEnd::Stalled);
            }
        }
    }

    /// Runs until a clock master is done or nothing moves.
    pub fn run(&mut self) -> Result<RunEnd, GroupError> {
        self.run_until(|_| false)
    }

    /// A copy of the whole group as it stands, queued samples included, to go on from here
    /// on another path ([`Node::fork`] of every member).
    pub fn fork(&self) -> Result<InProcessGroup, GroupError> {
        let mut members = Vec::new();
        for m in &self.members {
            let node = m
                .node
                .fork()
                .ok_or_else(|| GroupError::Fork(m.name.clone()))?;
            members.push(Member {
                name: m.name.clone(),
                node,
                clock_master: m.clock_master,
                done: m.done,
                inputs: m.inputs.clone(),
                outputs: m.outputs.clone(),
            });
        }
        Ok(InProcessGroup {
            members,
            topics: self.topics.iter().map(Topic::boxed_clone).collect(),
        })
    }

    /// Ends the run: [`Node::finish`] of every member, in order; their closing lines.
    pub fn finish(&mut self) -> Result<Vec<(String, String)>, GroupError> {
        let mut lines = Vec::new();
        for m in &mut self.members {
            if let Some(l) = m.node.finish().map_err(|e| GroupError::Node {
                member: m.name.clone(),
                source: e,
            })? {
                lines.push((m.name.clone(), l));
            }
        }
        Ok(lines)
    }
}

/// One member's view of the group's topics.
struct View<'a> {
    topics: &'a mut [Topic],
    member: usize,
    inputs: &'a [(TypeId, usize)],
    outputs: &'a [(TypeId, usize)],
}

impl View<'_> {
    fn queue(&self, topic: TypeId) -> Option<&dyn Queue> {
        let (_, t) = self.inputs.iter().find(|(id, _)| *id == topic)?;
        self.topics[*t]
            .subscribers
            .iter()
            .find(|(m, _)| *m == self.member)
            .map(|(_, q)| q.as_ref())
    }
}

impl Bus for View<'_> {
    fn receive_erased(&mut self, topic: TypeId, slot: &mut dyn Any) -> Result<(), BusError> {
        let (_, t) = self
            .inputs
            .iter()
            .find(|(id, _)| *id == topic)
            .ok_or(UNDECLARED_IN)?;
        let member = self.member;
        if let Some((_, q)) = self.topics[*t]
            .subscribers
            .iter_mut()
            .find(|(m, _)| *m == member)
        {
            q.pop_into(slot);
        }
        Ok(())
    }

    fn publish_erased(
        &mut self,
        topic: TypeId,
        value: &mut dyn Any,
        tick: u64,
    ) -> Result<u64, BusError> {
        let (_, t) = self
            .outputs
            .iter()
            .find(|(id, _)| *id == topic)
            .ok_or(UNDECLARED_OUT)?;
        let topic = &mut self.topics[*t];
        topic.seq += 1;
        let stamp = monotonic_ns();
        (topic.stamp)(value, tick, topic.seq, stamp);
        for (_, q) in &mut topic.subscribers {
            q.push(value);
        }
        Ok(stamp)
    }

    fn publishers_erased(&self, topic: TypeId) -> usize {
        self.inputs
            .iter()
            .find(|(id, _)| *id == topic)
            .map_or(0, |(_, t)| self.topics[*t].publishers)
    }

    fn missed_erased(&self, topic: TypeId) -> u64 {
        self.queue(topic).map_or(0, |q| q.missed())
    }

    fn any_pending(&self) -> bool {
        self.inputs
            .iter()
            .any(|(id, _)| self.queue(*id).is_some_and(|q| q.len() > 0))
    }
}

/// Copies a published value (erased) out of the bus.
type CloneFn = fn(&dyn Any) -> Box<dyn Any + Send>;

/// A bus for one node fed from a record: inputs are queued by the caller, outputs collected
/// in publication order (`cb replay`).
pub struct ReplayBus {
    inputs: Vec<(TypeId, Box<dyn Queue>, usize)>,
    outputs: Vec<(TypeId, StampFn, u64)>,
    /// Each output, in order: (payload type, the published value).
    published: Vec<(TypeId, Box<dyn Any + Send>)>,
    clone_out: Vec<(TypeId, CloneFn)>,
}

impl ReplayBus {
    /// A bus with no ports (nothing queued, nothing lost).
    pub fn empty() -> Self {
        Self {
            inputs: Vec::new(),
            outputs: Vec::new(),
            published: Vec::new(),
            clone_out: Vec::new(),
        }
    }

    /// A bus with the ports of `node`; `publishers` is what [`Bus::publishers`] reports for
    /// each input (the recorded group's publishers).
    pub fn for_node(node: &dyn Node, publishers: usize) -> Self {
        let mut bus = Self {
            inputs: Vec::new(),
            outputs: Vec::new(),
            published: Vec::new(),
            clone_out: Vec::new(),
        };
        for d in node.ports().decls() {
            match d.direction {
                Direction::Input => {
                    bus.inputs
                        .push((d.type_id, (d.new_queue)(usize::MAX), publishers))
                }
                Direction::Output => bus.outputs.push((d.type_id, d.stamp, 0)),
            }
        }
        bus
    }

    /// Queues a recorded input sample `value` (header as recorded). Ignored when the node
    /// does not read `T`.
    pub fn feed<T: cb_shm_types::Payload + Send>(&mut self, value: T) {
        if let Some((_, q, _)) = self
            .inputs
            .iter_mut()
            .find(|(id, _, _)| *id == TypeId::of::<T>())
        {
            q.push(&value);
        }
    }

    /// Makes outputs of `T` collectable by [`take`](Self::take).
    pub fn collect<T: cb_shm_types::Payload + Send>(&mut self) {
        self.clone_out.push((TypeId::of::<T>(), clone_any::<T>));
    }

    /// Sets how many publishers every input reports.
    pub fn set_publishers(&mut self, n: usize) {
        for (_, _, p) in &mut self.inputs {
            *p = n;
        }
    }

    /// The outputs published since the last call, in order, as `T` where they are one
    /// (others are `None`).
    pub fn take(&mut self) -> Vec<(TypeId, Box<dyn Any + Send>)> {
        std::mem::take(&mut self.published)
    }
}

fn clone_any<T: Copy + Send + 'static>(v: &dyn Any) -> Box<dyn Any + Send> {
    match v.downcast_ref::<T>() {
        Some(t) => Box::new(*t),
        None => Box::new(()),
    }
}

impl Bus for ReplayBus {
    fn receive_erased(&mut self, topic: TypeId, slot: &mut dyn Any) -> Result<(), BusError> {
        let (_, q, _) = self
            .inputs
            .iter_mut()
            .find(|(id, _, _)| *id == topic)
            .ok_or(UNDECLARED_IN)?;
        q.pop_into(slot);
        Ok(())
    }

    fn publish_erased(
        &mut self,
        topic: TypeId,
        value: &mut dyn Any,
        tick: u64,
    ) -> Result<u64, BusError> {
        let (_, stamp, seq) = self
            .outputs
            .iter_mut()
            .find(|(id, _, _)| *id == topic)
            .ok_or(UNDECLARED_OUT)?;
        *seq += 1;
        stamp(value, tick, *seq, 0);
        if let Some((_, c)) = self.clone_out.iter().find(|(id, _)| *id == topic) {
            self.published.push((topic, c(value)));
        }
        Ok(0)
    }

    fn publishers_erased(&self, topic: TypeId) -> usize {
        self.inputs
            .iter()
            .find(|(id, _, _)| *id == topic)
            .map_or(0, |(_, _, p)| *p)
    }

    fn missed_erased(&self, _topic: TypeId) -> u64 {
        0
    }

    fn any_pending(&self) -> bool {
        self.inputs.iter().any(|(_, q, _)| q.len() > 0)
    }
}
