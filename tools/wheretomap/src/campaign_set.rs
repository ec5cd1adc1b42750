//! `wheretomap launch --campaign` (`tools/launch.sh --campaign`): the multi-sol campaign on
//! the onboard process set (docs/campaign.md, "Across the process set"). The supervisor runs
//! map-fusion, rover-nav, copter-sched and rover-drive (config/processes-campaign.toml) with
//! the campaign's flags; the launcher only watches rover-drive's `wheretomap/rover_state`,
//! prints each sol as it ends, and when the campaign is over writes the same JSON and picture
//! as `wheretomap campaign` (the same bytes, for the same scenario, policy and truth draw),
//! then shuts the set down.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use wtm_campaign::ipc::{check_capacity, read_state};
use wtm_campaign::{CampaignArgs, CampaignSettings, CampaignState, Phase, Policy};
use wtm_ipc::{BELIEF, ROVER_STATE, RoverState, TypedSubscriber, Versioned};
use wtm_mission::{MissionSetup, Overrides};

use crate::campaign::{CampaignJson, campaign_json, sol_line};
use crate::mission_day::LaunchError;
use wtm_supervisor::{SupervisedState, Supervisor, SupervisorError, SupervisorOptions};

/// The campaign's process-set configuration built into the binary, used when
/// `config/processes-campaign.toml` is not found in the working directory.
pub const DEFAULT_CAMPAIGN_PROCESSES_TOML: &str = include_str!("../../../config/processes-campaign.toml");

/// How to run the campaign on the process set.
#[derive(Debug, Clone)]
pub struct CampaignLaunchOptions {
    /// Scenario file (`None`: the built-in default).
    pub scenario: Option<PathBuf>,
    /// Overrides passed to every process.
    pub overrides: Overrides,
    /// The policy.
    pub policy: Policy,
    /// The truth draw (0: the scenario's own hidden truth).
    pub draw: u64,
    /// At most this many sols.
    pub sols: Option<u32>,
    /// iceoryx2 domain (`None`: a fresh unique one).
    pub domain: Option<String>,
    /// Process-set file (`None`: `config/processes-campaign.toml` if present, else the
    /// built-in one).
    pub processes: Option<PathBuf>,
    /// Write the campaign's JSON (as `wheretomap campaign --json`).
    pub json: Option<PathBuf>,
    /// Draw the campaign (as `wheretomap campaign --png`).
    pub png: Option<PathBuf>,
    /// Longest wait for the campaign to move on (from one request or measurement to the next).
    pub step_timeout: Duration,
    /// Where the process binaries are (`None`: beside the current executable).
    pub bin_dir: Option<PathBuf>,
    /// Log the supervisor's state changes to stderr.
    pub log: bool,
    /// Print each sol's line to stderr as it ends (the returned text has them too).
    pub progress: bool,
}

/// What the campaign on the process set gave.
#[derive(Debug, Clone)]
pub struct CampaignSetReport {
    /// The domain it ran in.
    pub domain: String,
    /// The printed report.
    pub text: String,
    /// The campaign's JSON.
    pub json: CampaignJson,
    /// Process restarts during the campaign.
    pub restarts: u64,
    /// Wall-clock time from start to the end of the campaign, s.
    pub seconds: f64,
}

/// The supervisor options of a campaign: the process-set file, the scenario, and the
/// overrides and campaign flags for every process.
pub fn campaign_supervisor_options(
    opts: &CampaignLaunchOptions,
) -> Result<SupervisorOptions, SupervisorError> {
    let default = Path::new("config/processes-campaign.toml");
    let mut sup = match &opts.processes {
        Some(p) => SupervisorOptions::from_config_file(p)?,
        None if default.is_file() => SupervisorOptions::from_config_file(default)?,
        None => SupervisorOptions::from_toml_str(DEFAULT_CAMPAIGN_PROCESSES_TOML)?,
    };
    sup.domain = opts.domain.clone();
    sup.scenario = opts.scenario.clone();
    sup.seed = opts.overrides.seed;
    sup.bin_dir = opts.bin_dir.clone();
    sup.handle_signals = true;
    sup.log = opts.log;
    let mut extra = opts.overrides.to_args();
    extra.extend(
        CampaignArgs { policy: opts.policy, draw: opts.draw, sols: opts.sols, state_dir: None }.to_args(),
    );
    for p in &mut sup.processes {
        p.args.extend(extra.iter().cloned());
    }
    Ok(sup)
}

/// The launcher's ports, connected before any process starts.
struct Watch {
    states: TypedSubscriber<RoverState>,
    _state_service: wtm_ipc::TypedService<RoverState>,
    beliefs: wtm_ipc::BeliefSubscriber,
    _belief_service: wtm_ipc::BeliefService,
    _node: wtm_ipc::IpcNode,
}

impl Watch {
    fn connect(domain: &str) -> Result<Self, LaunchError> {
        let config = wtm_ipc::config_for_domain(domain)?;
        let node = wtm_ipc::create_node(
            &config,
            &format!("campaign-{}", std::process::id()),
            iceoryx2::prelude::SignalHandlingMode::Disabled,
        )?;
        let state_service = wtm_ipc::open_service::<RoverState>(&node, &ROVER_STATE)?;
        let states = wtm_ipc::create_subscriber(&state_service, &ROVER_STATE)?;
        let belief_service = wtm_ipc::open_belief_service(&node, &BELIEF)?;
        let beliefs = wtm_ipc::belief_subscriber(&belief_service, &BELIEF)?;
        Ok(Self {
            states,
            _state_service: state_service,
            beliefs,
            _belief_service: belief_service,
            _node: node,
        })
    }
}

/// Runs the campaign on the process set; writes `--json` and `--png`.
pub fn run_campaign_set(opts: &CampaignLaunchOptions) -> Result<CampaignSetReport, LaunchError> {
    let started = Instant::now();
    let setup = MissionSetup::load_or_default(opts.scenario.as_deref(), &opts.overrides)?;
    let settings = CampaignSettings::new(&setup, opts.sols, opts.overrides.images)
        .map_err(|e| LaunchError::Campaign(e.to_string()))?;
    check_capacity(&setup, &settings).map_err(|e| LaunchError::Campaign(e.to_string()))?;
    let (mut sup, watch) = Supervisor::start_with(campaign_supervisor_options(opts)?, Watch::connect)?;
    let domain = sup.domain().to_string();
    let result = watch_campaign(&mut sup, watch, &setup, &settings, opts, started);
    match sup.stop() {
        Ok(_) if opts.domain.is_none() => {
            let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("wheretomap-{domain}")));
        }
        Ok(_) => {}
        Err(e) => eprintln!("wheretomap: shutdown: {e}"),
    }
    let (report, state, mask) = result?;
    if let Some(path) = &opts.json {
        crate::report::write_json(path, &report.json)
            .map_err(|e| LaunchError::Write { path: path.display().to_string(), reason: e.cause() })?;
    }
    if let Some(path) = &opts.png {
        crate::campaign_render::write_campaign_png(path, &setup, &settings, &state, &mask)?;
    }
    Ok(report)
}

type Watched = (CampaignSetReport, CampaignState, Vec<u8>);

fn watch_campaign(
    sup: &mut Supervisor,
    watch: Watch,
    setup: &MissionSetup,
    settings: &CampaignSettings,
    opts: &CampaignLaunchOptions,
    started: Instant,
) -> Result<Watched, LaunchError> {
    let grid = *setup.grid();
    let mut text = format!(
        "campaign on the process set in domain {}: scenario {} (seed {}), truth draw {}; {} images per sortie, {} m per sol\npolicy {}:\n",
        sup.domain(),
        setup.scenario.site.name,
        setup.scenario.site.seed,
        opts.draw,
        settings.config.images_per_sortie,
        settings.config.drive_per_sol_m,
        opts.policy.name()
    );
    let mut state = CampaignState::new(setup, settings, opts.policy, opts.draw);
    let mut printed = 0usize;
    let mut last_move = Instant::now();
    let mut seen = (0u64, 0u32, 0u64);
    let mut belief: Option<(u64, Vec<wtm_belief::BeliefCell>)> = None;
    loop {
        let mut phase = None;
        let mut failed = false;
        while let Ok(Some(s)) = watch.states.receive() {
            let rs: &RoverState = s.payload();
            if !rs.is_current_version() {
                continue;
            }
            match read_state(rs, setup, &mut state) {
                Ok(p) => {
                    phase = Some(p);
                    failed = rs.failed == 1;
                    let now = (rs.request, rs.phase, rs.belief_version);
                    if now != seen {
                        seen = now;
                        last_move = Instant::now();
                    }
                }
                Err(e) => return Err(LaunchError::Campaign(format!("rover-drive's state: {e}"))),
            }
        }
        // The newest fused belief (for the fingerprint at the end).
        while let Ok(Some(s)) = watch.beliefs.receive() {
            let h = *s.user_header();
            if h.predicted == 0 && wtm_ipc::check_belief(&s).is_ok() {
                belief = Some((h.source_measurement_seq, wtm_ipc::cells_as_belief(s.payload()).to_vec()));
            }
        }
        for r in &state.records[printed.min(state.records.len())..] {
            let line = sol_line(&grid, r);
            if opts.progress {
                eprintln!("{line}");
            }
            text.push_str(&line);
            text.push('\n');
        }
        printed = state.records.len();
        if failed {
            return Err(LaunchError::Campaign(format!(
                "rover-drive stopped the campaign in sol {} (its log says why); set status:\n{}",
                state.sol,
                sup.status()
            )));
        }
        if phase == Some(Phase::Done) && belief.as_ref().is_some_and(|(v, _)| *v == state.belief_version) {
            break;
        }
        let status = sup.status();
        if let Some(p) = status.processes.iter().find(|p| p.state == SupervisedState::Failed) {
            return Err(LaunchError::Campaign(format!(
                "{} failed (restarted too often; its log says why); set status:\n{status}",
                p.name
            )));
        }
        if last_move.elapsed() > opts.step_timeout {
            return Err(LaunchError::Timeout {
                phase: "the campaign's next step",
                seconds: opts.step_timeout.as_secs_f64(),
                status: format!("{}", sup.status()),
            });
        }
        if sup.step(Duration::from_millis(10))?.termination_requested {
            return Err(LaunchError::Interrupted("the campaign"));
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    let cells = belief.map(|(_, c)| c).unwrap_or_default();
    let json = campaign_json(setup, &state, &cells, false);
    text.push_str(&format!(
        "  Omega_true {:.4} (J_initial {:.4}), {} flight(s), {:.2} Wh, {}; belief sha256 {}; restarts {}; {:.2} s\n",
        json.omega_true,
        json.j_initial,
        json.flights,
        json.energy_wh,
        if json.reached_goal {
            "goal reached".to_string()
        } else {
            format!("goal not reached in {} sols", json.sols.len())
        },
        json.belief_sha256,
        sup.status().total_restarts,
        seconds
    ));
    let mask = wtm_campaign::campaign_mask(setup).map_err(|e| LaunchError::Campaign(e.to_string()))?;
    let report = CampaignSetReport {
        domain: sup.domain().to_string(),
        text,
        json,
        restarts: sup.status().total_restarts,
        seconds,
    };
    Ok((report, state, mask))
}
