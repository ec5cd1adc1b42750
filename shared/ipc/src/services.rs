//! Service names, QoS and open-or-create helpers.
//!
//! Every data service `wheretomap/X` is paired with an event service of the same name: the
//! writer publishes a sample and then notifies; readers sleep in a WaitSet on the listener.

use core::fmt::Debug;
use core::mem::MaybeUninit;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use wtm_belief::BeliefCell;

use crate::payload::{BeliefHeader, IpcCell, Versioned, ZeroInit, write_cells};
use crate::{IpcError, IpcNode, IpcService};

/// Quality of service of one publish-subscribe service. When a service already exists these
/// are minimum requirements: opening fails if the existing service offers less.
///
/// Shared memory per live publisher is
/// `samples * chunk`, with `samples = max_subscribers * (subscriber_max_buffer_size +
/// subscriber_max_borrowed_samples) + history_size + publisher_max_loaned_samples`
/// (iceoryx2 0.10 `required_amount_of_samples_per_data_segment`) and
/// `chunk = 48 (iceoryx2 header) + user header + payload` rounded to the alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    /// Samples a late-joining subscriber can get from the publisher's history.
    pub history_size: usize,
    /// Per-subscriber receive buffer.
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples a publisher may have loaned at once.
    pub publisher_max_loaned_samples: usize,
    /// Maximum publishers (a restarted process needs a slot until its dead predecessor is
    /// cleaned up).
    pub max_publishers: usize,
    /// Maximum subscribers.
    pub max_subscribers: usize,
    /// Maximum nodes that may open the service.
    pub max_nodes: usize,
    /// When a subscriber's buffer is full: `true` replaces its oldest sample, `false` applies
    /// the publisher's backpressure (retry until delivered: nothing is lost).
    pub enable_safe_overflow: bool,
}

impl PubSubQos {
    /// Worst-case number of samples one publisher preallocates.
    pub const fn samples_per_publisher(&self) -> usize {
        self.max_subscribers * (self.subscriber_max_buffer_size + self.subscriber_max_borrowed_samples)
            + self.history_size
            + self.publisher_max_loaned_samples
    }
}

/// Quality of service of the event service paired with each data service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    /// Maximum notifiers.
    pub max_notifiers: usize,
    /// Maximum listeners.
    pub max_listeners: usize,
    /// Maximum nodes.
    pub max_nodes: usize,
}

/// A data service: its name (also the name of its event service) and QoS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSpec {
    /// Service name, e.g. `wheretomap/belief`.
    pub name: &'static str,
    /// Publish-subscribe QoS.
    pub qos: PubSubQos,
}

/// QoS of every paired event service.
pub const EVENT_QOS: EventQos = EventQos { max_notifiers: 8, max_listeners: 8, max_nodes: 16 };

const MAX_NODES: usize = 16;

/// Rover paths each subscriber of [`ROVER_PATH`] buffers (see there why 16).
pub const ROVER_PATH_BUFFER: usize = 16;

/// Fused belief: map-fusion -> rover-nav, copter-sched, tools. Payload `[IpcCell]`, header
/// [`BeliefHeader`]. History 1 so a (re)started reader gets the current belief at once.
/// 10 samples per publisher (7.68 MB each for 800x800: 640,000 cells of 12 bytes).
pub const BELIEF: ServiceSpec = ServiceSpec {
    name: "wheretomap/belief",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: 1,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        // rover-nav, copter-sched, two readers (status, inject, a Python client), and one slot
        // for a crashed reader's port until the supervisor has cleaned its dead node.
        max_subscribers: 5,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    },
};

/// Predicted belief: map-fusion -> rover-nav (+1 observer). No history: it answers a plan the
/// reader is already waiting for. 5 samples per publisher.
pub const PREDICTED_BELIEF: ServiceSpec = ServiceSpec {
    name: "wheretomap/predicted_belief",
    qos: PubSubQos {
        history_size: 0,
        subscriber_max_buffer_size: 1,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 2,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    },
};

/// Copter measurements: injector / copter -> map-fusion (+1 recorder). No safe overflow: a
/// full buffer blocks the injector instead of dropping a measurement (each one is fused
/// exactly once, in order). 35 samples per publisher (192 KiB each).
pub const MEASUREMENTS: ServiceSpec = ServiceSpec {
    name: "wheretomap/measurements",
    qos: PubSubQos {
        history_size: 0,
        subscriber_max_buffer_size: 16,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 2,
        max_nodes: MAX_NODES,
        enable_safe_overflow: false,
    },
};

/// Most measurements one sender (an injector, a copter) keeps sent and unanswered: it sends
/// the next only when an answer comes back. Bounds what a map-fusion crash can lose (so what
/// must be resent), and, with [`ACK_BUFFER`], keeps every answer in the senders' buffers.
pub const MAX_UNANSWERED: usize = 8;

/// Answers each subscriber of [`MEASUREMENT_ACK`] buffers. map-fusion's answers go to every
/// subscriber, so one sees the answers to every sender's measurements: 64 holds the full
/// windows of [`MAX_UNANSWERED`] of 7 senders and a READY, and with safe overflow the
/// oldest answer would be dropped only beyond that.
pub const ACK_BUFFER: usize = 64;

/// Measurement acknowledgements: map-fusion -> injectors, tools.
pub const MEASUREMENT_ACK: ServiceSpec = ServiceSpec {
    name: "wheretomap/measurement_ack",
    qos: PubSubQos {
        history_size: 0,
        subscriber_max_buffer_size: ACK_BUFFER,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    },
};

/// Rover path: rover-nav -> copter-sched, tools. 70 samples per publisher (32 KiB each,
/// 2.3 MB).
///
/// Each subscriber buffers 16 paths. A reader that records every path (the launcher, which
/// needs the one on the prior and the converged one) may fall behind while the machine is
/// loaded, and with safe overflow a full buffer drops the oldest path: with a buffer of 2, a
/// launcher stalled for a single iteration loses the path on the prior. rover-nav publishes
/// at most one path per iteration (each needs a
/// copter plan and a predicted belief first), so 16 covers a stall of 14 iterations; the
/// launcher names a lost path (rover paths are numbered without gaps) rather than
/// mistaking it for an unreachable goal.
pub const ROVER_PATH: ServiceSpec = ServiceSpec {
    name: "wheretomap/rover_path",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: ROVER_PATH_BUFFER,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    },
};

/// Copter plan: copter-sched -> map-fusion, tools.
pub const COPTER_PLAN: ServiceSpec = ServiceSpec {
    name: "wheretomap/copter_plan",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: 2,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    },
};

/// Heartbeats: every process -> supervisor, status tool.
pub const HEARTBEAT: ServiceSpec = ServiceSpec {
    name: "wheretomap/heartbeat",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: 16,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 8,
        max_subscribers: 4,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    },
};

/// Supervisor status: supervisor -> `wheretomap status`, tools. History 1 so a reader that
/// opens late gets the latest status at the supervisor's next publish. Not in
/// [`ALL_SERVICES`] (its type is [`crate::SupervisorStatus`]); the supervisor creates it.
pub const SUPERVISOR_STATUS: ServiceSpec = ServiceSpec {
    name: "wheretomap/supervisor_status",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: 1,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: MAX_NODES,
        enable_safe_overflow: true,
    },
};

/// All data services (each has an event service of the same name).
pub const ALL_SERVICES: [ServiceSpec; 7] =
    [BELIEF, PREDICTED_BELIEF, MEASUREMENTS, MEASUREMENT_ACK, ROVER_PATH, COPTER_PLAN, HEARTBEAT];

/// Port factory of a belief slice service.
pub type BeliefService = PubSubFactory<IpcService, [IpcCell], BeliefHeader>;
/// Publisher of a belief slice service.
pub type BeliefPublisher = Publisher<IpcService, [IpcCell], BeliefHeader>;
/// Subscriber of a belief slice service.
pub type BeliefSubscriber = Subscriber<IpcService, [IpcCell], BeliefHeader>;
/// A received belief sample (the cells stay in shared memory while it is held).
pub type BeliefSample = Sample<IpcService, [IpcCell], BeliefHeader>;
/// Port factory of a fixed-size service with payload `T`.
pub type TypedService<T> = PubSubFactory<IpcService, T, ()>;
/// Publisher of a fixed-size payload `T`.
pub type TypedPublisher<T> = Publisher<IpcService, T, ()>;
/// Subscriber of a fixed-size payload `T`.
pub type TypedSubscriber<T> = Subscriber<IpcService, T, ()>;
/// Port factory of an event service.
pub type EventService = EventFactory<IpcService>;

pub(crate) fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name)
        .map_err(|e| IpcError::InvalidName { name: name.to_string(), detail: format!("{e:?}") })
}

macro_rules! apply_qos {
    ($b:expr, $q:expr) => {
        $b.history_size($q.history_size)
            .subscriber_max_buffer_size($q.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples($q.subscriber_max_borrowed_samples)
            .max_publishers($q.max_publishers)
            .max_subscribers($q.max_subscribers)
            .max_nodes($q.max_nodes)
            .enable_safe_overflow($q.enable_safe_overflow)
    };
}

/// An open-or-create error that says the service's creation never finished.
trait CreationHangs {
    fn hangs_in_creation(&self) -> bool;
}

impl CreationHangs for PublishSubscribeOpenOrCreateError {
    fn hangs_in_creation(&self) -> bool {
        matches!(
            self,
            Self::PublishSubscribeOpenError(PublishSubscribeOpenError::HangsInCreation)
                | Self::PublishSubscribeCreateError(PublishSubscribeCreateError::HangsInCreation)
        )
    }
}

impl CreationHangs for EventOpenOrCreateError {
    fn hangs_in_creation(&self) -> bool {
        matches!(self, Self::EventOpenError(EventOpenError::HangsInCreation))
    }
}

/// Open-or-create attempts that may find a service's creation unfinished before its remains
/// are removed (each attempt waits the domain's creation timeout first).
const CREATION_ATTEMPTS: usize = 2;

/// Runs `open` (an `open_or_create` of service `name`), recovering from an abandoned creation.
///
/// A process killed while it creates a service, between creating the service's static
/// configuration (a file, mode 0600 while it is being written) and writing it, leaves the
/// service "in creation" for good: iceoryx2 makes every later open wait the domain's
/// creation timeout and then fail with `HangsInCreation`, and neither its dead-node cleanup
/// nor `force_remove_service` removes an unwritten configuration (both read it as "no such
/// service"), so restarting the processes never recovers (seen in the SIGKILL campaign
/// test: the set restarted two processes 60 times in a minute). A creation takes
/// microseconds, so one still unfinished after [`CREATION_ATTEMPTS`] timeouts in a row is
/// taken as abandoned: its file is removed, if it is still unwritten, and the service is
/// opened or created once more.
fn open_or_recover<T, E: CreationHangs>(
    node: &IpcNode,
    name: &ServiceName,
    pattern: MessagingPattern,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, E> {
    for _ in 0..CREATION_ATTEMPTS {
        match open() {
            Err(e) if e.hangs_in_creation() => continue,
            other => return other,
        }
    }
    remove_abandoned_creation(node.config(), name, pattern);
    open()
}

/// Removes the static configuration of service `name` if it is still unwritten (mode 0600,
/// iceoryx2's mark of a creation in progress). Only for a creation known to be abandoned
/// ([`open_or_recover`]).
fn remove_abandoned_creation(
    config: &iceoryx2::config::Config,
    name: &ServiceName,
    pattern: MessagingPattern,
) {
    use iceoryx2::service::Service;
    use iceoryx2::service::service_hash::ServiceHash;
    use iceoryx2_cal::named_concept::{NamedConceptConfiguration, NamedConceptMgmt};
    use std::os::unix::fs::PermissionsExt;

    type Static = <IpcService as Service>::StaticStorage;
    let g = &config.global;
    let hash = ServiceHash::new::<<IpcService as Service>::ServiceNameHasher>(name, pattern);
    let Ok(file) = FileName::new(hash.as_str().as_bytes()) else { return };
    let mut dir = *g.root_path();
    if dir.add_path_entry(&g.service.directory).is_err() {
        return;
    }
    // The configuration iceoryx2 gives its static storage (`config_scheme`).
    let cfg = <Static as NamedConceptMgmt>::Configuration::default()
        .prefix(&g.prefix)
        .suffix(&g.service.static_config_storage_suffix)
        .path_hint(&dir);
    let path = cfg.path_for(&file).to_string();
    if std::fs::metadata(&path).is_ok_and(|m| m.permissions().mode() & 0o777 == 0o600) {
        // SAFETY: the configuration has stayed unwritten for several creation timeouts, so
        // its creator is gone; no process can have opened a service whose configuration it
        // cannot read.
        let _ = unsafe { <Static as NamedConceptMgmt>::remove_cfg(&file, &cfg) };
    }
}

/// Opens or creates a belief slice service (`BELIEF` or `PREDICTED_BELIEF`).
pub fn open_belief_service(node: &IpcNode, spec: &ServiceSpec) -> Result<BeliefService, IpcError> {
    let name = service_name(spec.name)?;
    open_or_recover(node, &name, MessagingPattern::PublishSubscribe, || {
        let b = node.service_builder(&name).publish_subscribe::<[IpcCell]>().user_header::<BeliefHeader>();
        apply_qos!(b, spec.qos).open_or_create()
    })
    .map_err(|e| IpcError::OpenService { service: spec.name, source: e })
}

/// Creates a belief publisher whose samples hold exactly `cell_count` cells (the grid size),
/// with static allocation: loaning more fails instead of reallocating.
pub fn belief_publisher(
    service: &BeliefService,
    spec: &ServiceSpec,
    cell_count: usize,
) -> Result<BeliefPublisher, IpcError> {
    service
        .publisher_builder()
        .initial_max_slice_len(cell_count)
        .allocation_strategy(AllocationStrategy::Static)
        .max_loaned_samples(spec.qos.publisher_max_loaned_samples)
        .create()
        .map_err(|e| IpcError::CreatePublisher { service: spec.name, source: e })
}

/// Creates a belief subscriber (history request = the service's history size).
pub fn belief_subscriber(service: &BeliefService, spec: &ServiceSpec) -> Result<BeliefSubscriber, IpcError> {
    service
        .subscriber_builder()
        .buffer_size(spec.qos.subscriber_max_buffer_size)
        .history_request(spec.qos.history_size)
        .create()
        .map_err(|e| IpcError::CreateSubscriber { service: spec.name, source: e })
}

/// Loans a belief sample of `header.cell_count()` cells, sets the header, lets `fill` write
/// every cell in place and sends it. `fill` must initialise every element (use
/// [`crate::fill_cells`] / [`crate::write_cells`]); it returns `false` to abort (nothing sent).
pub fn send_belief_with(
    publisher: &BeliefPublisher,
    header: &BeliefHeader,
    fill: impl FnOnce(&mut [MaybeUninit<IpcCell>]) -> bool,
) -> Result<bool, IpcError> {
    let n = header.cell_count();
    let mut sample = publisher.loan_slice_uninit(n).map_err(|e| IpcError::Loan { source: e })?;
    crate::count_loan();
    *sample.user_header_mut() = *header;
    let cells = sample.payload_mut();
    if cells.len() != n || !fill(cells) {
        return Ok(false);
    }
    // SAFETY: `fill` returned true, which by contract means it initialised every element.
    let sample = unsafe { sample.assume_init() };
    sample.send().map_err(|e| IpcError::Send { source: e })?;
    Ok(true)
}

/// Copies `cells` (must be `header.cell_count()` long) into a loaned sample and sends it.
pub fn send_belief(
    publisher: &BeliefPublisher,
    header: &BeliefHeader,
    cells: &[BeliefCell],
) -> Result<(), IpcError> {
    if cells.len() != header.cell_count() {
        return Err(IpcError::LengthMismatch { expected: header.cell_count(), actual: cells.len() });
    }
    send_belief_with(publisher, header, |dst| write_cells(dst, cells)).map(|_| ())
}

/// Checks a received belief: header version and that the slice has `width * height` cells.
pub fn check_belief(sample: &BeliefSample) -> Result<(), IpcError> {
    let h = sample.user_header();
    if !h.is_current_version() {
        return Err(IpcError::VersionMismatch { expected: BeliefHeader::VERSION, actual: h.version });
    }
    if sample.payload().len() != h.cell_count() {
        return Err(IpcError::LengthMismatch { expected: h.cell_count(), actual: sample.payload().len() });
    }
    Ok(())
}

/// Holds the newest valid belief `sub` has waiting in `held`: one whose [`check_belief`]
/// passes and whose slice has `cells` cells. A subscriber may borrow one sample at a time, so
/// the held one is released only when a newer one is waiting. `taken` sees every sample
/// taken, in order; the return value counts those ignored (wrong version or size), for the
/// caller to log.
pub fn hold_newest_belief(
    sub: &BeliefSubscriber,
    held: &mut Option<BeliefSample>,
    cells: usize,
    mut taken: impl FnMut(&BeliefSample),
) -> usize {
    let mut ignored = 0;
    while sub.has_samples().unwrap_or(false) {
        *held = None;
        match sub.receive() {
            Ok(Some(s)) if check_belief(&s).is_ok() && s.payload().len() == cells => {
                taken(&s);
                *held = Some(s);
            }
            Ok(Some(_)) => ignored += 1,
            _ => break,
        }
    }
    ignored
}

/// Opens or creates a fixed-size service with payload `T` and no user header.
pub fn open_service<T: Debug + ZeroCopySend>(
    node: &IpcNode,
    spec: &ServiceSpec,
) -> Result<TypedService<T>, IpcError> {
    let name = service_name(spec.name)?;
    open_or_recover(node, &name, MessagingPattern::PublishSubscribe, || {
        let b = node.service_builder(&name).publish_subscribe::<T>();
        apply_qos!(b, spec.qos).open_or_create()
    })
    .map_err(|e| IpcError::OpenService { service: spec.name, source: e })
}

/// Creates a publisher on a fixed-size service.
pub fn create_publisher<T: Debug + ZeroCopySend>(
    service: &TypedService<T>,
    spec: &ServiceSpec,
) -> Result<TypedPublisher<T>, IpcError> {
    service
        .publisher_builder()
        .max_loaned_samples(spec.qos.publisher_max_loaned_samples)
        .create()
        .map_err(|e| IpcError::CreatePublisher { service: spec.name, source: e })
}

/// Creates a subscriber on a fixed-size service.
pub fn create_subscriber<T: Debug + ZeroCopySend>(
    service: &TypedService<T>,
    spec: &ServiceSpec,
) -> Result<TypedSubscriber<T>, IpcError> {
    service
        .subscriber_builder()
        .buffer_size(spec.qos.subscriber_max_buffer_size)
        .history_request(spec.qos.history_size)
        .create()
        .map_err(|e| IpcError::CreateSubscriber { service: spec.name, source: e })
}

/// Loans a sample of a (possibly large) fixed-size payload and zero-fills it in place, never
/// building a `T` on the stack. Write the fields through `payload_mut()`, then `send()`.
pub fn loan_zeroed<T: Debug + ZeroCopySend + ZeroInit>(
    publisher: &TypedPublisher<T>,
) -> Result<SampleMut<IpcService, T, ()>, IpcError> {
    let mut sample = publisher.loan_uninit().map_err(|e| IpcError::Loan { source: e })?;
    crate::count_loan();
    let slot: &mut MaybeUninit<T> = sample.payload_mut();
    // SAFETY: writes size_of::<T>() zero bytes into memory owned by the loaned sample.
    unsafe { core::ptr::write_bytes(slot.as_mut_ptr(), 0, 1) };
    // SAFETY: T: ZeroInit guarantees that all-zero bytes are a valid T.
    Ok(unsafe { sample.assume_init() })
}

/// Opens or creates the event service paired with a data service (same name).
pub fn open_event(node: &IpcNode, name: &'static str) -> Result<EventService, IpcError> {
    let service = service_name(name)?;
    open_or_recover(node, &service, MessagingPattern::Event, || {
        node.service_builder(&service)
            .event()
            .max_notifiers(EVENT_QOS.max_notifiers)
            .max_listeners(EVENT_QOS.max_listeners)
            .max_nodes(EVENT_QOS.max_nodes)
            .open_or_create()
    })
    .map_err(|e| IpcError::OpenEvent { service: name, source: e })
}

/// Creates a notifier on an event service.
pub fn create_notifier(event: &EventService, name: &'static str) -> Result<Notifier<IpcService>, IpcError> {
    event.notifier_builder().create().map_err(|e| IpcError::CreateNotifier { service: name, source: e })
}

/// Creates a listener on an event service.
pub fn create_listener(event: &EventService, name: &'static str) -> Result<Listener<IpcService>, IpcError> {
    event.listener_builder().create().map_err(|e| IpcError::CreateListener { service: name, source: e })
}

/// Opens the event service `name` and creates a notifier and a listener on it (mainly for
/// tests and single-process tools; a process usually needs only one side).
pub fn event_pair(
    node: &IpcNode,
    name: &'static str,
) -> Result<(Notifier<IpcService>, Listener<IpcService>), IpcError> {
    let event = open_event(node, name)?;
    Ok((create_notifier(&event, name)?, create_listener(&event, name)?))
}

/// Drains all pending notifications of a listener without blocking; returns how many
/// activations were collected.
pub fn drain_listener(listener: &Listener<IpcService>) -> Result<u64, IpcError> {
    listener.try_wait(|_| {}).map_err(|e| IpcError::ListenerWait { detail: format!("{e:?}") })
}
