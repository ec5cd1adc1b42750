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
        fill_cells(d, |_| wtm_belief::BeliefCell { mean: 1.0, var: 1.0 });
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
