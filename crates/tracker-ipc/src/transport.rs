//! Publish-subscribe over iceoryx2, generic over the service type.
//!
//! Each message kind uses two iceoryx2 services with the same name: a publish-subscribe service
//! carrying the payload, and an event service on which the publisher notifies after every send.
//! The notification is what lets [`Subscriber::wait`] block in the kernel until a sample arrives
//! (or the timeout passes) instead of spinning; [`Subscriber::wait_busy`] spins for the lowest
//! latency when a core can be spent on it.
//!
//! `S` is `iceoryx2::prelude::ipc::Service` (shared memory, across processes) in production and
//! `iceoryx2::prelude::local::Service` (inside one process, no shared memory) in unit tests.

use core::fmt::Debug;
use core::marker::PhantomData;
use std::path::{Path as StdPath, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::Service as IoxService;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::messages::{ControllerStatus, OperatorCommand, TipSample};
use crate::values::{
    Operator, Rejection, Status, TrackedTip, decode_operator, decode_status, decode_tip,
    encode_operator, encode_status, encode_tip,
};

/// Buffer of each subscriber, samples (service parameter, same in every producer).
pub const SUBSCRIBER_BUFFER: usize = 16;
/// Most publishers per service (a tracker and, while it restarts, its successor).
pub const MAX_PUBLISHERS: usize = 4;
/// Most subscribers per service (controller, monitors, recorders).
pub const MAX_SUBSCRIBERS: usize = 8;

/// A wire message type and the plain value it decodes to.
pub trait Message: Debug + Copy + ZeroCopySend + 'static {
    /// The validated value control code sees.
    type Value: Debug + Copy;
    /// Producer's counter.
    fn sequence(&self) -> u64;
    /// Producer's time stamp, ns since the Unix epoch.
    fn time_ns(&self) -> u64;
    /// Validation and conversion.
    fn decode(&self) -> Result<Self::Value, Rejection>;
    /// Conversion to the wire.
    fn encode(value: &Self::Value) -> Self;
}

impl Message for TipSample {
    type Value = TrackedTip;
    fn sequence(&self) -> u64 {
        self.sequence
    }
    fn time_ns(&self) -> u64 {
        self.capture_time_ns
    }
    fn decode(&self) -> Result<TrackedTip, Rejection> {
        decode_tip(self)
    }
    fn encode(value: &TrackedTip) -> Self {
        encode_tip(value)
    }
}

impl Message for OperatorCommand {
    type Value = Operator;
    fn sequence(&self) -> u64 {
        self.sequence
    }
    fn time_ns(&self) -> u64 {
        self.issue_time_ns
    }
    fn decode(&self) -> Result<Operator, Rejection> {
        decode_operator(self)
    }
    fn encode(value: &Operator) -> Self {
        encode_operator(value)
    }
}

impl Message for ControllerStatus {
    type Value = Status;
    fn sequence(&self) -> u64 {
        self.sequence
    }
    fn time_ns(&self) -> u64 {
        self.step_time_ns
    }
    fn decode(&self) -> Result<Status, Rejection> {
        decode_status(self)
    }
    fn encode(value: &Status) -> Self {
        encode_status(value)
    }
}

/// Current time, ns since the Unix epoch (the clock every producer stamps with).
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Where the iceoryx2 resources live and what the services are called.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcSettings {
    /// Prefix of every shared-memory object and file (iceoryx2 `global.prefix`); tests use a
    /// unique one so that they run in parallel and can check their own clean-up.
    pub prefix: String,
    /// Root directory of iceoryx2's service and node files (iceoryx2 `global.root-path`).
    pub root_path: PathBuf,
    /// Service name of tip samples.
    pub tip_service: String,
    /// Service name of operator commands.
    pub operator_service: String,
    /// Service name of controller status.
    pub status_service: String,
}

impl Default for IpcSettings {
    fn default() -> Self {
        Self {
            prefix: "iox2_".into(),
            root_path: PathBuf::from("/tmp/iceoryx2/"),
            tip_service: "hmmarl/tracker/tip".into(),
            operator_service: "hmmarl/operator/command".into(),
            status_service: "hmmarl/controller/status".into(),
        }
    }
}

impl IpcSettings {
    /// Settings isolated under `prefix` and `root_path`, default service names.
    pub fn isolated(prefix: &str, root_path: &StdPath) -> Self {
        Self {
            prefix: prefix.into(),
            root_path: root_path.into(),
            ..Self::default()
        }
    }

    /// The iceoryx2 configuration these settings describe.
    pub fn iceoryx_config(&self) -> Result<Config, IpcError> {
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(self.prefix.as_bytes()).map_err(|e| IpcError::Setting {
                setting: "prefix",
                value: self.prefix.clone(),
                reason: format!("{e:?}"),
            })?;
        let mut root = self.root_path.to_string_lossy().into_owned();
        if !root.ends_with('/') {
            root.push('/');
        }
        let path = Path::new(root.as_bytes()).map_err(|e| IpcError::Setting {
            setting: "root_path",
            value: root.clone(),
            reason: format!("{e:?}"),
        })?;
        config.global.set_root_path(&path);
        Ok(config)
    }

    /// Removes the one persistent object of an iceoryx2 domain (its node counter in
    /// `/dev/shm/<prefix>..._node.<version>.global_mgmt`), which iceoryx2 keeps on purpose after
    /// the last node has gone. Call it only when no process uses this prefix any more (a test
    /// tearing down its isolated domain); `true` if there was one.
    pub fn remove_domain_segment(&self) -> Result<bool, IpcError> {
        let config = self.iceoryx_config()?;
        // SAFETY: iceoryx2 marks this unsafe because processes still using the domain would lose
        // their node counter; the caller guarantees none does (see above). No memory of this
        // process is touched.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }.map_err(
            |e| IpcError::Iceoryx {
                operation: "removing the domain segment",
                service: String::new(),
                reason: format!("{e:?}"),
            },
        )
    }
}

/// Errors of the transport (setting it up, sending, receiving).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IpcError {
    /// A setting cannot be used by iceoryx2.
    #[error("invalid {setting} {value:?}: {reason}")]
    Setting {
        /// Which setting.
        setting: &'static str,
        /// Its value.
        value: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// An iceoryx2 operation failed.
    #[error("{operation} on service {service:?} failed: {reason}")]
    Iceoryx {
        /// What was being done.
        operation: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
}

fn iox_err<E: Debug>(operation: &'static str, service: &str) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError::Iceoryx {
        operation,
        service: service.to_owned(),
        reason: format!("{e:?}"),
    }
}

struct Endpoints<S: IoxService, M: Message> {
    node: Node<S>,
    pubsub: publish_subscribe::PortFactory<S, M, ()>,
    event: event::PortFactory<S>,
    name: String,
}

fn open_endpoints<S: IoxService, M: Message>(
    settings: &IpcSettings,
    service: &str,
) -> Result<Endpoints<S, M>, IpcError> {
    let config = settings.iceoryx_config()?;
    let node = NodeBuilder::new()
        .config(&config)
        // Ctrl-C must reach the CLI tools' own handling (they end their loops on it).
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(iox_err("creating the node", service))?;
    let name = ServiceName::new(service).map_err(|e| IpcError::Setting {
        setting: "service name",
        value: service.to_owned(),
        reason: format!("{e:?}"),
    })?;
    let pubsub = node
        .service_builder(&name)
        .publish_subscribe::<M>()
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .history_size(0)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(iox_err("opening the publish-subscribe service", service))?;
    let event = node
        .service_builder(&name)
        .event()
        .open_or_create()
        .map_err(iox_err("opening the event service", service))?;
    Ok(Endpoints {
        node,
        pubsub,
        event,
        name: service.to_owned(),
    })
}

/// Name of the event service on which acknowledging subscribers confirm receipt.
pub fn ack_service_name(service: &str) -> String {
    format!("{service}/ack")
}

fn open_ack_event<S: IoxService>(
    node: &Node<S>,
    service: &str,
) -> Result<event::PortFactory<S>, IpcError> {
    let ack = ack_service_name(service);
    let name = ServiceName::new(&ack).map_err(|e| IpcError::Setting {
        setting: "service name",
        value: ack.clone(),
        reason: format!("{e:?}"),
    })?;
    node.service_builder(&name)
        .event()
        .open_or_create()
        .map_err(iox_err("opening the acknowledgement service", &ack))
}

/// Sends messages of one kind and wakes the subscribers.
pub struct Publisher<S: IoxService, M: Message> {
    // Ports first: fields drop in order, and ports must go before their service and node.
    publisher: IoxPublisher<S, M, ()>,
    notifier: Notifier<S>,
    ack: Option<(Listener<S>, event::PortFactory<S>)>,
    endpoints: Endpoints<S, M>,
}

impl<S: IoxService, M: Message> Publisher<S, M> {
    /// Opens (or creates) the service `service` and a publisher on it.
    pub fn new(settings: &IpcSettings, service: &str) -> Result<Self, IpcError> {
        let endpoints = open_endpoints::<S, M>(settings, service)?;
        let publisher = endpoints
            .pubsub
            .publisher_builder()
            .create()
            .map_err(iox_err("creating the publisher", service))?;
        let notifier = endpoints
            .event
            .notifier_builder()
            .create()
            .map_err(iox_err("creating the notifier", service))?;
        Ok(Self {
            publisher,
            notifier,
            ack: None,
            endpoints,
        })
    }

    /// Also listens for receipts from acknowledging subscribers (see
    /// [`Subscriber::acknowledging`]), for [`Publisher::publish_acknowledged`].
    pub fn with_acknowledgements(mut self) -> Result<Self, IpcError> {
        let factory = open_ack_event(&self.endpoints.node, &self.endpoints.name)?;
        let listener = factory.listener_builder().create().map_err(iox_err(
            "creating the acknowledgement listener",
            &self.endpoints.name,
        ))?;
        self.ack = Some((listener, factory));
        Ok(self)
    }

    /// Publishes `value` and waits up to `timeout` until an acknowledging subscriber has taken
    /// it; `false` if none did. A sample that no subscriber has taken when its publisher goes is
    /// lost (iceoryx2 reclaims it), so a one-shot sender (an operator command) must wait for
    /// this before exiting. Needs [`Publisher::with_acknowledgements`].
    pub fn publish_acknowledged(
        &self,
        value: &M::Value,
        timeout: Duration,
    ) -> Result<bool, IpcError> {
        let name = &self.endpoints.name;
        let Some((listener, _)) = &self.ack else {
            return Err(IpcError::Setting {
                setting: "acknowledgements",
                value: name.clone(),
                reason: "publisher was not created with_acknowledgements()".into(),
            });
        };
        // Forget receipts of earlier samples.
        listener
            .try_wait(|_| {})
            .map_err(iox_err("clearing acknowledgements", name))?;
        self.publish(value)?;
        let n = listener
            .timed_wait(|_| {}, timeout)
            .map_err(iox_err("waiting for an acknowledgement", name))?;
        Ok(n > 0)
    }

    /// Encodes and sends `value`, then notifies the subscribers.
    pub fn publish(&self, value: &M::Value) -> Result<(), IpcError> {
        self.publish_wire(M::encode(value))
    }

    /// Sends a wire message as it is (how a foreign producer would; used to test rejection).
    pub fn publish_wire(&self, message: M) -> Result<(), IpcError> {
        let name = &self.endpoints.name;
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(iox_err("loaning a sample", name))?;
        sample
            .write_payload(message)
            .send()
            .map_err(iox_err("sending", name))?;
        self.notifier.notify().map_err(iox_err("notifying", name))?;
        Ok(())
    }

    /// Number of subscribers currently connected to the service.
    pub fn subscriber_count(&self) -> usize {
        self.endpoints
            .pubsub
            .dynamic_config()
            .number_of_subscribers()
    }

    /// Waits (sleeping 1 ms between looks) until at least `n` subscribers are connected; `false`
    /// if `timeout` passed first. For tools that must not send into the void.
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.subscriber_count() >= n {
                // Connect this publisher to them now rather than on the first send.
                let _ = self.publisher.update_connections();
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.endpoints.name
    }

    /// The node (for its id, or to list services).
    pub fn node(&self) -> &Node<S> {
        &self.endpoints.node
    }
}

/// What the subscriber learnt about one received sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleInfo {
    /// The sample's sequence number.
    pub sequence: u64,
    /// Receive time minus the producer's time stamp (zero if the stamp is in the future).
    pub age: Duration,
    /// The producer's time stamp lies in the future by more than 1 ms (clocks disagree).
    pub from_future: bool,
    /// Sequence numbers skipped since the previous sample of the same publisher (not counting
    /// the numbers of samples that arrived in between and were rejected).
    pub gap: u64,
    /// The sequence number is not above the previous one of the same publisher.
    pub out_of_order: bool,
    /// First sample from this publisher (startup, or a restarted / replaced tracker).
    pub new_publisher: bool,
}

/// A valid sample and what is known about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received<V> {
    /// The validated value.
    pub value: V,
    /// Age, gaps, ordering.
    pub info: SampleInfo,
}

/// One result of [`Subscriber::wait`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Delivery<V> {
    /// A valid sample.
    Sample(Received<V>),
    /// A sample arrived but is malformed; it is dropped and does not count as fresh.
    Rejected {
        /// Its sequence number (as sent).
        sequence: u64,
        /// Why.
        reason: Rejection,
    },
    /// Nothing valid arrived for longer than the staleness limit (the producer died, hangs or
    /// only sends garbage); reported on every wait until a valid sample arrives.
    Stale {
        /// Time since the last valid sample (or since the subscriber started, if none yet).
        silent_for: Duration,
        /// Whether any valid sample was ever received.
        ever_received: bool,
    },
    /// The wait timed out, the stream is not yet stale.
    Timeout,
}

/// Running counts of a subscriber (since it was created).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SubscriberStats {
    /// Valid samples delivered.
    pub received: u64,
    /// Malformed samples rejected.
    pub rejected: u64,
    /// Sequence numbers skipped, summed (a rejected sample's number is not missing: it
    /// arrived, and counts in `rejected`).
    pub missing: u64,
    /// Samples whose sequence was not above the previous one.
    pub out_of_order: u64,
    /// Publishers seen (1 normally; more after restarts).
    pub publishers_seen: u64,
    /// Valid samples stamped more than 1 ms in the future (their age reads 0: the clocks of
    /// producer and subscriber disagree).
    pub from_future: u64,
}

/// Rejected sequence numbers remembered between two valid samples, so that they are not also
/// reported as a gap; more rejections than this in a row count as missing too.
const REJECTED_REMEMBERED: usize = 64;

/// Receives messages of one kind, validates them and tracks freshness.
pub struct Subscriber<S: IoxService, M: Message> {
    subscriber: IoxSubscriber<S, M, ()>,
    listener: Listener<S>,
    ack: Option<(Notifier<S>, event::PortFactory<S>)>,
    endpoints: Endpoints<S, M>,
    stale_after: Duration,
    started: Instant,
    last_valid: Option<Instant>,
    last_publisher: Option<UniquePublisherId>,
    last_sequence: Option<u64>,
    /// Sequence numbers of samples rejected since the last valid one of `last_publisher`
    /// (a fixed array: the receive path does not allocate).
    rejected_since_valid: [u64; REJECTED_REMEMBERED],
    rejected_since_valid_len: usize,
    stats: SubscriberStats,
    _message: PhantomData<M>,
}

impl<S: IoxService, M: Message> Subscriber<S, M> {
    /// Opens (or creates) the service `service` and a subscriber on it. Without a valid sample
    /// for `stale_after`, waits report [`Delivery::Stale`].
    pub fn new(
        settings: &IpcSettings,
        service: &str,
        stale_after: Duration,
    ) -> Result<Self, IpcError> {
        let endpoints = open_endpoints::<S, M>(settings, service)?;
        let subscriber = endpoints
            .pubsub
            .subscriber_builder()
            .create()
            .map_err(iox_err("creating the subscriber", service))?;
        let listener = endpoints
            .event
            .listener_builder()
            .create()
            .map_err(iox_err("creating the listener", service))?;
        Ok(Self {
            subscriber,
            listener,
            ack: None,
            endpoints,
            stale_after,
            started: Instant::now(),
            last_valid: None,
            last_publisher: None,
            last_sequence: None,
            rejected_since_valid: [0; REJECTED_REMEMBERED],
            rejected_since_valid_len: 0,
            stats: SubscriberStats::default(),
            _message: PhantomData,
        })
    }

    /// Confirms every valid sample it takes to publishers that wait for it
    /// ([`Publisher::publish_acknowledged`]); the controller's operator-command subscriber
    /// does this so that `hmmarl tracker operator` knows its command arrived.
    pub fn acknowledging(mut self) -> Result<Self, IpcError> {
        let factory = open_ack_event(&self.endpoints.node, &self.endpoints.name)?;
        let notifier = factory.notifier_builder().create().map_err(iox_err(
            "creating the acknowledgement notifier",
            &self.endpoints.name,
        ))?;
        self.ack = Some((notifier, factory));
        Ok(self)
    }

    /// Takes one pending sample, if any, without waiting.
    pub fn try_receive(&mut self) -> Result<Option<Delivery<M::Value>>, IpcError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(iox_err("receiving", &self.endpoints.name))?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let publisher = sample.header().publisher_id();
        let message = *sample.payload();
        drop(sample);
        Ok(Some(self.account(publisher, message)))
    }

    fn account(&mut self, publisher: UniquePublisherId, message: M) -> Delivery<M::Value> {
        let sequence = message.sequence();
        let value = match message.decode() {
            Ok(value) => value,
            Err(reason) => {
                self.stats.rejected += 1;
                // Remembered only within the current publisher's stream: a new publisher's
                // first valid sample starts a new stream anyway.
                if self.last_publisher == Some(publisher)
                    && self.rejected_since_valid_len < REJECTED_REMEMBERED
                {
                    self.rejected_since_valid[self.rejected_since_valid_len] = sequence;
                    self.rejected_since_valid_len += 1;
                }
                return Delivery::Rejected { sequence, reason };
            }
        };
        let now = now_ns();
        let stamp = message.time_ns();
        let age = Duration::from_nanos(now.saturating_sub(stamp));
        let from_future = stamp > now.saturating_add(1_000_000);
        let new_publisher = self.last_publisher != Some(publisher);
        let (gap, out_of_order) = match (new_publisher, self.last_sequence) {
            (false, Some(last)) if sequence > last => {
                // Numbers in between that arrived but were rejected are not missing.
                let arrived = self.rejected_since_valid[..self.rejected_since_valid_len]
                    .iter()
                    .filter(|&&r| r > last && r < sequence)
                    .count() as u64;
                ((sequence - last - 1).saturating_sub(arrived), false)
            }
            (false, Some(_)) => (0, true),
            _ => (0, false),
        };
        self.rejected_since_valid_len = 0;
        if new_publisher {
            self.stats.publishers_seen += 1;
            self.last_publisher = Some(publisher);
        }
        if !out_of_order {
            self.last_sequence = Some(sequence);
        }
        self.stats.received += 1;
        self.stats.missing += gap;
        self.stats.out_of_order += u64::from(out_of_order);
        self.stats.from_future += u64::from(from_future);
        self.last_valid = Some(Instant::now());
        if let Some((notifier, _)) = &self.ack {
            // A failed receipt only makes the sender report "not acknowledged"; the sample
            // itself is valid and delivered.
            let _ = notifier.notify();
        }
        Delivery::Sample(Received {
            value,
            info: SampleInfo {
                sequence,
                age,
                from_future,
                gap,
                out_of_order,
                new_publisher,
            },
        })
    }

    fn silent_for(&self, now: Instant) -> Duration {
        now.duration_since(self.last_valid.unwrap_or(self.started))
    }

    fn idle_result(&self, now: Instant) -> Delivery<M::Value> {
        let silent_for = self.silent_for(now);
        if silent_for >= self.stale_after {
            Delivery::Stale {
                silent_for,
                ever_received: self.last_valid.is_some(),
            }
        } else {
            Delivery::Timeout
        }
    }

    /// Waits up to `timeout` for the next sample, sleeping on the event service (no spinning).
    ///
    /// Returns early with [`Delivery::Stale`] when the staleness limit passes during the wait,
    /// so a control loop that waits with a long timeout still learns of a silent tracker in time.
    pub fn wait(&mut self, timeout: Duration) -> Result<Delivery<M::Value>, IpcError> {
        let start = Instant::now();
        let deadline = start + timeout;
        loop {
            if let Some(delivery) = self.try_receive()? {
                return Ok(delivery);
            }
            let now = Instant::now();
            // Already stale on entry: wait the whole timeout (a sample may still come) so a loop
            // calling `wait` does not spin. Becoming stale during the wait: return at once.
            let stale_at = self.last_valid.unwrap_or(self.started) + self.stale_after;
            let becomes_stale_now = stale_at > start;
            if now >= deadline || (becomes_stale_now && now >= stale_at) {
                return Ok(self.idle_result(now));
            }
            let wake = if becomes_stale_now {
                deadline.min(stale_at)
            } else {
                deadline
            };
            self.listener
                .timed_wait(|_| {}, wake - now)
                .map_err(iox_err("waiting for an event", &self.endpoints.name))?;
        }
    }

    /// Like [`Subscriber::wait`] but polls in a busy loop: lowest latency, one core at 100 %.
    pub fn wait_busy(&mut self, timeout: Duration) -> Result<Delivery<M::Value>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(delivery) = self.try_receive()? {
                return Ok(delivery);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(self.idle_result(now));
            }
            core::hint::spin_loop();
        }
    }

    /// Whether the stream is stale now (no valid sample for the staleness limit).
    pub fn is_stale(&self) -> bool {
        self.silent_for(Instant::now()) >= self.stale_after
    }

    /// Running counts.
    pub fn stats(&self) -> SubscriberStats {
        self.stats
    }

    /// Number of publishers currently connected to the service.
    pub fn publisher_count(&self) -> usize {
        self.endpoints
            .pubsub
            .dynamic_config()
            .number_of_publishers()
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.endpoints.name
    }
}

/// Publisher of tip samples (the tracker side).
pub type TipPublisher<S> = Publisher<S, TipSample>;
/// Subscriber of tip samples (the controller side).
pub type TipSubscriber<S> = Subscriber<S, TipSample>;
/// Publisher of operator commands.
pub type OperatorPublisher<S> = Publisher<S, OperatorCommand>;
/// Subscriber of operator commands.
pub type OperatorSubscriber<S> = Subscriber<S, OperatorCommand>;
/// Publisher of controller status.
pub type StatusPublisher<S> = Publisher<S, ControllerStatus>;
/// Subscriber of controller status.
pub type StatusSubscriber<S> = Subscriber<S, ControllerStatus>;
