//! The copter side resumes: an injector with a state file (`inject --state FILE`) killed
//! (SIGKILL) in the middle of its stream is continued by `inject --resume`, with the same seqs
//! and readings, and the set ends with the fingerprint of the uninterrupted stream.

use std::time::{Duration, Instant};

use wheretomap::inject::StreamState;
use wtm_system_tests::stream::*;

const COUNT: u64 = 150;

fn stream_args(state: &str) -> Vec<String> {
    ["--scenario", &scenario(), "--count", &COUNT.to_string(), "--rate", "40", "--inject-seed", "8"]
        .iter()
        .map(|s| s.to_string())
        .chain(["--state".to_string(), state.to_string()])
        .collect()
}

fn state_file(tag: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("wtm-resume-{tag}-{}.json", std::process::id()));
    let _ = std::fs::remove_file(&p);
    let _ = std::fs::remove_file(StreamState::progress_path(&p));
    p
}

#[test]
fn a_killed_injector_resumes_where_it_was() {
    // Uninterrupted.
    let set = Set::start("resume_a", |_| {});
    let state_a = state_file("a");
    let args: Vec<String> = stream_args(&state_a.display().to_string());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (out, _) = inject(set.domain(), &args);
    assert!(out.status.success(), "inject failed: {}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(inject_figures(&out).0, COUNT);
    let (_, uninterrupted, _) = settle(&set, COUNT, Duration::from_secs(60));
    drop(set);

    // Killed after a third, then resumed.
    let set = Set::start("resume_b", |_| {});
    let beliefs = BeliefWatch::start(set.domain());
    let state_b = state_file("b");
    let args: Vec<String> = stream_args(&state_b.display().to_string());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut first = inject_command(set.domain(), &args).spawn().expect("inject");
    let until = Instant::now() + Duration::from_secs(60);
    while beliefs.first_with(COUNT / 3).is_none() {
        assert!(Instant::now() < until, "the stream did not get a third through");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill(2) of our own child.
    unsafe { libc::kill(first.id() as i32, libc::SIGKILL) };
    let _ = first.wait();
    let decided_at_kill = beliefs.records().last().map_or(0, |r| r.2);
    let progress = StreamState::load_progress(&state_b).expect("progress");
    let state = StreamState::load(&state_b).expect("state");
    assert_eq!(state.first_seq, 1);
    assert!(decided_at_kill < COUNT, "killed mid-stream ({decided_at_kill} of {COUNT})");
    let path = state_b.display().to_string();
    let (out, _) = inject(set.domain(), &["--resume", "--state", &path]);
    assert!(out.status.success(), "resume failed: {}", String::from_utf8_lossy(&out.stderr));
    let (accepted, already, rejected, resends) = inject_figures(&out);
    let (_, resumed, _) = settle(&set, COUNT, Duration::from_secs(60));
    beliefs.stop();
    drop(set);
    eprintln!(
        "resume: injector killed with {decided_at_kill} of {COUNT} decided (its progress file: {} answered); \
         resumed: accepted {accepted} ({already} already fused by the first injector), rejected {rejected}, \
         resends {resends}",
        progress.done_through
    );
    assert_eq!(resumed, uninterrupted, "the resumed stream ends with another belief");
    assert_eq!((accepted, rejected), (COUNT, 0), "the whole stream is accounted for");
    assert!(progress.done_through > 0, "the progress was saved while streaming");
    assert!(
        already
            <= decided_at_kill.saturating_sub(progress.done_through as u64) + wtm_ipc::MAX_UNANSWERED as u64,
        "only what was answered after the last saved progress is sent again"
    );
    let _ = std::fs::remove_file(&state_a);
    let _ = std::fs::remove_file(StreamState::progress_path(&state_a));
    let _ = std::fs::remove_file(&state_b);
    let _ = std::fs::remove_file(StreamState::progress_path(&state_b));
}
