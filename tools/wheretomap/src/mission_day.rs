//! A mission day, the main job (`tools/launch.sh`, `wheretomap launch`): launch the process
//! set on a scenario, let the rover-copter iteration converge across the processes, fly the
//! copter's images (synthetic measurements from the hidden ground truth) at the planned
//! points, wait for rover-nav's path on the fused belief, report, draw, shut down.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde::Serialize;
use wtm_ipc::{IterationState, ROVER_PATH, RoverPath, TypedSubscriber, Versioned};
use wtm_mission::{MissionError, MissionSetup, Overrides};
use wtm_planner::PathCost;
use wtm_planner::copter::Observation;

use crate::inject::{ImageRequest, InjectError, Injector, Pacing};
use crate::render::{PlanPicture, RenderError, write_png};
use crate::report::{CopterJson, CostJson, FinalJson, ObservationJson, RoverJson, path_metres};
use wtm_supervisor::{SetStatus, Supervisor, SupervisorError, SupervisorOptions};

/// How to run the mission day.
#[derive(Debug, Clone, Default)]
pub struct LaunchOptions {
    /// Scenario file (`None`: the built-in default).
    pub scenario: Option<PathBuf>,
    /// Overrides passed to every process.
    pub overrides: Overrides,
    /// iceoryx2 domain (`None`: a fresh unique one).
    pub domain: Option<String>,
    /// Process-set file (`None`: `config/processes.toml` if present, else the built-in one).
    pub processes: Option<PathBuf>,
    /// Seed of the synthetic measurements' noise.
    pub inject_seed: u64,
    /// Write the summary as JSON.
    pub json: Option<PathBuf>,
    /// Draw the day as PNG.
    pub png: Option<PathBuf>,
    /// Keep the set running after the day until SIGINT/SIGTERM.
    pub serve: bool,
    /// Longest wait for each phase (convergence, fusion, replanning).
    pub phase_timeout: Duration,
    /// Where the process binaries are (`None`: beside the current executable).
    pub bin_dir: Option<PathBuf>,
    /// Log state changes to stderr.
    pub log: bool,
}

/// Why the mission day failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The scenario is invalid.
    #[error("{0}")]
    Setup(#[from] MissionError),
    /// The supervisor failed.
    #[error("supervisor: {0}")]
    Supervisor(#[from] SupervisorError),
    /// Injection failed.
    #[error("inject: {0}")]
    Inject(#[from] InjectError),
    /// An IPC port could not be opened.
    #[error("{0}")]
    Ipc(#[from] wtm_ipc::IpcError),
    /// A phase did not finish in time.
    #[error("{phase} did not finish within {seconds} s; set status:\n{status}")]
    Timeout {
        /// What was awaited.
        phase: &'static str,
        /// Seconds waited.
        seconds: f64,
        /// The set's status at that moment.
        status: String,
    },
    /// SIGINT/SIGTERM arrived before the day was over.
    #[error("stopped by a signal during {0}")]
    Interrupted(&'static str),
    /// The rover found no path.
    #[error("rover-nav found no rover path on belief {0} (unreachable goal?)")]
    NoRoverPath(u64),
    /// rover-nav's paths are numbered without gaps, and some never reached the launcher: its
    /// buffer overflowed while it was not scheduled, or rover-nav could not publish them.
    #[error(
        "rover paths {first}..={last} never reached the launcher (its buffer of {buffer} paths \
         overflowed, or rover-nav could not publish them; see rover-nav's log)"
    )]
    MissedRoverPaths {
        /// First missing path sequence.
        first: u64,
        /// Last missing path sequence.
        last: u64,
        /// Paths the launcher's subscriber buffers.
        buffer: usize,
    },
    /// A rover path the day needs was not among those received.
    #[error("rover-nav's {what} (belief {belief_seq}) never reached the launcher")]
    PathNotReceived {
        /// Which path.
        what: &'static str,
        /// The belief it was planned on.
        belief_seq: u64,
    },
    /// The picture could not be drawn.
    #[error("{0}")]
    Render(#[from] RenderError),
    /// The campaign on the process set could not start or go on (`launch --campaign`).
    #[error("campaign: {0}")]
    Campaign(String),
    /// An output file could not be written.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// File.
        path: String,
        /// Why.
        reason: String,
    },
}

/// The summary of the day (`--json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MissionDaySummary {
    /// The iceoryx2 domain the set ran in.
    pub domain: String,
    /// The first rover path, on the prior.
    pub initial: RoverJson,
    /// The converged plan, in `wheretomap plan`'s `final` form.
    pub plan: FinalJson,
    /// Copter plans made before the iteration stopped.
    pub iterations: u32,
    /// Whether it converged (false: the iteration cap).
    pub converged: bool,
    /// The rover path rover-nav planned on the fused belief.
    pub replanned: RoverJson,
    /// Measurements fused.
    pub fused_measurements: usize,
    /// Measurements rejected.
    pub rejected_measurements: usize,
    /// Resends the injector needed.
    pub resends: u64,
    /// The fingerprint of the fused belief (`wtm_belief::fingerprint`).
    pub belief_sha256: String,
    /// `100 (J_initial - J_predicted) / J_initial`: what the plan promised.
    pub predicted_reduction_pct: f64,
    /// `100 (J_initial - J_fused) / J_initial`: J of the replanned path on the fused belief.
    pub fused_reduction_pct: f64,
    /// Process restarts during the day.
    pub restarts: u64,
    /// Wall-clock times, ms.
    pub timing_ms: DayTiming,
}

/// Wall-clock times of the day's phases, ms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DayTiming {
    /// Start to converged plan.
    pub converge: f64,
    /// Injection until every measurement was acknowledged.
    pub inject: f64,
    /// Last acknowledgement to the replanned path.
    pub replan: f64,
    /// Everything.
    pub total: f64,
}

/// The cost figures a rover path carries, as the planner's [`PathCost`].
fn path_cost(p: &RoverPath) -> PathCost {
    PathCost {
        mean: p.mean_m,
        var: p.var,
        var_plan: p.var_plan,
        j: p.j,
        j_plan: p.j_plan,
        paper_j: p.paper_j,
    }
}

/// A rover path received from rover-nav.
#[derive(Debug, Clone)]
struct ReceivedPath {
    seq: u64,
    predicted: bool,
    belief_seq: u64,
    cost: CostJson,
    cells: Vec<u32>,
}

/// Records every rover path rover-nav publishes, in order, and notices a lost one.
///
/// Connected before any process starts ([`Supervisor::start_with`]), so the first path is
/// received too. rover-nav numbers its paths 1, 2, ... without gaps; a sequence that does not
/// follow the previous one is a lost path, unless it is lower (a restarted rover-nav counts
/// from 1 again). Paths are kept in arrival order, so a restarted rover-nav's numbers do
/// not overwrite earlier paths.
struct PathWatch {
    sub: TypedSubscriber<RoverPath>,
    /// Kept open for `sub` (dropped after it: fields drop in order).
    _service: wtm_ipc::TypedService<RoverPath>,
    paths: Vec<ReceivedPath>,
    last_seq: u64,
}

impl PathWatch {
    fn connect(node: &wtm_ipc::IpcNode) -> Result<Self, LaunchError> {
        let service = wtm_ipc::open_service::<RoverPath>(node, &ROVER_PATH)?;
        let sub = wtm_ipc::create_subscriber(&service, &ROVER_PATH)?;
        Ok(Self { sub, _service: service, paths: Vec::new(), last_seq: 0 })
    }

    /// Records the paths received since the last poll. A lost path is reported once, after
    /// the paths that followed it are recorded (the watch carries on from them).
    fn poll(&mut self) -> Result<(), LaunchError> {
        let mut missed = None;
        while let Ok(Some(s)) = self.sub.receive() {
            let p: &RoverPath = s.payload();
            if !p.is_current_version() {
                continue;
            }
            let expected = if p.seq <= self.last_seq { 1 } else { self.last_seq + 1 };
            if p.seq != expected && missed.is_none() {
                missed = Some(LaunchError::MissedRoverPaths {
                    first: expected,
                    last: p.seq.saturating_sub(1),
                    buffer: ROVER_PATH.qos.subscriber_max_buffer_size,
                });
            }
            self.last_seq = p.seq;
            if !p.is_planned() {
                return Err(LaunchError::NoRoverPath(p.belief_seq));
            }
            self.paths.push(ReceivedPath {
                seq: p.seq,
                predicted: p.predicted == 1,
                belief_seq: p.belief_seq,
                cost: CostJson::from(path_cost(p)),
                cells: p.path().to_vec(),
            });
        }
        missed.map_or(Ok(()), Err)
    }

    /// The newest path with this sequence (a restarted rover-nav reuses numbers).
    fn by_seq(&self, seq: u64) -> Option<&ReceivedPath> {
        self.paths.iter().rev().find(|p| p.seq == seq)
    }

    /// The first path planned on this fused belief.
    fn on_fused(&self, belief_seq: u64) -> Option<&ReceivedPath> {
        self.paths.iter().find(|p| !p.predicted && p.belief_seq == belief_seq)
    }
}

/// The launcher's own ports, connected before the processes start.
/// (The watch's and the belief's ports drop before the injector's node: fields drop in order.)
struct Observers {
    watch: PathWatch,
    beliefs: wtm_ipc::BeliefSubscriber,
    _belief_service: wtm_ipc::BeliefService,
    injector: Injector,
}

impl Observers {
    fn connect(domain: &str) -> Result<Self, LaunchError> {
        let injector = Injector::connect(domain)?;
        let belief_service = wtm_ipc::open_belief_service(injector.node(), &wtm_ipc::BELIEF)?;
        let beliefs = wtm_ipc::belief_subscriber(&belief_service, &wtm_ipc::BELIEF)?;
        Ok(Self {
            watch: PathWatch::connect(injector.node())?,
            beliefs,
            _belief_service: belief_service,
            injector,
        })
    }
}

/// `(belief seq, last decided measurement seq)` of the newest fused belief received since the
/// last call, if any.
fn latest_fused(beliefs: &wtm_ipc::BeliefSubscriber) -> Option<(u64, u64)> {
    let mut last = None;
    while let Ok(Some(s)) = beliefs.receive() {
        let h = s.user_header();
        if h.predicted == 0 && wtm_ipc::check_belief(&s).is_ok() {
            last = Some((h.seq, h.source_measurement_seq));
        }
    }
    last
}

fn status_text(s: &SetStatus) -> String {
    format!("{s}")
}

/// Steps the supervisor until `done` or the timeout.
fn wait_for<T>(
    sup: &mut Supervisor,
    phase: &'static str,
    timeout: Duration,
    mut done: impl FnMut() -> Result<Option<T>, LaunchError>,
) -> Result<T, LaunchError> {
    let until = Instant::now() + timeout;
    loop {
        if let Some(v) = done()? {
            return Ok(v);
        }
        if Instant::now() >= until {
            return Err(LaunchError::Timeout {
                phase,
                seconds: timeout.as_secs_f64(),
                status: status_text(&sup.status()),
            });
        }
        if sup.step(Duration::from_millis(10))?.termination_requested {
            return Err(LaunchError::Interrupted(phase));
        }
    }
}

fn rover_json(grid: &wtm_belief::Grid, p: &ReceivedPath) -> RoverJson {
    RoverJson { rover_path: path_metres(grid, &p.cells), cost: p.cost, surrogate_cost: None }
}

/// The supervisor options: the process-set file, the scenario and the overrides for every
/// process.
pub fn supervisor_options(opts: &LaunchOptions) -> Result<SupervisorOptions, SupervisorError> {
    let mut sup = SupervisorOptions::load(opts.processes.as_deref())?;
    sup.domain = opts.domain.clone();
    sup.scenario = opts.scenario.clone();
    sup.seed = opts.overrides.seed;
    sup.bin_dir = opts.bin_dir.clone();
    sup.handle_signals = true;
    sup.log = opts.log;
    let extra = opts.overrides.to_args();
    for p in &mut sup.processes {
        p.args.extend(extra.iter().cloned());
    }
    Ok(sup)
}

/// Runs the mission day and returns its summary (after writing `--json` and `--png`).
pub fn run_mission_day(opts: &LaunchOptions) -> Result<MissionDaySummary, LaunchError> {
    let started = Instant::now();
    let setup = MissionSetup::load_or_default(opts.scenario.as_deref(), &opts.overrides)?;
    let grid = *setup.grid();
    let (mut sup, observers) = Supervisor::start_with(supervisor_options(opts)?, Observers::connect)?;
    let domain = sup.domain().to_string();
    let result = day(&mut sup, observers, &setup, opts, started);
    // Every node of ours is dropped inside `day`, so the domain can be cleaned completely.
    let shutdown = if opts.serve && result.is_ok() {
        eprintln!("wheretomap: serving in domain {domain}; stop with Ctrl-C");
        loop {
            match sup.step(Duration::from_millis(200)) {
                Ok(o) if o.termination_requested => break,
                Ok(_) => {}
                Err(e) => {
                    eprintln!("wheretomap: supervisor: {e}");
                    break;
                }
            }
        }
        sup.stop()
    } else {
        sup.stop()
    };
    let (summary, initial_cells, replanned_cells, observations, flight) = result?;
    match shutdown {
        // A fresh domain's journal is of no further use; a named domain keeps its journal, so
        // the next launch in it continues from the belief fused so far.
        Ok(_) if opts.domain.is_none() => {
            let _ = std::fs::remove_dir_all(wtm_ipc::domain_state_dir(&domain));
        }
        Ok(_) => {}
        Err(e) => eprintln!("wheretomap: shutdown: {e}"),
    }
    if let Some(path) = &opts.json {
        crate::report::write_json(path, &summary)
            .map_err(|e| LaunchError::Write { path: path.display().to_string(), reason: e.cause() })?;
    }
    if let Some(path) = &opts.png {
        let title = format!(
            "{}: mission day, {} image(s) fused, J {:.4} -> {:.4}",
            setup.scenario.site.name,
            summary.fused_measurements,
            summary.initial.cost.j,
            summary.replanned.cost.j
        );
        let mut mask = vec![0u8; grid.cells()];
        wtm_planner::iteration::landing_keep_out(&grid, &setup.site.passable, &setup.constraints, &mut mask)
            .map_err(|e| LaunchError::Write { path: path.display().to_string(), reason: e.to_string() })?;
        write_png(
            path,
            &PlanPicture {
                grid,
                prior: setup.site.prior.cells(),
                passable: &mask,
                initial_path: &initial_cells,
                final_path: &replanned_cells,
                final_label: "replanned rover path",
                flight_path: &flight,
                observations: &observations,
                title: &title,
            },
        )?;
    }
    Ok(summary)
}

type DayResult = (MissionDaySummary, Vec<u32>, Vec<u32>, Vec<Observation>, Vec<[f64; 3]>);

fn day(
    sup: &mut Supervisor,
    observers: Observers,
    setup: &MissionSetup,
    opts: &LaunchOptions,
    started: Instant,
) -> Result<DayResult, LaunchError> {
    let grid = *setup.grid();
    let timeout = opts.phase_timeout;
    let Observers { mut watch, beliefs, _belief_service, mut injector } = observers;

    // 1. The iteration across the processes, on the belief map-fusion starts from.
    let (base, _) = wait_for(sup, "map-fusion's first belief", timeout, || Ok(latest_fused(&beliefs)))?;
    let final_plan = wait_for(sup, "the rover-copter iteration", timeout, || {
        watch.poll()?;
        Ok(injector.latest_plan(Duration::ZERO).filter(|p| p.is_final() && p.belief_seq == base))
    })?;
    let converge_ms = started.elapsed().as_secs_f64() * 1e3;
    watch.poll()?;
    let initial = watch
        .on_fused(base)
        .cloned()
        .ok_or(LaunchError::PathNotReceived { what: "path on the prior", belief_seq: base })?;
    let final_path =
        watch.by_seq(final_plan.rover_path_seq).cloned().ok_or(LaunchError::PathNotReceived {
            what: "path the converged copter plan was made for",
            belief_seq: final_plan.belief_seq,
        })?;
    let observations: Vec<Observation> = final_plan
        .planned()
        .iter()
        .map(|o| Observation {
            x: o.x_m,
            y: o.y_m,
            z: o.z_m,
            footprint_side_m: o.footprint_side_m,
            noise_var: o.noise_var,
        })
        .collect();
    let flight: Vec<[f64; 3]> = final_plan.flight().to_vec();
    let plan_json = FinalJson {
        rover_path: path_metres(&grid, &final_path.cells),
        cost: final_path.cost,
        surrogate_cost: None,
        copter: CopterJson {
            observations: observations.iter().map(ObservationJson::from).collect(),
            flight_path: flight.clone(),
            flight_length_m: final_plan.flight_length_m,
            max_flight_length_m: None,
            value: final_plan.value,
            solver: None,
            status: if final_plan.is_planned() { "planned" } else { "no_feasible_plan" }.to_string(),
            candidates: None,
            proven_optimal: None,
        },
    };

    // 2. The flight: one image at each planned observation, numbered from the seq map-fusion
    // expects.
    let t_inject = Instant::now();
    let first_seq = injector.query_next_seq(timeout)?;
    let requests: Vec<ImageRequest> = observations
        .iter()
        .enumerate()
        .map(|(k, o)| ImageRequest { seq: first_seq + k as u64, x: o.x, y: o.y, z: o.z })
        .collect();
    let report = if requests.is_empty() {
        crate::inject::InjectReport::default()
    } else {
        // Each fused measurement starts another iteration across the set, whose paths keep
        // coming while the injector waits: the watch records them meanwhile.
        let mut step_err: Option<LaunchError> = None;
        let r = injector.send_all(
            setup,
            &requests,
            opts.inject_seed,
            Pacing { interval: Duration::ZERO, resend_after: Duration::from_secs(3), timeout },
            |_| {
                if step_err.is_none() {
                    step_err =
                        sup.step(Duration::ZERO).err().map(LaunchError::from).or_else(|| watch.poll().err());
                }
            },
        )?;
        if let Some(e) = step_err {
            return Err(e);
        }
        r
    };
    let inject_ms = t_inject.elapsed().as_secs_f64() * 1e3;
    // The belief to wait for includes the last image fused (a rejected one publishes none).
    let last_fused = report.accepted.iter().copied().max().unwrap_or(first_seq - 1);

    // 3. The fused belief (a fresh subscriber: its history sample is the current belief),
    // and rover-nav's path on it.
    drop(beliefs);
    let t_replan = Instant::now();
    let belief_sub = wtm_ipc::belief_subscriber(&_belief_service, &wtm_ipc::BELIEF)?;
    let (fused_seq, fingerprint) = wait_for(sup, "fusing the measurements", timeout, || {
        watch.poll()?;
        let mut found = None;
        while let Ok(Some(s)) = belief_sub.receive() {
            let h = *s.user_header();
            if h.predicted == 0 && h.source_measurement_seq >= last_fused && wtm_ipc::check_belief(&s).is_ok()
            {
                let digest = wtm_belief::fingerprint(wtm_ipc::cells_as_belief(s.payload()));
                found = Some((h.seq, wtm_belief::fingerprint_hex(&digest)));
            }
        }
        Ok(found)
    })?;
    let replanned = wait_for(sup, "replanning on the fused belief", timeout, || {
        watch.poll()?;
        Ok(watch.on_fused(fused_seq).cloned())
    })?;
    let replan_ms = t_replan.elapsed().as_secs_f64() * 1e3;
    let status = sup.status();
    drop(belief_sub);
    drop(_belief_service);
    drop(watch);
    let resends = injector.resends;
    drop(injector);

    let j0 = initial.cost.j;
    let summary = MissionDaySummary {
        domain: sup.domain().to_string(),
        initial: rover_json(&grid, &initial),
        plan: plan_json,
        iterations: final_plan.iteration,
        converged: (final_plan.step() == Ok(IterationState::Converged)),
        replanned: rover_json(&grid, &replanned),
        fused_measurements: report.accepted.len(),
        rejected_measurements: report.rejected.len(),
        resends,
        belief_sha256: fingerprint,
        predicted_reduction_pct: 100.0 * (j0 - final_path.cost.j) / j0,
        fused_reduction_pct: 100.0 * (j0 - replanned.cost.j) / j0,
        restarts: status.total_restarts,
        timing_ms: DayTiming {
            converge: converge_ms,
            inject: inject_ms,
            replan: replan_ms,
            total: started.elapsed().as_secs_f64() * 1e3,
        },
    };
    Ok((summary, initial.cells, replanned.cells, observations, flight))
}

impl MissionDaySummary {
    /// A short human summary.
    pub fn text(&self) -> String {
        let mut s = format!("mission day in domain {}\n", self.domain);
        s.push_str(&format!(
            "iteration: {} copter plan(s), {}; initial J = {:.6}\n",
            self.iterations,
            if self.converged { "converged" } else { "iteration cap reached" },
            self.initial.cost.j
        ));
        for (k, o) in self.plan.copter.observations.iter().enumerate() {
            s.push_str(&format!("image {}: ({:.1}, {:.1}, {:.1}) m\n", k + 1, o.x, o.y, o.z));
        }
        s.push_str(&format!(
            "predicted J = {:.6} ({:.2} % reduction); fused J = {:.6} ({:.2} % reduction) on the replanned path\n",
            self.plan.cost.j, self.predicted_reduction_pct, self.replanned.cost.j, self.fused_reduction_pct
        ));
        s.push_str(&format!(
            "measurements fused {}, rejected {}, resends {}; restarts {}\nbelief sha256 {}\n",
            self.fused_measurements,
            self.rejected_measurements,
            self.resends,
            self.restarts,
            self.belief_sha256
        ));
        s.push_str(&format!(
            "times: converge {:.0} ms, inject {:.0} ms, replan {:.0} ms, total {:.0} ms\n",
            self.timing_ms.converge, self.timing_ms.inject, self.timing_ms.replan, self.timing_ms.total
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wtm_ipc::{PlanOutcome, ROVER_PATH_BUFFER, TypedPublisher};

    fn publish(publisher: &TypedPublisher<RoverPath>, seq: u64, belief_seq: u64, status: u32) {
        let mut sample = wtm_ipc::loan_zeroed(publisher).expect("loan");
        let p: &mut RoverPath = sample.payload_mut();
        p.version = RoverPath::VERSION;
        p.seq = seq;
        p.belief_seq = belief_seq;
        p.status = status;
        p.len = 1;
        p.cells[0] = seq as u32;
        sample.send().expect("send");
    }

    /// A launcher that is not scheduled while rover-nav publishes (a loaded machine) still
    /// records every path up to its buffer, tells a restarted rover-nav's numbers from a lost
    /// path, and names a lost path instead of reporting an unreachable goal.
    #[test]
    fn path_watch_keeps_a_full_buffer_and_names_a_lost_path() {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let domain = format!("wtmu_watch_{}_{nanos}", std::process::id());
        let config = wtm_ipc::config_for_domain(&domain).expect("domain");
        // Removes the domain's shared memory when the test ends, failed assertions included.
        struct Cleanup(wtm_ipc::Config);
        impl Drop for Cleanup {
            fn drop(&mut self) {
                let _ = wtm_ipc::remove_domain_resources(&self.0);
            }
        }
        let _cleanup = Cleanup(config.clone());
        {
            let node =
                wtm_ipc::create_node(&config, "watch", iceoryx2::prelude::SignalHandlingMode::Disabled)
                    .expect("node");
            let mut watch = PathWatch::connect(&node).expect("watch");
            let service = wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH).expect("service");
            let publisher = wtm_ipc::create_publisher(&service, &ROVER_PATH).expect("publisher");

            // A whole buffer of paths before the first poll: every one is recorded.
            for seq in 1..=ROVER_PATH_BUFFER as u64 {
                publish(&publisher, seq, 10 + seq, PlanOutcome::Ok.wire());
            }
            watch.poll().expect("no path lost");
            assert_eq!(watch.paths.len(), ROVER_PATH_BUFFER);
            assert_eq!(watch.on_fused(11).map(|p| p.seq), Some(1), "the first path is kept");

            // A restarted rover-nav counts from 1 again: not a loss, and its path 1 is the one
            // found by number; the first instance's path 1 is still there by belief.
            publish(&publisher, 1, 99, PlanOutcome::Ok.wire());
            watch.poll().expect("a restart is not a loss");
            assert_eq!(watch.by_seq(1).map(|p| p.belief_seq), Some(99));
            assert_eq!(watch.on_fused(11).map(|p| p.cells.clone()), Some(vec![1]));

            // One path more than the buffer between two polls: the oldest is dropped, and named.
            for seq in 2..=ROVER_PATH_BUFFER as u64 + 2 {
                publish(&publisher, seq, 200 + seq, PlanOutcome::Ok.wire());
            }
            match watch.poll() {
                Err(LaunchError::MissedRoverPaths { first: 2, last: 2, buffer }) => {
                    assert_eq!(buffer, ROVER_PATH_BUFFER);
                }
                other => panic!("expected path 2 reported lost, got {other:?}"),
            }

            assert_eq!(watch.by_seq(ROVER_PATH_BUFFER as u64 + 2).map(|p| p.belief_seq), Some(218));

            // A path rover-nav could not plan is an unreachable goal, not a lost path.
            publish(&publisher, ROVER_PATH_BUFFER as u64 + 3, 300, PlanOutcome::Infeasible.wire());
            assert!(matches!(watch.poll(), Err(LaunchError::NoRoverPath(300))));
        }
    }
}
