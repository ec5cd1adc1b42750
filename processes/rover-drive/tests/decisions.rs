//! rover-drive's decisions without IPC: the belief log, the send rules and what map-fusion's
//! answers mean, the measurements it writes (map-fusion's own checks accept them), and the
//! saved progress (exact, atomic, refused for another campaign).

use std::path::Path;
use std::time::{Duration, Instant};

use rover_drive::{AckEvent, BeliefLog, RESEND_AFTER, SavedError, SavedProgress, Sender, write_measurement};
use wtm_campaign::{CampaignSettings, DecidedSortie, Phase, Policy, Progress, campaign_mask, plan_rover};
use wtm_ipc::{AckReason, AckStatus, CopterMeasurement, MeasurementAck};
use wtm_journal::JournalOptions;
use wtm_mission::{MissionSetup, Overrides};

fn small() -> MissionSetup {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml");
    MissionSetup::load(&path, &Overrides::default()).expect("small scenario")
}

#[test]
fn the_belief_log_names_the_measurements_of_a_belief() {
    let mut log = BeliefLog::default();
    assert_eq!(log.version_of(5), None);
    log.record(5, 0);
    log.record(9, 3);
    assert_eq!((log.version_of(5), log.version_of(9), log.version_of(0)), (Some(0), Some(3), None));
    for k in 0..100 {
        log.record(100 + k, k);
    }
    assert_eq!(log.version_of(5), None, "old beliefs are forgotten");
    assert_eq!(log.version_of(199), Some(99));
}

fn ack(status: AckStatus, seq: u64, reason: AckReason, next_seq: u64) -> MeasurementAck {
    MeasurementAck::new(status, seq, reason, next_seq)
}

#[test]
fn one_measurement_at_a_time_resent_when_needed() {
    let mut s = Sender::default();
    let t = Instant::now();
    assert!(!s.want_send(None, t), "nothing pending");
    assert!(s.want_send(Some(3), t), "a new one is sent at once");
    s.on_sent(3, t);
    assert!(!s.want_send(Some(3), t + Duration::from_millis(10)), "answered or overdue only");
    assert!(s.want_send(Some(3), t + RESEND_AFTER), "overdue: sent again");
    s.on_sent(3, t + RESEND_AFTER);
    // Answers to other seqs, and RETRY not durable, change nothing.
    assert_eq!(s.on_ack(&ack(AckStatus::Fused, 2, AckReason::Ok, 3)), AckEvent::Nothing);
    assert_eq!(s.on_ack(&ack(AckStatus::Retry, 3, AckReason::NotDurable, 3)), AckEvent::Nothing);
    // A (re)started map-fusion: sent again at once.
    assert_eq!(s.on_ack(&ack(AckStatus::Ready, 0, AckReason::Ok, 3)), AckEvent::Nothing);
    assert!(s.want_send(Some(3), t + RESEND_AFTER));
    s.on_sent(3, t + RESEND_AFTER);
    assert_eq!(s.on_ack(&ack(AckStatus::AlreadyFused, 3, AckReason::Ok, 4)), AckEvent::Fused(3));
    assert_eq!(s.sends(), 3);
    // Refusals and a journal without the campaign's measurements stop the campaign.
    assert!(s.want_send(Some(4), t));
    assert_eq!(
        s.on_ack(&ack(AckStatus::Rejected, 4, AckReason::SeqReused, 5)),
        AckEvent::Refused(4, AckReason::SeqReused)
    );
    assert_eq!(
        s.on_ack(&ack(AckStatus::Ready, 0, AckReason::Ok, 2)),
        AckEvent::Mismatch { next_seq: 2, pending: 4 }
    );
    assert_eq!(
        s.on_ack(&ack(AckStatus::Retry, 4, AckReason::SeqGap, 1)),
        AckEvent::Mismatch { next_seq: 1, pending: 4 }
    );
}

/// Runs a greedy campaign of the small scenario to its first sortie and its first drive,
/// writes each measurement as rover-drive sends it, and has map-fusion's decisions (no IPC)
/// judge them: every one is fused, and the fused belief is the campaign's own.
#[test]
fn the_measurements_are_what_map_fusion_fuses() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    let dir = std::env::temp_dir().join(format!("wtm-rover-drive-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut fusion, _) =
        map_fusion::Fusion::open(small(), &dir, &dir.join("journal"), JournalOptions::default())
            .expect("journal");
    let mut p = Progress::new(&setup, &settings, Policy::Greedy, 0);
    let mut rover = wtm_planner::rover::RoverPlanner::new(*setup.grid(), setup.capacities.max_path_cells);
    let mask = campaign_mask(&setup).expect("mask");
    let mut campaign = wtm_campaign::Campaign::new(&setup, &settings).expect("planners");
    let mut belief = setup.site.prior.cells().to_vec();
    let mut readings = Vec::new();
    let mut kinds = Vec::new();
    while p.state.sol < 3 {
        match p.phase {
            Phase::Plan => {
                let sol = plan_rover(&mut rover, &setup, &mask, &belief, &p.state.track, p.state.sol)
                    .expect("plan");
                let (path, j) = (sol.path.to_vec(), sol.cost.j);
                p.on_plan(&setup, &path, j).expect("plan");
            }
            Phase::Decide => {
                campaign.forget_sorties();
                let d = campaign.decide(&setup, &settings, &p.state, &belief).expect("decide");
                let sortie = d.sortie.map(|s| DecidedSortie { record: s.record(), energy: s.energy });
                p.on_decision(&settings, sortie, None).expect("decision");
            }
            Phase::Fly | Phase::Odometry => {
                let pending = p
                    .measurement(&setup, &settings, &setup.site.truth, &mut readings)
                    .expect("m")
                    .expect("p");
                wtm_belief::fuse_readings(&mut belief, &readings).expect("fuse");
                let mut m = wtm_ipc::boxed_zeroed::<CopterMeasurement>();
                write_measurement(&setup, &settings, &p, &pending, &mut readings, &mut m).expect("written");
                let a = fusion.handle(&m);
                assert_eq!((a.status, a.reason), (AckStatus::Fused, AckReason::Ok), "{:?}", pending.kind);
                kinds.push(pending.kind);
                p.on_fused(&setup, &settings, pending.seq).expect("answer");
                assert_eq!(fusion.last_decided(), pending.seq, "the seqs are map-fusion's");
            }
            Phase::Drive => p.drive(&setup, &settings, &belief, &setup.site.truth).expect("drive"),
            Phase::Done => break,
        }
    }
    assert!(kinds.iter().any(|k| matches!(k, wtm_campaign::MeasurementKind::Image { .. })));
    assert!(kinds.iter().any(|k| matches!(k, wtm_campaign::MeasurementKind::Odometry)));
    assert_eq!(wtm_belief::fingerprint(fusion.belief()), wtm_belief::fingerprint(&belief));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_progress_is_saved_exactly_and_only_for_its_campaign() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    let dir = std::env::temp_dir().join(format!("wtm-rover-drive-saved-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let p = Progress::new(&setup, &settings, Policy::WhenToMap, 4);
    let key = SavedProgress::key_of(&setup, &settings, &p);
    let saved = SavedProgress::new(&dir, key).expect("dir");
    assert!(saved.load().expect("nothing yet").is_none());
    saved.save(&p).expect("save");
    assert_eq!(saved.load().expect("load"), Some(p.clone()));
    assert!(!dir.join("progress.json.tmp").exists(), "renamed into place");
    let other = Progress::new(&setup, &settings, Policy::Greedy, 4);
    let wrong = SavedProgress::new(&dir, SavedProgress::key_of(&setup, &settings, &other)).expect("dir");
    assert!(matches!(wrong.load(), Err(SavedError::OtherCampaign { .. })));
    std::fs::write(saved.path(), "not a campaign").expect("write");
    assert!(matches!(saved.load(), Err(SavedError::Unreadable { .. })));
    let _ = std::fs::remove_dir_all(&dir);
}
