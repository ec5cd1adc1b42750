//! Publishes one small belief (8 x 4 cells, seq 1) into `--domain NAME` and keeps it available
//! as history for late subscribers for a few seconds. Used to check foreign-language clients:
//! `cargo run -p wtm-ipc --example belief_demo_publisher -- DOMAIN [SECONDS]`.

use std::time::{Duration, Instant};

use wtm_ipc::iceoryx2::port::update_connections::UpdateConnections;
use wtm_ipc::iceoryx2::prelude::*;
use wtm_ipc::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let domain = args.next().ok_or("usage: belief_demo_publisher DOMAIN [SECONDS]")?;
    let secs: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(5);
    let guard = DomainGuard::new(&domain)?;
    {
        let node = create_node(guard.config(), "belief-demo", SignalHandlingMode::HandleTerminationRequests)?;
        let service = open_belief_service(&node, &BELIEF)?;
        let publisher = belief_publisher(&service, &BELIEF, 32)?;
        let notifier = create_notifier(&open_event(&node, BELIEF.name)?, BELIEF.name)?;
        let header = BeliefHeader {
            version: BeliefHeader::VERSION,
            seq: 1,
            source_measurement_seq: 0,
            width: 8,
            height: 4,
            resolution_m: 0.2,
            origin_x_m: 1.5,
            origin_y_m: -2.0,
            ..Default::default()
        };
        send_belief_with(&publisher, &header, |d| {
            fill_cells(d, |i| wtm_belief::BeliefCell::prior(i as f32, 0.5));
            true
        })?;
        notifier.notify().map_err(|e| IpcError::Notify { source: e })?;
        println!("published belief seq 1 (8x4) in domain {domain}");
        let end = Instant::now() + Duration::from_secs(secs);
        while Instant::now() < end && node.wait(Duration::from_millis(50)).is_ok() {
            // deliver the history sample to subscribers that connected since
            let _ = publisher.update_connections();
        }
    }
    Ok(())
}
