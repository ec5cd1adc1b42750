//! map-fusion's decisions, driven without IPC ([`map_fusion::Fusion::handle`]): the sequence
//! rules, every refusal reason (each leaves the belief bit for bit as it was), and a restart
//! from the journal that answers resends as the first instance would have.

use std::path::{Path, PathBuf};

use map_fusion::{DIGEST_MEMORY, FOOTPRINT_SLACK_M, Fusion, NOISE_TOLERANCE};
use wtm_ipc::{AckReason, AckStatus, CopterMeasurement, MAX_CELLS_PER_MEASUREMENT, MeasuredCell};
use wtm_journal::JournalOptions;
use wtm_mission::{MissionSetup, Overrides};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn setup() -> MissionSetup {
    MissionSetup::load(&root().join("config/small.toml"), &Overrides::default()).expect("config/small.toml")
}

/// A journal directory of its own, removed at the end.
struct Dir(PathBuf);

impl Dir {
    fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("wtm-fusion-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        Self(d)
    }
    fn open(&self) -> Fusion {
        let (f, _) = Fusion::open(setup(), &self.0, &self.0.join("journal"), JournalOptions::default())
            .expect("open the journal");
        f
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A valid measurement of the small scenario: every cell of the footprint at `(x, y, z)`,
/// read as its truth plus `offset`, with the camera model's noise.
fn measurement(f: &Fusion, seq: u64, (x, y, z): (f32, f32, f32), offset: f32) -> Box<CopterMeasurement> {
    let s = f.setup();
    let mut m = wtm_ipc::boxed_zeroed::<CopterMeasurement>();
    let w = s.camera.noise_var(z as f64).expect("altitude");
    let footprint = s.camera.footprint(x as f64, y as f64, z as f64, 0.0).expect("footprint");
    let mut k = 0;
    footprint.for_each_cell(s.grid(), |i| {
        let noise = (w * s.site.texture[i as usize] as f64) as f32;
        m.cells[k] = MeasuredCell { index: i, reading: s.site.truth[i as usize] + offset, noise_var: noise };
        k += 1;
    });
    m.version = CopterMeasurement::VERSION;
    m.camera_id = 0;
    m.seq = seq;
    (m.x_m, m.y_m, m.z_m, m.yaw_rad) = (x, y, z, 0.0);
    m.noise_var = w as f32;
    m.cell_count = k as u32;
    m
}

fn fingerprint(f: &Fusion) -> [u8; 32] {
    wtm_belief::fingerprint(f.belief())
}

#[test]
fn sequence_rules() {
    let dir = Dir::new("seq");
    let mut f = dir.open();
    assert_eq!(f.next_seq(), 1);
    let prior = fingerprint(&f);

    // A query: READY, next seq 1; nothing decided.
    let mut q = wtm_ipc::boxed_zeroed::<CopterMeasurement>();
    q.version = CopterMeasurement::VERSION;
    let a = f.handle(&q);
    assert_eq!((a.status, a.reason, a.decided), (AckStatus::Ready, AckReason::Ok, false));
    assert_eq!(f.ack(0, &a).next_seq, 1);

    // A gap: RETRY, nothing decided, the belief untouched.
    let m3 = measurement(&f, 3, (20.0, 20.0, 5.0), 0.0);
    let a = f.handle(&m3);
    assert_eq!((a.status, a.reason, a.decided), (AckStatus::Retry, AckReason::SeqGap, false));
    assert_eq!(fingerprint(&f), prior);

    // The next seq: FUSED, decided, the belief changed.
    let m1 = measurement(&f, 1, (20.0, 20.0, 5.0), 0.0);
    let a = f.handle(&m1);
    assert_eq!((a.status, a.decided), (AckStatus::Fused, true));
    assert_eq!(f.next_seq(), 2);
    let after_1 = fingerprint(&f);
    assert_ne!(after_1, prior);

    // Its resend: ALREADY_FUSED, not fused again.
    let a = f.handle(&m1);
    assert_eq!((a.status, a.decided), (AckStatus::AlreadyFused, false));
    assert_eq!(fingerprint(&f), after_1);

    // The same seq with other contents (a client that counts from 1): SEQ_REUSED, untouched.
    let other = measurement(&f, 1, (30.0, 30.0, 5.0), 0.0);
    let a = f.handle(&other);
    assert_eq!((a.status, a.reason, a.decided), (AckStatus::Rejected, AckReason::SeqReused, false));
    let slightly = measurement(&f, 1, (20.0, 20.0, 5.0), 1e-3);
    assert_eq!(f.handle(&slightly).reason, AckReason::SeqReused, "one reading differs");
    assert_eq!(fingerprint(&f), after_1);

    // A wrong version: decides nothing, whatever the seq.
    let mut bad = measurement(&f, 2, (20.0, 20.0, 5.0), 0.0);
    bad.version = CopterMeasurement::VERSION + 1;
    let a = f.handle(&bad);
    assert_eq!((a.status, a.reason, a.decided), (AckStatus::Rejected, AckReason::BadVersion, false));
    assert_eq!(f.next_seq(), 2);
    assert_eq!(fingerprint(&f), after_1);

    let figures = f.figures();
    assert_eq!((figures.fused, figures.rejected, figures.duplicate), (1, 0, 1));
    assert_eq!((figures.retried, figures.refused, figures.next_seq), (1, 3, 2));
}

/// One measurement per refusal reason, each with exactly one defect. At `next_seq` the
/// refusal decides the seq (journaled); sent again below `next_seq` it decides nothing; the
/// belief never moves.
#[test]
fn every_refusal_has_its_reason_and_leaves_the_belief_untouched() {
    let dir = Dir::new("refusals");
    let mut f = dir.open();
    let at = (20.0, 20.0, 5.0);
    let base = measurement(&f, 1, at, 0.0);
    let n = base.cell_count as usize;
    let cells = f.setup().grid().cells() as u32;
    let w = base.noise_var;
    type Defect = Box<dyn Fn(&mut CopterMeasurement)>;
    let defects: Vec<(AckReason, Defect)> = vec![
        (AckReason::Empty, Box::new(|m| m.cell_count = 0)),
        (AckReason::TooManyCells, Box::new(|m| m.cell_count = MAX_CELLS_PER_MEASUREMENT as u32 + 1)),
        (AckReason::UnknownCamera, Box::new(|m| m.camera_id = 99)),
        (AckReason::PoseOutsideMap, Box::new(|m| m.x_m = -1.0)),
        (AckReason::PoseOutsideMap, Box::new(|m| m.y_m = f32::NAN)),
        (AckReason::BadYaw, Box::new(|m| m.yaw_rad = f32::INFINITY)),
        (AckReason::AltitudeOutOfRange, Box::new(|m| m.z_m = 6.0)),
        (AckReason::AltitudeOutOfRange, Box::new(|m| m.z_m = f32::NAN)),
        (AckReason::BadNoise, Box::new(|m| m.noise_var = 0.0)),
        (AckReason::BadNoise, Box::new(|m| m.noise_var = f32::MIN_POSITIVE / 2.0)),
        (AckReason::ImageNoiseMismatch, Box::new(move |m| m.noise_var = w * 2.0)),
        (AckReason::CellOutsideMap, Box::new(move |m| m.cells[n - 1].index = cells)),
        (AckReason::CellsNotAscending, Box::new(|m| m.cells.swap(3, 4))),
        (AckReason::CellsNotAscending, Box::new(|m| m.cells[5].index = m.cells[4].index)),
        (AckReason::CellOutsideFootprint, Box::new(move |m| m.cells[n - 1].index = cells - 1)),
        (AckReason::BadReading, Box::new(|m| m.cells[7].reading = f32::NAN)),
        (AckReason::BadNoise, Box::new(|m| m.cells[8].noise_var = -1.0)),
        (AckReason::CellNoiseTooLow, Box::new(|m| m.cells[9].noise_var *= 0.5)),
    ];
    let prior = fingerprint(&f);
    for (k, (reason, defect)) in defects.iter().enumerate() {
        let seq = f.next_seq();
        let mut m = measurement(&f, seq, at, 0.0);
        defect(&mut m);
        let a = f.handle(&m);
        assert_eq!((a.status, a.reason), (AckStatus::Rejected, *reason), "defect {k}");
        assert!(a.decided, "defect {k} at next_seq decides the seq");
        assert_eq!(f.next_seq(), seq + 1, "defect {k}: the seq is used up");
        assert_eq!(f.journal().last_seq(), seq, "defect {k}: journaled");
        assert_eq!(fingerprint(&f), prior, "defect {k} ({reason:?}) changed the belief");
        // Sent again: the same answer, nothing decided.
        let a = f.handle(&m);
        assert_eq!(
            (a.status, a.reason, a.decided),
            (AckStatus::Rejected, *reason, false),
            "defect {k} again"
        );
        assert_eq!(f.next_seq(), seq + 1);
        // A valid measurement with the used-up seq is another measurement.
        let valid = measurement(&f, seq, at, 0.0);
        assert_eq!(f.handle(&valid).reason, AckReason::SeqReused, "defect {k}: seq {seq} is taken");
        assert_eq!(fingerprint(&f), prior);
    }
    let position = {
        let seq = f.next_seq();
        let mut m = measurement(&f, seq, at, 0.0);
        m.cells[7].reading = f32::NAN;
        f.handle(&m).position
    };
    assert_eq!(position, Some(7), "the reading at fault is named");
    assert_eq!(f.figures().rejected, defects.len() as u64 + 1);
    assert_eq!(f.figures().fused, 0);
    // Every reason of the protocol but the ones that are not about contents is covered here.
    for r in AckReason::ALL {
        let covered = defects.iter().any(|(d, _)| d == r)
            || matches!(r, AckReason::Ok | AckReason::BadVersion | AckReason::SeqGap | AckReason::SeqReused)
            || *r == AckReason::NotDurable;
        assert!(covered, "{r:?} has no test here");
    }
}

/// A rotated footprint is checked with its yaw: its corners' cells pass with the yaw and are
/// outside the unrotated square.
#[test]
fn the_footprint_turns_with_the_yaw() {
    let dir = Dir::new("yaw");
    let mut f = dir.open();
    let (x, y, z, yaw) = (20.0f32, 20.0f32, 5.0f32, std::f32::consts::FRAC_PI_4);
    let s = f.setup();
    let w = s.camera.noise_var(z as f64).expect("altitude");
    let footprint = s.camera.footprint(x as f64, y as f64, z as f64, yaw as f64).expect("footprint");
    let mut m = wtm_ipc::boxed_zeroed::<CopterMeasurement>();
    let mut k = 0;
    footprint.for_each_cell(s.grid(), |i| {
        let noise = (w * s.site.texture[i as usize] as f64) as f32;
        m.cells[k] = MeasuredCell { index: i, reading: s.site.truth[i as usize], noise_var: noise };
        k += 1;
    });
    m.version = CopterMeasurement::VERSION;
    (m.seq, m.x_m, m.y_m, m.z_m, m.yaw_rad, m.noise_var, m.cell_count) =
        (1, x, y, z, yaw, w as f32, k as u32);
    let square = s.camera.footprint(x as f64, y as f64, z as f64, 0.0).expect("footprint");
    let outside_square = m
        .valid_cells()
        .iter()
        .filter(|c| !square.contains(s.grid().centre_of(c.index).0, s.grid().centre_of(c.index).1));
    assert!(outside_square.count() > 0, "the rotated footprint reaches beyond the square");
    assert_eq!(f.handle(&m).status, AckStatus::Fused);
    m.yaw_rad = 0.0;
    m.seq = 2;
    assert_eq!(f.handle(&m).reason, AckReason::CellOutsideFootprint, "the same cells without the yaw");
}

/// A restarted map-fusion (the journal reopened) rebuilds the belief, the next seq and the
/// counts, and answers resends of what the first instance decided as it would have.
#[test]
fn a_restart_answers_as_the_first_instance_would() {
    let dir = Dir::new("restart");
    let mut f = dir.open();
    let mut sent = Vec::new();
    for seq in 1..=6 {
        let mut m = measurement(&f, seq, (10.0 + seq as f32 * 3.0, 20.0, 5.0), 0.0);
        if seq == 4 {
            m.camera_id = 7; // rejected, decided
        }
        let a = f.handle(&m);
        assert!(a.decided);
        sent.push(m);
    }
    let (fp, figures) = (fingerprint(&f), f.figures());
    assert_eq!((figures.fused, figures.rejected, figures.next_seq), (5, 1, 7));
    drop(f);
    let mut g = dir.open();
    assert_eq!(fingerprint(&g), fp, "the belief bit for bit");
    let again = g.figures();
    assert_eq!((again.fused, again.rejected, again.next_seq), (5, 1, 7));
    for m in &sent {
        let a = g.handle(m);
        let expected = if m.seq == 4 { AckStatus::Rejected } else { AckStatus::AlreadyFused };
        assert_eq!((a.status, a.decided), (expected, false), "resend of {}", m.seq);
    }
    let reuse = measurement(&g, 4, (40.0, 40.0, 5.0), 0.0);
    assert_eq!(g.handle(&reuse).reason, AckReason::SeqReused, "seq 4 was decided as rejected");
    assert_eq!(fingerprint(&g), fp);
    assert_eq!(g.handle(&measurement(&g, 7, (40.0, 40.0, 5.0), 0.0)).status, AckStatus::Fused);
}

/// docs/ipc-layout.md states map-fusion's constants and the shipped scenarios' camera ids.
#[test]
fn the_documented_figures_are_these() {
    let doc = std::fs::read_to_string(root().join("docs/ipc-layout.md")).expect("docs/ipc-layout.md");
    assert!(doc.contains(&format!("`DIGEST_MEMORY = {DIGEST_MEMORY}`")));
    assert!(doc.contains(&format!("`NOISE_TOLERANCE = {NOISE_TOLERANCE:e}`")), "NOISE_TOLERANCE");
    assert!(doc.contains(&format!("`FOOTPRINT_SLACK_M = {FOOTPRINT_SLACK_M}`")), "FOOTPRINT_SLACK_M");
    let jezero =
        MissionSetup::load(&root().join("config/jezero.toml"), &Overrides::default()).expect("jezero");
    let small = setup();
    let ids = jezero.scenario.cameras.len().max(small.scenario.cameras.len());
    for id in 0..ids {
        let name = |s: &MissionSetup| s.scenario.cameras.get(id).map_or("-".to_string(), |c| c.name.clone());
        let row = format!("| {id} | {} | {} |", name(&jezero), name(&small));
        assert!(doc.contains(&row), "the camera id table lacks the row `{row}`");
    }
}

/// A group of measurements decided with one commit: each answer as if decided alone, the
/// belief and the journal as after the measurements one by one.
#[test]
fn a_group_is_decided_with_one_commit() {
    let (one, group) = (Dir::new("one"), Dir::new("group"));
    let (mut a, mut b) = (one.open(), group.open());
    let ms: Vec<_> = (1..=4).map(|s| measurement(&a, s, (8.0 + 6.0 * s as f32, 20.0, 5.0), 0.0)).collect();
    let mut bad = measurement(&a, 5, (20.0, 20.0, 5.0), 0.0);
    bad.camera_id = 9;
    let singles: Vec<_> = ms.iter().chain([&bad]).map(|m| a.handle(m)).collect();
    let grouped: Vec<_> = ms.iter().chain([&bad]).map(|m| b.handle_deferred(m)).collect();
    assert!(b.journal().uncommitted());
    assert!(b.commit());
    assert_eq!(singles, grouped);
    assert_eq!(fingerprint(&a), fingerprint(&b));
    drop(b);
    let b = group.open();
    assert_eq!(fingerprint(&b), fingerprint(&a));
    let (fa, fb) = (a.figures(), b.figures());
    assert_eq!((fb.fused, fb.rejected, fb.next_seq), (fa.fused, fa.rejected, fa.next_seq));
    assert_eq!((fa.fused, fa.rejected, fa.next_seq), (4, 1, 6));
}

/// A measurement of the rover's own odometry on the small scenario: cells along a row from
/// `(10, 10)`, read as their truth plus `offset`, with the campaign's rover noise.
fn odometry(f: &Fusion, seq: u64, offset: f32) -> Box<CopterMeasurement> {
    let s = f.setup();
    let v = s.scenario.campaign.as_ref().expect("small.toml has a campaign").rover_noise_var as f32;
    let mut m = wtm_ipc::boxed_zeroed::<CopterMeasurement>();
    for k in 0..20u32 {
        let i = s.grid().index(10 + k, 10);
        m.cells[k as usize] =
            MeasuredCell { index: i, reading: s.site.truth[i as usize] + offset, noise_var: v };
    }
    m.version = CopterMeasurement::VERSION;
    m.camera_id = wtm_ipc::ROVER_ODOMETRY_CAMERA;
    m.seq = seq;
    let (x, y) = s.grid().centre_of(s.grid().index(29, 10));
    (m.x_m, m.y_m, m.z_m, m.yaw_rad) = (x as f32, y as f32, 0.0, 0.0);
    m.noise_var = v;
    m.cell_count = 20;
    m
}

/// The rover's odometry is fused like an image's cells (the same per-cell update), with its
/// own checks: the campaign's noise, no camera, no footprint; and refused as an unknown
/// camera on a scenario without a campaign.
#[test]
fn the_rover_odometry_is_fused_with_its_own_checks() {
    let dir = Dir::new("odometry");
    let mut f = dir.open();
    let prior = fingerprint(&f);
    type Defect = Box<dyn Fn(&mut CopterMeasurement)>;
    let defects: Vec<(AckReason, Defect)> = vec![
        (AckReason::PoseOutsideMap, Box::new(|m| m.x_m = -1.0)),
        (AckReason::BadYaw, Box::new(|m| m.yaw_rad = f32::NAN)),
        (AckReason::AltitudeOutOfRange, Box::new(|m| m.z_m = 5.0)),
        (AckReason::BadNoise, Box::new(|m| m.noise_var = -0.25)),
        (AckReason::ImageNoiseMismatch, Box::new(|m| m.noise_var *= 2.0)),
        (AckReason::CellsNotAscending, Box::new(|m| m.cells.swap(3, 4))),
        (AckReason::CellOutsideMap, Box::new(|m| m.cells[19].index = u32::MAX - 1)),
        (AckReason::BadReading, Box::new(|m| m.cells[2].reading = f32::INFINITY)),
        (AckReason::CellNoiseTooLow, Box::new(|m| m.cells[2].noise_var *= 0.5)),
    ];
    for (k, (reason, defect)) in defects.iter().enumerate() {
        let mut m = odometry(&f, f.next_seq(), 0.0);
        defect(&mut m);
        let a = f.handle(&m);
        assert_eq!((a.status, a.reason), (AckStatus::Rejected, *reason), "defect {k}");
        assert_eq!(fingerprint(&f), prior, "defect {k}");
    }
    let seq = f.next_seq();
    let m = odometry(&f, seq, 0.25);
    let mut expected = f.belief().to_vec();
    let readings: Vec<wtm_belief::CellReading> = m
        .valid_cells()
        .iter()
        .map(|c| wtm_belief::CellReading { index: c.index, value: c.reading, noise_var: c.noise_var })
        .collect();
    wtm_belief::fuse_readings(&mut expected, &readings).expect("fuse");
    assert_eq!(f.handle(&m).status, AckStatus::Fused);
    assert_eq!(fingerprint(&f), wtm_belief::fingerprint(&expected), "the per-cell update");
    assert_eq!(f.handle(&m).status, AckStatus::AlreadyFused, "a resend is recognised");
    // After a restart, the journal's replay gives the same belief.
    drop(f);
    let f = dir.open();
    assert_eq!(fingerprint(&f), wtm_belief::fingerprint(&expected));

    // No campaign, no odometry.
    let mut plain = setup();
    plain.scenario.campaign = None;
    let other = Dir::new("odometry-plain");
    let (mut g, _) =
        Fusion::open(plain, &other.0, &other.0.join("journal"), JournalOptions::default()).expect("open");
    let m = odometry(&f, 1, 0.0);
    assert_eq!(g.handle(&m).reason, AckReason::UnknownCamera);
}
