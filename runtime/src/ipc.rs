//! Typed publish/subscribe over iceoryx2 `ipc` services named `cb/<group>/<topic>`.
//!
//! * [`GroupContext`] owns the iceoryx2 node of one member of one group, in the group's own
//!   iceoryx2 [`Domain`] (a private root and an unguessable prefix), so resources of different
//!   groups and users never mix.
//! * [`Publisher`] stamps the [`Header`](cb_shm_types::Header) (seq, `CLOCK_MONOTONIC` time,
//!   tick) and never blocks: services use safe overflow, so a slow subscriber loses its own
//!   oldest samples.
//! * [`Subscriber`] counts the samples it missed from gaps in `seq`.

use crate::clock::monotonic_ns;
pub use crate::domain::Domain;
use cb_shm_types::{service_name, Payload};
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;

/// Errors of the IPC layer.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A group, member or topic name is not usable as an iceoryx2 name.
    #[error("invalid name `{name}`: {reason}")]
    InvalidName {
        /// The offending name.
        name: String,
        /// Why it was refused.
        reason: String,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node `{member}` of group `{group}`: {source:?}")]
    Node {
        /// Group.
        group: String,
        /// Member.
        member: String,
        /// iceoryx2's error.
        source: iceoryx2::node::NodeCreationFailure,
    },
    /// A service could not be opened or created (e.g. opened with a different payload type).
    #[error("cannot open service `{service}` ({type_name}): {detail}")]
    Service {
        /// Service name.
        service: String,
        /// Payload type name.
        type_name: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// A port (publisher or subscriber) could not be created.
    #[error("cannot create a {kind} on `{service}`: {detail}")]
    Port {
        /// "publisher" or "subscriber".
        kind: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A member was started without a domain and its group is not running.
    #[error("group `{group}`: {why}")]
    NoDomain {
        /// Group.
        group: String,
        /// Why none was found.
        why: String,
    },
    /// Sending failed (the shared memory is exhausted or corrupted).
    #[error("send failed: {0}")]
    Send(String),
    /// Receiving failed.
    #[error("receive failed: {0}")]
    Receive(String),
}

/// A publish-subscribe service found in a group's iceoryx2 domain.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Service name (`cb/<group>/<topic>`).
    pub name: String,
    /// Payload type name as the service records it (`cb.X.vN` for ours).
    pub type_name: String,
}

/// Every publish-subscribe service of `domain` whose name starts with `name_prefix` (a
/// group's services: `cb/<group>/`).
pub fn list_services(domain: &Domain, name_prefix: &str) -> Result<Vec<ServiceInfo>, IpcError> {
    let config = domain.config()?;
    let mut out = Vec::new();
    ipc::Service::list(&config, |details| {
        let name = details.static_details.name().as_str().to_string();
        if name.starts_with(name_prefix) {
            if let iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(ps) =
                details.static_details.messaging_pattern()
            {
                let type_name = ps.message_type_details().payload.type_name().to_string();
                out.push(ServiceInfo { name, type_name });
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Receive(format!("listing services: {e:?}")))?;
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

/// One member's connection to its group: the iceoryx2 node and the group's naming.
///
/// When it is dropped and no node of the domain is alive any more (the run is over: a tool or
/// a test that left last), it removes the domain whole, so nothing of the run stays in
/// /dev/shm. A run's domain is its own, so no later run can be joining it.
pub struct GroupContext {
    group: String,
    member: String,
    domain: Domain,
    config: Config,
    node: std::mem::ManuallyDrop<Node<ipc::Service>>,
}

impl Drop for GroupContext {
    fn drop(&mut self) {
        // SAFETY: the node is dropped once, here, and never used after.
        unsafe { std::mem::ManuallyDrop::drop(&mut self.node) };
        crate::supervisor::shm::remove_domain_if_unused(&self.domain);
    }
}

impl core::fmt::Debug for GroupContext {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("GroupContext")
            .field("group", &self.group)
            .field("member", &self.member)
            .finish()
    }
}

fn check_name(name: &str) -> Result<(), IpcError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(IpcError::InvalidName {
            name: name.to_string(),
            reason: "use 1-64 characters of [A-Za-z0-9_-]".into(),
        })
    }
}

impl GroupContext {
    /// Joins `group` as `member`, in the iceoryx2 domain `domain`.
    ///
    /// iceoryx2's own signal handling is disabled: members handle SIGINT/SIGTERM themselves
    /// (see [`crate::signals`]).
    pub fn new(group: &str, member: &str, domain: &Domain) -> Result<Self, IpcError> {
        check_name(group)?;
        check_name(member)?;
        let config = domain.config()?;
        let node_name = NodeName::new(member).map_err(|e| IpcError::InvalidName {
            name: member.into(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|source| IpcError::Node {
                group: group.into(),
                member: member.into(),
                source,
            })?;
        Ok(Self {
            group: group.into(),
            member: member.into(),
            domain: domain.clone(),
            config,
            node: std::mem::ManuallyDrop::new(node),
        })
    }

    /// The group name.
    pub fn group(&self) -> &str {
        &self.group
    }

    /// This member's name.
    pub fn member(&self) -> &str {
        &self.member
    }

    /// The iceoryx2 configuration (with the group's prefix and root).
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The full service name of payload `T` in this group.
    pub fn service_name<T: Payload>(&self) -> String {
        service_name(&self.group, T::TOPIC)
    }

    fn service<T: Payload>(
        &self,
        topic: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let name = service_name(&self.group, topic);
        let sname = ServiceName::new(&name).map_err(|e| IpcError::InvalidName {
            name: name.clone(),
            reason: format!("{e:?}"),
        })?;
        self.node
            .service_builder(&sname)
            .publish_subscribe::<T>()
            .enable_safe_overflow(SAFE_OVERFLOW)
            .subscriber_max_buffer_size(T::BUFFER)
            .history_size(T::HISTORY)
            .subscriber_max_borrowed_samples(MAX_BORROWED_SAMPLES)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: name,
                type_name: T::TYPE_NAME,
                detail: format!("{e:?}"),
            })
    }

    /// A publisher of `T` on `cb/<group>/<T::TOPIC>`.
    pub fn publisher<T: Payload>(&self) -> Result<Publisher<T>, IpcError> {
        self.publisher_on::<T>(T::TOPIC)
    }

    /// A publisher of `T` on `cb/<group>/<topic>`, a topic other than `T`'s own (a bridge
    /// that lands a remote topic beside the local one, `cb-zenoh`'s `--import A:B`).
    pub fn publisher_on<T: Payload>(&self, topic: &str) -> Result<Publisher<T>, IpcError> {
        let service = self.service::<T>(topic)?;
        let inner = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| IpcError::Port {
                kind: "publisher",
                service: service_name(&self.group, topic),
                detail: format!("{e:?}"),
            })?;
        Ok(Publisher {
            inner,
            _service: service,
            seq: 0,
        })
    }

    /// A subscriber of `T` queuing up to `buffer` samples (clamped to `1..=T::BUFFER`). A
    /// control loop that only wants the newest sample uses a small buffer; a logger the
    /// largest.
    pub fn subscriber<T: Payload>(&self, buffer: usize) -> Result<Subscriber<T>, IpcError> {
        self.subscriber_on::<T>(T::TOPIC, buffer)
    }

    /// A subscriber of `T` on `cb/<group>/<topic>` (see [`GroupContext::publisher_on`]).
    pub fn subscriber_on<T: Payload>(
        &self,
        topic: &str,
        buffer: usize,
    ) -> Result<Subscriber<T>, IpcError> {
        let service = self.service::<T>(topic)?;
        let inner = service
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, T::BUFFER))
            .create()
            .map_err(|e| IpcError::Port {
                kind: "subscriber",
                service: service_name(&self.group, topic),
                detail: format!("{e:?}"),
            })?;
        Ok(Subscriber {
            inner,
            _service: service,
            last_seq: 0,
            missed: 0,
            received: 0,
        })
    }
}

/// Every service overflows safely: a slow subscriber loses its own oldest samples, the
/// publisher never blocks.
pub const SAFE_OVERFLOW: bool = true;
/// Samples a subscriber may hold borrowed at once, on every service.
pub const MAX_BORROWED_SAMPLES: usize = 2;
/// Most publishers one topic may have (e.g. a sim and a restarted sim during hand-over).
pub const MAX_PUBLISHERS: usize = 8;
/// Most subscribers one topic may have (the application's nodes, a logger, the supervisor, `cb status`, ...).
pub const MAX_SUBSCRIBERS: usize = 16;
/// Most nodes one service may have open.
pub const MAX_NODES: usize = 32;

/// A never-blocking publisher of `T` that stamps each sample's header.
pub struct Publisher<T: Payload> {
    inner: IoxPublisher<ipc::Service, T, ()>,
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    seq: u64,
}

impl<T: Payload> Publisher<T> {
    /// Publishes `value` for `tick`: sets `header.tick`, `header.seq` (1, 2, ...) and
    /// `header.stamp_ns` (now, `CLOCK_MONOTONIC`). Never blocks and never allocates; returns the
    /// stamp written.
    #[inline]
    pub fn publish(&mut self, mut value: T, tick: u64) -> Result<u64, IpcError> {
        self.seq += 1;
        let stamp = monotonic_ns();
        {
            let h = value.header_mut();
            h.tick = tick;
            h.seq = self.seq;
            h.stamp_ns = stamp;
        }
        self.publish_raw(value)?;
        Ok(stamp)
    }

    /// Publishes `value` with its header exactly as given (a relay or replay keeps the
    /// original seq and stamps).
    pub fn publish_raw(&mut self, value: T) -> Result<(), IpcError> {
        let sample = self
            .inner
            .loan_uninit()
            .map_err(|e| IpcError::Send(format!("{e:?}")))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| IpcError::Send(format!("{e:?}")))?;
        Ok(())
    }

    /// Samples published so far (the last seq).
    pub fn sent(&self) -> u64 {
        self.seq
    }

    /// Connects subscribers that came since the last send and hands them the topic's history
    /// (its last [`Payload::HISTORY`] samples). A send does this too; a lockstep member that
    /// waits for its peer's first answer calls it so a peer that subscribed after the first
    /// send gets that sample now rather than at the next re-send.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.inner
            .update_connections()
            .map_err(|e| IpcError::Send(format!("{e:?}")))
    }
}

/// A subscriber of `T` that counts missed samples from `seq` gaps.
pub struct Subscriber<T: Payload> {
    inner: IoxSubscriber<ipc::Service, T, ()>,
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    last_seq: u64,
    missed: u64,
    received: u64,
}

impl<T: Payload> Subscriber<T> {
    /// The next queued sample, copied out, or `None`. Never blocks.
    ///
    /// A `seq` that does not follow the previous one counts the gap as missed; a `seq` that
    /// goes back (a restarted publisher) starts a new stream and counts nothing.
    #[inline]
    pub fn receive(&mut self) -> Result<Option<T>, IpcError> {
        Ok(self.receive_with_origin()?.map(|(v, _)| v))
    }

    /// Like [`receive`](Self::receive), with the id of the publisher port that sent the
    /// sample (unique per port, so per-publisher `seq` streams can be told apart on a topic
    /// with several publishers, such as `health`: [`missed`](Self::missed) assumes one).
    #[inline]
    pub fn receive_with_origin(&mut self) -> Result<Option<(T, u128)>, IpcError> {
        match self.inner.receive() {
            Ok(Some(sample)) => {
                let v: T = *sample;
                let seq = v.header().seq;
                if self.last_seq != 0 && seq > self.last_seq + 1 {
                    self.missed += seq - self.last_seq - 1;
                }
                self.last_seq = seq;
                self.received += 1;
                Ok(Some((v, sample.header().publisher_id().value())))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(IpcError::Receive(format!("{e:?}"))),
        }
    }

    /// Drains the queue and returns the newest sample, if any arrived.
    #[inline]
    pub fn latest(&mut self) -> Result<Option<T>, IpcError> {
        let mut newest = None;
        while let Some(v) = self.receive()? {
            newest = Some(v);
        }
        Ok(newest)
    }

    /// Samples lost so far (gaps in `seq`).
    pub fn missed(&self) -> u64 {
        self.missed
    }

    /// Samples received so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Whether samples are queued.
    pub fn has_samples(&self) -> bool {
        self.inner.has_samples().unwrap_or(false)
    }

    /// Publisher ports connected to this topic now (a dead process's stay counted until its
    /// node is cleaned up: the supervisor does that when a member dies).
    pub fn publishers(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory as _;
        self._service.dynamic_config().number_of_publishers()
    }
}
