//! A crashed process leaves a dead node; iceoryx2's dead-node API cleans it, and
//! `remove_domain_resources` leaves nothing of the domain behind.

mod common;

use std::process::Command;

use wtm_ipc::iceoryx2::prelude::*;
use wtm_ipc::*;

const CHILD_ENV: &str = "WTM_IPC_TEST_CHILD_DOMAIN";

/// Child half: only does something when re-executed by `crashed_node_is_cleaned_up`.
#[test]
fn child_creates_services_then_aborts() {
    let Ok(domain) = std::env::var(CHILD_ENV) else { return };
    let config = config_for_domain(&domain).expect("config");
    let node = create_node(&config, "doomed", SignalHandlingMode::Disabled).expect("node");
    let service = open_belief_service(&node, &BELIEF).expect("service");
    let publisher = belief_publisher(&service, &BELIEF, 1024).expect("publisher");
    let (_n, _l) = event_pair(&node, BELIEF.name).expect("event");
    let header =
        BeliefHeader { version: BeliefHeader::VERSION, seq: 1, width: 32, height: 32, ..Default::default() };
    send_belief_with(&publisher, &header, |d| {
        fill_cells(d, |_| wtm_belief::BeliefCell::prior(1.0, 1.0));
        true
    })
    .expect("send");
    std::process::abort();
}

#[test]
fn crashed_node_is_cleaned_up() {
    let guard = DomainGuard::unique().expect("domain");
    let exe = std::env::current_exe().expect("exe");
    let status = Command::new(exe)
        .args(["--exact", "child_creates_services_then_aborts", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, guard.name())
        .stdout(std::process::Stdio::null())
        .status()
        .expect("spawn child");
    assert!(!status.success(), "child should have aborted");

    let nodes = list_nodes(guard.config()).expect("list");
    assert_eq!(nodes.len(), 1, "{nodes:?}");
    assert_eq!(nodes[0].state, "dead");
    assert_eq!(nodes[0].name, "doomed");
    assert!(!common::domain_files(&guard.prefix()).is_empty());
    let services = list_services(guard.config()).expect("services");
    assert!(services.iter().any(|(n, p)| n == BELIEF.name && *p == "pubsub"), "{services:?}");

    assert_eq!(cleanup_dead_nodes(guard.config()).expect("cleanup"), 1);
    assert!(list_nodes(guard.config()).expect("list").is_empty());
    // the dead node was the services' only owner, so they went with it
    assert!(list_services(guard.config()).expect("services").is_empty());

    let report = remove_domain_resources(guard.config()).expect("remove");
    assert_eq!(report.dead_nodes_cleaned, 0);
    let left = common::domain_files(&guard.prefix());
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// A process killed while its node is being created leaves the node's monitor files and its
/// directory of tags but no details, a dead node iceoryx2 cannot clean:
/// `remove_domain_resources` removes its files (and only the domain's own). The files are laid
/// out as such a chaos run left them.
#[test]
fn half_created_node_files_are_removed() {
    let domain = unique_domain_name();
    let other = format!("{domain}_x");
    let config = config_for_domain(&domain).expect("config");
    let other_config = config_for_domain(&other).expect("config");
    let dir = std::path::PathBuf::from(config.global.node_dir().to_string());
    std::fs::create_dir_all(&dir).expect("node dir");
    let plant = |prefix: &str, id: &str| {
        use std::os::unix::fs::PermissionsExt;
        // As iceoryx2 leaves them: an unlocked state file and owner lock, and the context
        // finalised (read-only) with the 16-byte id of a process that is gone, so the node
        // reads as dead; no `node.details` in the tag directory.
        for (suffix, bytes) in
            [(".node_monitor", 0usize), (".node_monitor_context", 16), (".node_monitor_owner_lock", 0)]
        {
            let path = dir.join(format!("{prefix}{id}{suffix}"));
            std::fs::write(&path, vec![0u8; bytes]).expect("monitor file");
            let mode = if bytes == 16 { 0o400 } else { 0o600 };
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).expect("mode");
        }
        std::fs::create_dir_all(dir.join(id)).expect("tag dir");
        std::fs::write(
            dir.join(id).join(format!("{prefix}9bf92c2b992ee0d44e8f903579ec69f1d6629699.service_tag")),
            b"",
        )
        .expect("tag");
    };
    let (prefix, other_prefix) = (format!("{domain}_"), format!("{other}_"));
    // Node ids no other run uses (iceoryx2's are 31-digit numbers; the tag directories have
    // no domain prefix, so a shared id would mix runs).
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    let (id, other_id) = (
        format!("9{:010}{nanos:020}", std::process::id()),
        format!("8{:010}{nanos:020}", std::process::id()),
    );
    plant(&prefix, &id);
    plant(&other_prefix, &other_id);
    assert_eq!(
        common::domain_files(&prefix).len(),
        8,
        "planted (the other domain's names extend this one's)"
    );

    // (iceoryx2's own dead-node cleanup may take some of the files before it fails.)
    let cleanup = remove_domain_resources(&config).expect("no live node");
    assert!(cleanup.stale_node_files_removed >= 3, "{cleanup:?}");
    assert!(!dir.join(&id).exists(), "the node's tag directory is gone");
    let left = common::domain_files(&other_prefix);
    assert_eq!(left.len(), 4, "the other domain's files are untouched: {left:?}");
    let left: Vec<_> =
        common::domain_files(&prefix).into_iter().filter(|(p, _)| !p.contains(&other_prefix)).collect();
    assert!(left.is_empty(), "files of the domain left: {left:?}");

    let cleanup = remove_domain_resources(&other_config).expect("no live node");
    assert!(cleanup.stale_node_files_removed >= 3, "{cleanup:?}");
    assert!(common::domain_files(&other_prefix).is_empty());
    assert!(!dir.join(&other_id).exists(), "the other node's tag directory is gone");
}

/// The other half: a node killed after it wrote its details into its directory but before
/// its monitor files existed leaves the directory alone (`Node::list` does not see it); it is
/// removed too, and a directory with another domain's file in it is not.
#[test]
fn a_node_directory_without_monitor_files_is_removed() {
    let domain = unique_domain_name();
    let config = config_for_domain(&domain).expect("config");
    let dir = std::path::PathBuf::from(config.global.node_dir().to_string());
    std::fs::create_dir_all(&dir).expect("node dir");
    let prefix = format!("{domain}_");
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    let (ours, mixed) = (
        format!("7{:010}{nanos:020}", std::process::id()),
        format!("6{:010}{nanos:020}", std::process::id()),
    );
    for id in [&ours, &mixed] {
        std::fs::create_dir_all(dir.join(id)).expect("tag dir");
        std::fs::write(dir.join(id).join(format!("{prefix}node.details")), b"details").expect("details");
    }
    let foreign = dir.join(&mixed).join(format!("{prefix}x_node.details"));
    std::fs::write(&foreign, b"another domain's").expect("foreign");
    let cleanup = remove_domain_resources(&config).expect("no live node");
    assert!(cleanup.stale_node_files_removed >= 1, "{cleanup:?}");
    assert!(!dir.join(&ours).exists(), "the orphan directory is gone");
    assert!(foreign.exists(), "a directory holding another domain's file is left alone");
    let _ = std::fs::remove_dir_all(dir.join(&mixed));
}

/// A process killed while it creates a service leaves the service's static configuration
/// created but never written (mode 0600, empty): iceoryx2 then fails every open with
/// `HangsInCreation` and its dead-node cleanup cannot remove it. The open helpers take a
/// creation still unfinished after two creation timeouts as abandoned, remove it and open
/// the service.
#[test]
fn abandoned_service_creation_is_recovered() {
    use std::os::unix::fs::PermissionsExt;

    let guard = DomainGuard::unique().expect("domain");
    let mut config = guard.config().clone();
    config.global.creation_timeout = std::time::Duration::from_millis(20);
    let before: Vec<String> = common::domain_files(&guard.prefix()).into_iter().map(|f| f.0).collect();
    // Where the service's static configuration lives: create the service once, then drop it.
    let static_config = {
        let node = create_node(&config, "creator", SignalHandlingMode::Disabled).expect("node");
        let _service = open_service::<RoverPath>(&node, &ROVER_PATH).expect("service");
        let _event = open_event(&node, ROVER_PATH.name).expect("event");
        let files = common::domain_files(&guard.prefix());
        let new: Vec<String> = files.into_iter().map(|f| f.0).filter(|f| !before.contains(f)).collect();
        let suffix = config.global.service.static_config_storage_suffix.to_string();
        let statics: Vec<&String> = new.iter().filter(|f| f.ends_with(&suffix)).collect();
        assert_eq!(statics.len(), 2, "static configurations (pub-sub and event): {new:?}");
        statics.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    // What a SIGKILL between creating and writing them leaves behind.
    for path in &static_config {
        assert!(!std::path::Path::new(path).exists(), "the service outlived its node: {path}");
        std::fs::write(path, b"").expect("write");
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).expect("chmod");
    }
    let node = create_node(&config, "next", SignalHandlingMode::Disabled).expect("node");
    let service =
        open_service::<RoverPath>(&node, &ROVER_PATH).expect("the abandoned pub-sub creation is recovered");
    let event = open_event(&node, ROVER_PATH.name).expect("the abandoned event creation is recovered");
    let publisher = create_publisher(&service, &ROVER_PATH).expect("publisher");
    let subscriber = create_subscriber(&service, &ROVER_PATH).expect("subscriber");
    let sample = loan_zeroed(&publisher).expect("loan");
    sample.send().expect("send");
    assert!(subscriber.receive().expect("receive").is_some(), "the recovered service carries samples");
    drop((subscriber, publisher, event, service, node));
    let report = remove_domain_resources(&config).expect("remove");
    assert_eq!(report.dead_nodes_cleaned, 0);
    let left = common::domain_files(&guard.prefix());
    assert!(left.is_empty(), "left behind: {left:?}");
}
