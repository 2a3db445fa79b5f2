//! The IPC side of the logger: finds a group's services, subscribes to each with the largest
//! buffer, and drains them into a [`McapSink`].
//!
//! Joining is passive: the logger only adds subscribers (iceoryx2 publishers never wait for a
//! subscriber, and services use safe overflow), so attaching or detaching it changes nothing
//! for a realtime group's loops except the CPU it takes. A lockstep sim paces itself by the
//! logger's progress reports (`cb_runtime::pacing`), so a lockstep log loses nothing.

use crate::sink::{McapSink, SinkError};
use cb_runtime::ipc::{list_services, Domain, GroupContext, IpcError, ServiceInfo, Subscriber};
use cb_shm_types::describe::as_bytes;
use cb_shm_types::*;
use std::collections::{BTreeSet, HashSet};

/// Errors while recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Shared memory.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The file.
    #[error(transparent)]
    Sink(#[from] SinkError),
}

/// Where drained samples go: (service name, payload type name, payload bytes, publisher id).
pub type SampleFn<'a> = dyn FnMut(&str, &'static str, &[u8], u128) -> Result<(), RecordError> + 'a;

trait Tap {
    fn drain(&mut self, out: &mut SampleFn<'_>) -> Result<u64, RecordError>;
    /// The tick of the last sample drained, for the clock master's topic (sensor) only.
    fn clock_tick(&self) -> Option<u64>;
}

struct TypedTap<T: Describe> {
    topic: String,
    sub: Subscriber<T>,
    /// The last sample's tick, if this topic carries the clock master's state.
    clock_tick: Option<u64>,
}

impl<T: Describe> Tap for TypedTap<T> {
    fn drain(&mut self, out: &mut SampleFn<'_>) -> Result<u64, RecordError> {
        let mut n = 0;
        while let Some((v, origin)) = self.sub.receive_with_origin()? {
            out(&self.topic, T::TYPE_NAME, as_bytes(&v), origin)?;
            if self.clock_tick.is_some() {
                self.clock_tick = Some(v.header().tick);
            }
            n += 1;
        }
        Ok(n)
    }

    fn clock_tick(&self) -> Option<u64> {
        self.clock_tick
    }
}

fn tap<T: Describe>(ctx: &GroupContext) -> Result<Box<dyn Tap>, IpcError> {
    Ok(Box::new(TypedTap::<T> {
        topic: ctx.service_name::<T>(),
        sub: ctx.subscriber::<T>(T::BUFFER)?,
        clock_tick: (T::TYPE_NAME == SensorState::TYPE_NAME).then_some(0),
    }))
}

fn tap_for(ctx: &GroupContext, type_name: &str) -> Option<Result<Box<dyn Tap>, IpcError>> {
    macro_rules! by_name {
        ($($t:ty),*) => {
            $(if type_name == <$t as Payload>::TYPE_NAME {
                return Some(tap::<$t>(ctx));
            })*
        };
    }
    cb_shm_types::for_each_payload!(by_name);
    None
}

/// Subscriptions to every known service of one group.
pub struct Recorder {
    ctx: GroupContext,
    domain: Domain,
    taps: Vec<Box<dyn Tap>>,
    subscribed: HashSet<String>,
    foreign: BTreeSet<String>,
    /// Only these services, when set ([`Recorder::only`]).
    only: Option<BTreeSet<String>>,
}

impl Recorder {
    /// Joins `group` (in `domain`) as node `member` and subscribes to the
    /// services that exist now.
    pub fn attach(group: &str, member: &str, domain: &Domain) -> Result<Self, RecordError> {
        Self::join(group, member, domain, None)
    }

    fn join(
        group: &str,
        member: &str,
        domain: &Domain,
        only: Option<BTreeSet<String>>,
    ) -> Result<Self, RecordError> {
        let ctx = GroupContext::new(group, member, domain)?;
        let mut r = Self {
            ctx,
            domain: domain.clone(),
            taps: Vec::new(),
            subscribed: HashSet::new(),
            foreign: BTreeSet::new(),
            only,
        };
        r.rescan()?;
        Ok(r)
    }

    /// Joins `group` as node `member` like [`Recorder::attach`], but subscribes only to the
    /// services named in `services` (`cb/<group>/<topic>`), as they appear (`cb topic`).
    pub fn only(
        group: &str,
        member: &str,
        domain: &Domain,
        services: BTreeSet<String>,
    ) -> Result<Self, RecordError> {
        Self::join(group, member, domain, Some(services))
    }

    fn wanted(&self, service: &str) -> bool {
        self.only.as_ref().is_none_or(|o| o.contains(service))
    }

    /// Subscribes now to every topic this build knows (creating the services if the group
    /// has not yet), so a logger started before the other members misses nothing from their
    /// first sample on.
    pub fn subscribe_known(&mut self) -> Result<(), RecordError> {
        for type_name in ALL_TYPE_NAMES {
            let Some(topic) = describe::topic_of(type_name) else {
                continue;
            };
            let name = service_name(self.ctx.group(), topic);
            if self.subscribed.contains(&name) || !self.wanted(&name) {
                continue;
            }
            if let Some(t) = tap_for(&self.ctx, type_name) {
                self.taps.push(t?);
                self.subscribed.insert(name);
            }
        }
        Ok(())
    }

    /// Subscribes to services that appeared since the last scan; returns how many.
    ///
    /// A service of the group whose payload type this build does not know (another version,
    /// another program's) is not subscribed to and is listed in [`foreign`](Self::foreign).
    pub fn rescan(&mut self) -> Result<usize, RecordError> {
        let group_prefix = format!("cb/{}/", self.ctx.group());
        let found: Vec<ServiceInfo> = list_services(&self.domain, &group_prefix)?;
        let mut added = 0;
        for s in found {
            if self.subscribed.contains(&s.name)
                || self
                    .foreign
                    .contains(&format!("{} ({})", s.name, s.type_name))
                || !self.wanted(&s.name)
            {
                continue;
            }
            let expected = describe::topic_of(&s.type_name)
                .map(|t| service_name(self.ctx.group(), t) == s.name)
                .unwrap_or(false);
            match (expected, tap_for(&self.ctx, &s.type_name)) {
                (true, Some(t)) => {
                    self.taps.push(t?);
                    self.subscribed.insert(s.name);
                    added += 1;
                }
                _ => {
                    tracing::warn!(service = %s.name, type_name = %s.type_name, "not logged: unknown payload type");
                    self.foreign.insert(format!("{} ({})", s.name, s.type_name));
                }
            }
        }
        Ok(added)
    }

    /// Drains every subscription into `sink`; returns the samples written.
    pub fn poll(&mut self, sink: &mut McapSink) -> Result<u64, RecordError> {
        self.poll_with(&mut |topic, type_name, bytes, publisher| {
            Ok(sink.write(topic, type_name, bytes, publisher)?)
        })
    }

    /// Drains every subscription into `out`; returns the samples drained.
    pub fn poll_with(&mut self, out: &mut SampleFn<'_>) -> Result<u64, RecordError> {
        let mut n = 0;
        for t in &mut self.taps {
            n += t.drain(out)?;
        }
        Ok(n)
    }

    /// The tick of the last clock-master state (`sensor`) drained so far; 0 before the first.
    pub fn clock_tick(&self) -> u64 {
        self.taps
            .iter()
            .filter_map(|t| t.clock_tick())
            .max()
            .unwrap_or(0)
    }

    /// The group context the recorder joined with.
    pub fn context(&self) -> &GroupContext {
        &self.ctx
    }

    /// Services subscribed to.
    pub fn topics(&self) -> Vec<String> {
        let mut v: Vec<String> = self.subscribed.iter().cloned().collect();
        v.sort();
        v
    }

    /// Services of the group not logged (unknown payload types), with their type names.
    pub fn foreign(&self) -> &BTreeSet<String> {
        &self.foreign
    }
}
