//! A journal that cannot write: the measurement is answered RETRY `NOT_DURABLE`, nothing is
//! decided, the belief is untouched, and every later measurement gets the same answer until
//! the process restarts; the restart recovers what was durable. The write failure is made
//! with a file-size limit (`RLIMIT_FSIZE`, SIGXFSZ ignored), process-wide, hence this test's
//! own binary.

use std::path::Path;

use map_fusion::Fusion;
use wtm_ipc::{AckReason, AckStatus, CopterMeasurement, MeasuredCell};
use wtm_journal::JournalOptions;
use wtm_mission::{MissionSetup, Overrides};

fn setup() -> MissionSetup {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    MissionSetup::load(&root.join("config/small.toml"), &Overrides::default()).expect("config/small.toml")
}

fn measurement(f: &Fusion, seq: u64, x: f32) -> Box<CopterMeasurement> {
    let s = f.setup();
    let (y, z) = (20.0f32, 5.0f32);
    let mut m = wtm_ipc::boxed_zeroed::<CopterMeasurement>();
    let w = s.camera.noise_var(z as f64).expect("altitude");
    let footprint = s.camera.footprint(x as f64, y as f64, z as f64, 0.0).expect("footprint");
    let mut k = 0;
    footprint.for_each_cell(s.grid(), |i| {
        let noise = (w * s.site.texture[i as usize] as f64) as f32;
        m.cells[k] = MeasuredCell { index: i, reading: s.site.truth[i as usize], noise_var: noise };
        k += 1;
    });
    m.version = CopterMeasurement::VERSION;
    (m.seq, m.x_m, m.y_m, m.z_m, m.noise_var, m.cell_count) = (seq, x, y, z, w as f32, k as u32);
    m
}

fn set_file_size_limit(bytes: u64) {
    let limit = libc::rlimit { rlim_cur: bytes as libc::rlim_t, rlim_max: libc::RLIM_INFINITY };
    // SAFETY: plain setrlimit/signal calls with valid arguments.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
        assert_eq!(libc::setrlimit(libc::RLIMIT_FSIZE, &limit), 0, "setrlimit");
    }
}

#[test]
fn a_journal_that_cannot_write_answers_not_durable() {
    let dir = std::env::temp_dir().join(format!("wtm-fusion-notdurable-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut f, _) =
        Fusion::open(setup(), &dir, &dir.join("journal"), JournalOptions::default()).expect("open");
    assert_eq!(f.handle(&measurement(&f, 1, 12.0)).status, AckStatus::Fused);
    let fused_once = wtm_belief::fingerprint(f.belief());
    let (segment, len) = {
        let (p, l) = f.journal().current_segment();
        (p.to_path_buf(), l)
    };
    assert!(len > 0 && segment.exists());
    set_file_size_limit(len);
    let a = f.handle(&measurement(&f, 2, 20.0));
    set_file_size_limit(u64::MAX);
    assert_eq!((a.status, a.reason, a.decided), (AckStatus::Retry, AckReason::NotDurable, false));
    assert!(f.failure().is_some(), "the state is failed: the process must exit");
    assert_eq!(wtm_belief::fingerprint(f.belief()), fused_once, "the belief is untouched");
    assert_eq!(f.next_seq(), 2, "nothing decided");
    let again = f.handle(&measurement(&f, 2, 20.0));
    assert_eq!((again.status, again.reason), (AckStatus::Retry, AckReason::NotDurable), "until it restarts");
    drop(f);
    // The restart recovers what was durable and goes on.
    let (mut g, _) =
        Fusion::open(setup(), &dir, &dir.join("journal"), JournalOptions::default()).expect("reopen");
    assert_eq!(wtm_belief::fingerprint(g.belief()), fused_once);
    assert_eq!(g.next_seq(), 2);
    assert_eq!(g.handle(&measurement(&g, 2, 20.0)).status, AckStatus::Fused);
    let _ = std::fs::remove_dir_all(&dir);
}
