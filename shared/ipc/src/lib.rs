//! # wtm-ipc
//!
//! The iceoryx2 (0.10.0) foundation of the wheretomap process set: `#[repr(C)]` payload types
//! with explicit type names ([`payload`]), service names and QoS ([`services`]), and helpers
//! for nodes, domains, WaitSets and dead-node cleanup.
//!
//! * Every test and every launch uses its own **domain**: [`config_for_domain`] returns an
//!   iceoryx2 [`Config`] whose `global.prefix` is the domain name, so all shared-memory
//!   segments and files of that run carry the prefix and never meet another run's.
//! * Large payloads are loaned uninitialised and written in place ([`send_belief_with`],
//!   [`loan_zeroed`]); nothing of grid size is built on the stack.
//! * Crashed processes are cleaned up with iceoryx2's dead-node API ([`cleanup_dead_nodes`]),
//!   never by deleting files under `/dev/shm`.
//!
//! See `docs/iceoryx2-notes.md` (the verified API) and `docs/ipc-layout.md` (the layouts).
#![deny(missing_docs)]

pub mod campaign;
pub mod payload;
pub mod services;

use core::sync::atomic::{AtomicU64, Ordering};

pub use iceoryx2;
pub use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

pub use campaign::*;
pub use payload::*;
pub use services::*;

/// The iceoryx2 service variant used everywhere (inter-process, not thread-safe ports).
pub type IpcService = ipc::Service;
/// A node of [`IpcService`].
pub type IpcNode = Node<IpcService>;
/// A WaitSet of [`IpcService`].
pub type IpcWaitSet = WaitSet<IpcService>;

/// Errors of this crate; iceoryx2's own error enums are kept as sources.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A domain name that is empty, too long or has characters other than `[A-Za-z0-9_-]`.
    #[error("invalid domain name {0:?}: use 1..=64 characters of [A-Za-z0-9_-]")]
    InvalidDomain(String),
    /// A service or node name iceoryx2 rejected.
    #[error("invalid iceoryx2 name {name:?}: {detail}")]
    InvalidName {
        /// The name.
        name: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Node creation failed.
    #[error("cannot create iceoryx2 node: {0}")]
    CreateNode(#[source] iceoryx2::node::NodeCreationFailure),
    /// Opening or creating a publish-subscribe service failed (e.g. incompatible type or QoS).
    #[error("cannot open or create service {service}: {source:?}{}", open_hint(.source))]
    OpenService {
        /// Service name.
        service: &'static str,
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
    },
    /// Opening or creating an event service failed.
    #[error("cannot open or create event service {service}: {source:?}")]
    OpenEvent {
        /// Service name.
        service: &'static str,
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::service::builder::event::EventOpenOrCreateError,
    },
    /// Publisher creation failed.
    #[error("cannot create publisher on {service}: {source:?}")]
    CreatePublisher {
        /// Service name.
        service: &'static str,
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::publisher::PublisherCreateError,
    },
    /// Subscriber creation failed.
    #[error("cannot create subscriber on {service}: {source:?}")]
    CreateSubscriber {
        /// Service name.
        service: &'static str,
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::subscriber::SubscriberCreateError,
    },
    /// Notifier creation failed.
    #[error("cannot create notifier on {service}: {source:?}")]
    CreateNotifier {
        /// Service name.
        service: &'static str,
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::notifier::NotifierCreateError,
    },
    /// Listener creation failed.
    #[error("cannot create listener on {service}: {source:?}")]
    CreateListener {
        /// Service name.
        service: &'static str,
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::listener::ListenerCreateError,
    },
    /// Loaning a sample failed (out of samples, or slice longer than the publisher's maximum).
    #[error("cannot loan sample: {source:?}")]
    Loan {
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::LoanError,
    },
    /// Sending a sample failed.
    #[error("cannot send sample: {source:?}")]
    Send {
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::SendError,
    },
    /// Receiving a sample failed.
    #[error("cannot receive sample: {source:?}")]
    Receive {
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::ReceiveError,
    },
    /// Notifying failed.
    #[error("cannot notify: {source:?}")]
    Notify {
        /// iceoryx2 error.
        #[source]
        source: iceoryx2::port::notifier::NotifierNotifyError,
    },
    /// Waiting on a listener failed.
    #[error("listener wait failed: {detail}")]
    ListenerWait {
        /// iceoryx2's reason.
        detail: String,
    },
    /// WaitSet creation, attachment or run failed.
    #[error("waitset: {detail}")]
    WaitSet {
        /// iceoryx2's reason.
        detail: String,
    },
    /// Listing nodes or services of a domain failed.
    #[error("cannot list the domain's {what}: {detail}")]
    List {
        /// `nodes` or `services`.
        what: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A payload written by a different layout version.
    #[error("payload version {actual}, expected {expected}")]
    VersionMismatch {
        /// Version this build understands.
        expected: u32,
        /// Version found in the sample.
        actual: u32,
    },
    /// A slice whose length does not match its header.
    #[error("slice length {actual}, expected {expected}")]
    LengthMismatch {
        /// Length the header implies.
        expected: usize,
        /// Length found.
        actual: usize,
    },
    /// Restricting the domain's node-counter segment to its owner failed.
    #[error("cannot make {path} owner-only: {source}")]
    RestrictSegment {
        /// The segment file.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The domain still has live nodes, so its services cannot be removed.
    #[error("domain still has {alive} live node(s)")]
    DomainInUse {
        /// Live nodes found.
        alive: usize,
    },
}

/// The longest domain name accepted (the prefix must stay a short file-name component).
pub const MAX_DOMAIN_LEN: usize = 64;

/// Checks a domain name: 1..=64 characters of `[A-Za-z0-9_-]`.
pub fn validate_domain(domain: &str) -> Result<(), IpcError> {
    let ok = !domain.is_empty()
        && domain.len() <= MAX_DOMAIN_LEN
        && domain.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok { Ok(()) } else { Err(IpcError::InvalidDomain(domain.to_string())) }
}

/// An iceoryx2 config isolated to `domain`: the defaults (not the global config, so a stray
/// `config/iceoryx2.toml` in the working directory changes nothing) with
/// `global.prefix = "<domain>_"`. All segments and files of the domain carry that prefix.
pub fn config_for_domain(domain: &str) -> Result<Config, IpcError> {
    validate_domain(domain)?;
    let mut config = Config::default();
    let prefix = format!("{domain}_");
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| IpcError::InvalidName { name: prefix.clone(), detail: format!("{e:?}") })?;
    Ok(config)
}

/// The directory that keeps a domain's state on disk (map-fusion's journal): in the temp
/// directory, `wheretomap-<domain>`. A set started again in the same domain continues from it.
pub fn domain_state_dir(domain: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("wheretomap-{domain}"))
}

/// A domain name unique on this machine for this process: `wtm_<pid>_<nanos>_<counter>`.
pub fn unique_domain_name() -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    format!("wtm_{}_{:x}_{}", std::process::id(), nanos, n)
}

/// Creates a node named `name` in the domain of `config`. With
/// `SignalHandlingMode::HandleTerminationRequests` (iceoryx2's default) `Node::wait` and
/// `WaitSet::wait_and_process` return on SIGINT/SIGTERM; pass `Disabled` when the process
/// installs its own handlers.
pub fn create_node(config: &Config, name: &str, signals: SignalHandlingMode) -> Result<IpcNode, IpcError> {
    let node_name = NodeName::new(name)
        .map_err(|e| IpcError::InvalidName { name: name.to_string(), detail: format!("{e:?}") })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(signals)
        .create::<IpcService>()
        .map_err(IpcError::CreateNode)
}

/// Creates a WaitSet.
pub fn create_waitset(signals: SignalHandlingMode) -> Result<IpcWaitSet, IpcError> {
    WaitSetBuilder::new()
        .signal_handling_mode(signals)
        .create::<IpcService>()
        .map_err(|e| IpcError::WaitSet { detail: format!("{e:?}") })
}

/// State of one node of a domain, as seen by [`list_nodes`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2's unique node id (decimal).
    pub id: String,
    /// Node name ("" when unknown).
    pub name: String,
    /// Owner process id (0 when unknown).
    pub pid: i32,
    /// `alive`, `dead`, `inaccessible` or `undefined`.
    pub state: &'static str,
}

/// Lists the nodes of a domain.
pub fn list_nodes(config: &Config) -> Result<Vec<NodeInfo>, IpcError> {
    let mut out = Vec::new();
    Node::<IpcService>::list(config, |state| {
        let (view_details, state_name) = match &state {
            NodeState::Alive(v) => (v.details().clone(), "alive"),
            NodeState::Dead(v) => (v.details().clone(), "dead"),
            NodeState::Inaccessible(_) => (None, "inaccessible"),
            NodeState::Undefined(_) => (None, "undefined"),
        };
        let (name, pid) =
            view_details.map(|d| (d.name().as_str().to_string(), d.process_id().value())).unwrap_or_default();
        out.push(NodeInfo { id: state.node_id().value().to_string(), name, pid, state: state_name });
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List { what: "nodes", detail: format!("{e:?}") })?;
    Ok(out)
}

/// The nodes of a domain that are not known dead (alive, or whose state iceoryx2 cannot
/// tell): while any is left, nothing of the domain may be removed.
pub fn live_nodes(config: &Config) -> Result<Vec<NodeInfo>, IpcError> {
    Ok(list_nodes(config)?.into_iter().filter(|n| n.state != "dead").collect())
}

/// Removes the stale resources of every dead node of the domain through iceoryx2
/// (`NodeState::Dead(view) -> view.try_remove_stale_resources()`); returns how many dead
/// nodes were cleaned. Also removes the dead nodes from their services, and a service whose
/// last owner was the dead node disappears with it.
pub fn cleanup_dead_nodes(config: &Config) -> Result<usize, IpcError> {
    let mut cleaned = 0;
    Node::<IpcService>::list(config, |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List { what: "nodes", detail: format!("{e:?}") })?;
    Ok(cleaned)
}

/// Names (and messaging pattern: `pubsub`, `event`, other) of the services of a domain.
pub fn list_services(config: &Config) -> Result<Vec<(String, &'static str)>, IpcError> {
    let mut out = Vec::new();
    IpcService::list(config, |s| {
        let pattern = match s.static_details.messaging_pattern() {
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_) => {
                "pubsub"
            }
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::Event(_) => "event",
            _ => "other",
        };
        out.push((s.static_details.name().as_str().to_string(), pattern));
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List { what: "services", detail: format!("{e:?}") })?;
    Ok(out)
}

/// What to do about an open failure a user can cause: a service created by a process of
/// another build (a changed payload layout bumps its versioned type name).
fn open_hint(
    e: &iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
) -> &'static str {
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
    };
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            PublishSubscribeOpenError::IncompatibleTypes,
        ) => {
            " (the service already exists with another payload type or version: every process of a set \
             must come from the same build; rebuild them all, e.g. `cargo build --release --workspace --bins`)"
        }
        _ => "",
    }
}

/// Samples loaned through this crate's helpers ([`send_belief_with`], [`loan_zeroed`]) in
/// this process. iceoryx2 0.10 allocates once per loan (an `Rc` of the sample's
/// bookkeeping, `port/details/chunk_mut_shared_state.rs`), so a process's allocations after
/// start-up are accounted for exactly when they equal its loans.
static LOANS: AtomicU64 = AtomicU64::new(0);

fn count_loan() {
    LOANS.fetch_add(1, Ordering::Relaxed);
}

/// Samples this process has loaned through this crate's helpers so far.
pub fn loans_made() -> u64 {
    LOANS.load(Ordering::Relaxed)
}

/// Brings every port's connections up to date with the peers that came or went. A port
/// otherwise does it lazily, on its next send or receive, and setting up a connection
/// allocates (names, shared-memory handles); the processes call this on every heartbeat so
/// that happens in idle time rather than inside a planning cycle, and so that a late reader
/// gets a publisher's history sample without waiting for the next send. Errors (a peer that
/// vanished mid-update) are left for the next call.
pub fn update_connections(ports: &[&dyn iceoryx2::port::update_connections::UpdateConnections]) {
    for port in ports {
        let _ = port.update_connections();
    }
}

/// What [`remove_domain_resources`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DomainCleanup {
    /// Dead nodes whose resources were removed.
    pub dead_nodes_cleaned: usize,
    /// Services left without any node that were force-removed.
    pub services_removed: usize,
    /// Whether the domain's persistent node-counter segment was removed.
    pub global_mgmt_removed: bool,
    /// Files of half-created dead nodes that iceoryx2 could not clean, removed by hand (see
    /// [`remove_domain_resources`], step 4).
    pub stale_node_files_removed: usize,
    /// Segments of half-created ports removed through iceoryx2's concept layer (step 5).
    pub orphan_port_segments_removed: usize,
}

/// Shutdown cleanup of a domain, through iceoryx2 (but step 4). A clean shutdown needs nothing
/// (dropping the last port/node of a service removes it); this handles the remains of crashes:
/// 1. cleans every dead node ([`cleanup_dead_nodes`]);
/// 2. if no live node is left, force-removes the services that still exist (orphans);
///    if a live node remains it returns [`IpcError::DomainInUse`] and touches nothing;
/// 3. removes the domain's persistent 16-byte node-counter segment (`*.global_mgmt`), which
///    iceoryx2 0.10 otherwise leaves in `/dev/shm` even after a clean shutdown;
/// 4. removes node files iceoryx2 cannot clean: a process killed while its node was being
///    created leaves the node's monitor files (`<prefix><node id>.node_monitor`, `_context`,
///    `_owner_lock`) and its `<node id>/` directory of tags, but not yet the node's details;
///    `Node::list` reports such a node as dead, and its `try_remove_stale_resources` fails
///    without the details, every time (the chaos test's SIGKILLs can leave these). With no live
///    node left and no process of the domain starting (see below), every remaining node file
///    with the domain's prefix is such a leftover;
/// 5. removes, through iceoryx2's concept layer (`iceoryx2-cal`'s `list_cfg` / `remove_cfg`,
///    with the names and configuration iceoryx2 uses), the listener event segments, data
///    segments and connections of the domain still left: a process killed while it was
///    creating a port leaves its segment before the port is registered anywhere, so neither
///    the dead-node cleanup nor the service removal finds it (a listener's `.event_mgmt`,
///    for one; rare).
///
/// Call it after every process of the domain has exited (the supervisor, last thing before
/// it exits; tests, at their end). After it the domain has no file in `/dev/shm` or under
/// `/tmp/iceoryx2`.
pub fn remove_domain_resources(config: &Config) -> Result<DomainCleanup, IpcError> {
    let dead_nodes_cleaned = cleanup_dead_nodes(config)?;
    let alive = live_nodes(config)?.len();
    if alive > 0 {
        return Err(IpcError::DomainInUse { alive });
    }
    let mut services = Vec::new();
    IpcService::list(config, |s| {
        let pattern = match s.static_details.messaging_pattern() {
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_) => {
                Some(MessagingPattern::PublishSubscribe)
            }
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::Event(_) => {
                Some(MessagingPattern::Event)
            }
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::RequestResponse(_) => {
                Some(MessagingPattern::RequestResponse)
            }
            iceoryx2::service::static_config::messaging_pattern::MessagingPattern::Blackboard(_) => {
                Some(MessagingPattern::Blackboard)
            }
            _ => None,
        };
        if let Some(p) = pattern {
            services.push((*s.static_details.name(), p));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List { what: "services", detail: format!("{e:?}") })?;
    let mut services_removed = 0;
    if !services.is_empty() {
        let node = create_node(config, "wtm-domain-cleanup", SignalHandlingMode::Disabled)?;
        for (name, pattern) in &services {
            // SAFETY: no live node is left in this domain (checked above), so no process uses
            // these services; they are orphans of crashed runs.
            if let Ok(true) = unsafe { node.force_remove_service(name, *pattern) } {
                services_removed += 1;
            }
        }
    }
    // iceoryx2 0.10 keeps a 16-byte persistent segment per domain
    // (`<prefix>..._node.0_10_0.global_mgmt`, the node counter) after the last node is gone.
    // Its only removal call is the `#[doc(hidden)]` `iceoryx2::testing::remove_global_mgmt_segment`.
    // SAFETY: no live node is left in this domain (checked above) and our cleanup node is
    // dropped; callers promise that no process of the domain starts concurrently.
    let global_mgmt_removed =
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<IpcService>(config) }.unwrap_or(false);
    let stale_node_files_removed = remove_stale_node_files(config);
    let orphan_port_segments_removed = remove_orphan_port_segments(config);
    Ok(DomainCleanup {
        dead_nodes_cleaned,
        services_removed,
        global_mgmt_removed,
        stale_node_files_removed,
        orphan_port_segments_removed,
    })
}

/// Step 5 of [`remove_domain_resources`] (only called with no live node left and every
/// service removed): the port segments of the domain that are still there, listed and removed
/// through iceoryx2's concept layer with the configurations iceoryx2 itself uses for them
/// (`service::config_scheme`: the domain's prefix, the suffix of the kind, the root path).
/// The listing matches the domain's prefix and the path hash after it exactly, so another
/// domain's segments are never listed. Returns how many were removed.
fn remove_orphan_port_segments(config: &Config) -> usize {
    use iceoryx2::service::Service;
    use iceoryx2_cal::named_concept::{NamedConceptConfiguration, NamedConceptMgmt};

    fn sweep<C: NamedConceptMgmt>(cfg: &C::Configuration) -> usize {
        let Ok(names) = C::list_cfg(cfg) else { return 0 };
        // SAFETY: no live node of the domain is left (the caller checked), so no process uses
        // these segments; they belong to ports that were never registered.
        names.iter().filter(|n| unsafe { C::remove_cfg(n, cfg) }.unwrap_or(false)).count()
    }
    fn cfg<C: NamedConceptMgmt>(g: &iceoryx2::config::Global, suffix: &FileName) -> C::Configuration {
        C::Configuration::default().prefix(&g.prefix).suffix(suffix).path_hint(g.root_path())
    }
    let g = &config.global;
    type Event = <IpcService as Service>::Event;
    type Data = <IpcService as Service>::SharedMemory;
    type Connection = <IpcService as Service>::Connection;
    sweep::<Event>(&cfg::<Event>(g, &g.service.event_connection_suffix))
        + sweep::<Data>(&cfg::<Data>(g, &g.service.data_segment_suffix))
        + sweep::<Connection>(&cfg::<Connection>(g, &g.service.connection_suffix))
}

/// Whether `file` (a name in a node's tag directory) is a tag file of the domain with file
/// prefix `prefix`: `<prefix>node.details`, `<prefix><hex>.service_tag` or
/// `<prefix><digits>.port_tag`. Exact, so a domain whose name extends this one's (`a` and
/// `a_b`) is not matched.
fn is_tag_file_of(file: &str, prefix: &str) -> bool {
    let Some(rest) = file.strip_prefix(prefix) else {
        return false;
    };
    if rest == "node.details" {
        return true;
    }
    let stem_is = |suffix: &str, ok: fn(u8) -> bool| {
        rest.strip_suffix(suffix).is_some_and(|stem| !stem.is_empty() && stem.bytes().all(ok))
    };
    stem_is(".service_tag", |b| b.is_ascii_hexdigit()) || stem_is(".port_tag", |b| b.is_ascii_digit())
}

/// Step 4 of [`remove_domain_resources`] (only called with no live node left): in
/// iceoryx2's node directory, removes the domain's node-monitor files (`<prefix><node
/// id>.node_monitor*`) and every node directory `<node id>/` all of whose files are the
/// domain's tag files (the directory name has no prefix, so a directory holding another
/// domain's file is left alone). A node killed while it was being created can leave either
/// part without the other: monitor files and a directory without `node.details`, or a
/// directory with `node.details` and no monitor file (which `Node::list` does not see at
/// all). Returns the files removed. Errors (a file gone meanwhile, no such directory) only
/// mean less removed.
fn remove_stale_node_files(config: &Config) -> usize {
    let dir = std::path::PathBuf::from(config.global.node_dir().to_string());
    let prefix = config.global.prefix.to_string();
    let suffix = config.global.node.monitor_suffix.to_string();
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return 0;
    };
    let mut removed = 0;
    let mut node_dirs = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if e.path().is_dir() {
            if !name.is_empty() && name.bytes().all(|b| b.is_ascii_digit()) {
                node_dirs.push(e.path());
            }
            continue;
        }
        let Some(rest) = name.strip_prefix(&prefix) else { continue };
        let Some((id, _)) = rest.split_once(&suffix) else { continue };
        if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        if std::fs::remove_file(e.path()).is_ok() {
            removed += 1;
        }
    }
    for node_dir in node_dirs {
        let Ok(files) = std::fs::read_dir(&node_dir) else { continue };
        let files: Vec<_> = files.flatten().collect();
        let ours = files
            .iter()
            .all(|f| f.path().is_file() && is_tag_file_of(&f.file_name().to_string_lossy(), &prefix));
        if !files.is_empty() && ours {
            for f in &files {
                if std::fs::remove_file(f.path()).is_ok() {
                    removed += 1;
                }
            }
            let _ = std::fs::remove_dir(&node_dir);
        }
    }
    removed
}

/// Where POSIX shared memory lives on Linux (`shm_open` names are files here).
#[cfg(target_os = "linux")]
const SHM_DIR: &str = "/dev/shm";

/// Whether `file` is the node-counter segment of the domain with file prefix `prefix`:
/// `<prefix><40 hex digits>_node.<version>.global_mgmt` (iceoryx2 0.10 hashes a fixed name).
/// Exact, so a domain whose name extends this one's (`a` and `a_b`) is not matched.
fn is_global_mgmt_of(file: &str, prefix: &str) -> bool {
    let Some(rest) = file.strip_prefix(prefix) else {
        return false;
    };
    let Some((hash, tail)) = rest.split_once('_') else {
        return false;
    };
    hash.len() == 40
        && hash.bytes().all(|b| b.is_ascii_hexdigit())
        && tail.starts_with("node.")
        && tail.ends_with(".global_mgmt")
}

/// Makes the domain's node-counter segment (`*.global_mgmt` in `/dev/shm`) owner-only (0600).
///
/// iceoryx2 0.10 creates every other file of a domain owner-only, but this 16-byte segment
/// with `enable_global_access(true)`, i.e. 0666, so any local user could rewrite the node
/// counter. Every process of a domain runs as the same user and only opens the segment once
/// it exists, so owner access is all they need. The supervisor calls this right after its
/// node (which creates the segment) exists, and every process harness after creating its
/// node (for a process started without the supervisor); a segment already owner-only is left
/// alone. Returns how many files it changed (0 or 1). Between iceoryx2 creating the segment
/// and this call the file is 0666: a window of one start-up step, not closed here. Not Linux:
/// does nothing.
pub fn restrict_global_mgmt(config: &Config) -> Result<usize, IpcError> {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::PermissionsExt;
        let prefix = config.global.prefix.to_string();
        let entries = std::fs::read_dir(SHM_DIR)
            .map_err(|source| IpcError::RestrictSegment { path: SHM_DIR.to_string(), source })?;
        let mut changed = 0;
        for entry in entries.flatten() {
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            if !is_global_mgmt_of(name, &prefix) {
                continue;
            }
            let path = entry.path();
            let to_err = |source| IpcError::RestrictSegment { path: path.display().to_string(), source };
            let mode = entry.metadata().map_err(to_err)?.permissions().mode() & 0o777;
            if mode != 0o600 {
                std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).map_err(to_err)?;
                changed += 1;
            }
        }
        Ok(changed)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = config;
        Ok(0)
    }
}

#[cfg(test)]
mod global_mgmt_name_tests {
    use super::{is_global_mgmt_of, is_tag_file_of};

    #[test]
    fn matches_only_this_domains_tag_files() {
        assert!(is_tag_file_of("d_1_node.details", "d_1_"));
        assert!(is_tag_file_of("d_1_9bf92c2b992ee0d44e8f903579ec69f1d6629699.service_tag", "d_1_"));
        assert!(is_tag_file_of("d_1_1234567.port_tag", "d_1_"));
        // Another domain whose name extends this one's.
        assert!(!is_tag_file_of("d_1_x_node.details", "d_1_"));
        assert!(!is_tag_file_of("d_1_x_1234.port_tag", "d_1_"));
        assert!(!is_tag_file_of("d_2_node.details", "d_1_"));
        assert!(!is_tag_file_of("d_1_.port_tag", "d_1_"));
    }

    #[test]
    fn matches_only_this_domains_segment() {
        let hash = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        let name = format!("wtm_1_{hash}_node.0_10_0.global_mgmt");
        assert!(is_global_mgmt_of(&name, "wtm_1_"));
        // A domain whose name extends this one's.
        assert!(!is_global_mgmt_of(&format!("wtm_1_x_{hash}_node.0_10_0.global_mgmt"), "wtm_1_"));
        // Other files of the domain.
        assert!(!is_global_mgmt_of(&format!("wtm_1_{hash}_12345.data"), "wtm_1_"));
        assert!(!is_global_mgmt_of("wtm_1_abc_node.0_10_0.global_mgmt", "wtm_1_"));
        assert!(!is_global_mgmt_of(&name, "wtm_2_"));
    }
}

/// An owned domain: its config, and on drop [`remove_domain_resources`] (errors ignored).
/// Declare it before (so it drops after) every node of the domain.
#[derive(Debug)]
pub struct DomainGuard {
    name: String,
    config: Config,
}

impl DomainGuard {
    /// Takes ownership of domain `name`.
    pub fn new(name: &str) -> Result<Self, IpcError> {
        Ok(Self { name: name.to_string(), config: config_for_domain(name)? })
    }
    /// A fresh [`unique_domain_name`] domain.
    pub fn unique() -> Result<Self, IpcError> {
        Self::new(&unique_domain_name())
    }
    /// The domain name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The domain's config.
    pub fn config(&self) -> &Config {
        &self.config
    }
    /// The file prefix of every resource of the domain (`"<name>_"`).
    pub fn prefix(&self) -> String {
        format!("{}_", self.name)
    }
}

impl Drop for DomainGuard {
    fn drop(&mut self) {
        let _ = remove_domain_resources(&self.config);
    }
}
