//! `wheretomap bench flight`: the instructions of one full rover-copter iteration, stage by
//! stage, counted by valgrind's callgrind, and what they mean on flight computers.
//!
//! - **What runs:** a child process of this same binary (`wtm-bench flight --callgrind-child`)
//!   under `valgrind --tool=callgrind` builds the mission of the default scenario
//!   (config/jezero.toml built in, n = 3; `--quick`: config/small.toml) and runs one
//!   [`Mission::run`] (the paper's Algorithm 2: rover path, copter plan, predictive update,
//!   rover path, until the plan stops changing). Nothing else is measured in the child.
//! - **Attribution:** every stage is an out-of-line function (`#[inline(never)]`), so
//!   `callgrind_annotate --inclusive=yes` gives the instructions spent inside it and
//!   everything it calls, summed over its calls: [`stage_site_build`] (the scenario, the
//!   synthetic site and the planner inputs), `RoverPlanner::plan` (every rover solve),
//!   `RoverPlanner::hull_search` (the exact-quantile part of those solves), the
//!   `CopterPlanner::plan` solve, `predict_belief` and [`stage_iteration`] (the whole
//!   `Mission::run`). The stages nest: the rover solves include the hull search, and the
//!   iteration includes the three planning stages.
//! - **Flight computers:** instructions / 300 MIPS for a RAD750-class computer (a RAD750
//!   at 200 MHz does 240-366 MIPS), and instructions / (2.26 GHz x
//!   [`SNAPDRAGON_IPC`]) for one Snapdragon 801 (Krait 400) core like Ingenuity's. Callgrind
//!   counts x86-64 instructions; a PowerPC or ARMv7 build needs a similar number of
//!   instructions (both are RISC load/store machines with more registers than x86's 16),
//!   which is the assumption behind both figures.
//! - **Target:** the whole iteration within [`TARGET_INSTRUCTIONS`] = 2.5e9 instructions
//!   (8.3 s on the RAD750-class computer), correlated belief included.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde::Serialize;
use wtm_mission::{MissionSetup, Overrides};
use wtm_planner::iteration::Mission;

/// Instructions the whole iteration should stay within.
pub const TARGET_INSTRUCTIONS: f64 = 2.5e9;
/// Instructions per second of the RAD750-class flight computer.
pub const RAD750_IPS: f64 = 300e6;
/// Clock of one Snapdragon 801 (Krait 400) core, Hz.
pub const SNAPDRAGON_HZ: f64 = 2.26e9;
/// Instructions per cycle assumed for the Snapdragon core on this code (branchy graph search
/// and floating point over arrays larger than its 2 MB L2): 1.0, about half of Krait 400's
/// 3-wide peak.
pub const SNAPDRAGON_IPC: f64 = 1.0;
/// The images per flight of the full bench (n = 3, the paper's largest in Table I).
pub const IMAGES: usize = 3;

/// The stages, in report order: name, the function callgrind attributes it to (demangled
/// path, matched at the end of callgrind_annotate's function name).
pub const STAGES: [(&str, &str); 6] = [
    ("site build", "wtm_benches::flight::stage_site_build"),
    ("rover solves", "wtm_planner::rover::RoverPlanner::plan"),
    ("hull search", "wtm_planner::rover::RoverPlanner::hull_search"),
    ("copter solve", "wtm_planner::copter::planner::CopterPlanner::plan"),
    ("predictive update", "wtm_planner::copter::predict::predict_belief"),
    ("total iteration", "wtm_benches::flight::stage_iteration"),
];

/// Options of `wheretomap bench flight`.
#[derive(Debug, Clone, Default)]
pub struct FlightBenchOptions {
    /// config/small.toml instead of the default scenario (CI: seconds, not minutes).
    pub quick: bool,
    /// Also write the report as JSON to this file.
    pub json: Option<PathBuf>,
    /// The wheretomap binary to run under callgrind; `None` = the current executable (tests
    /// pass `CARGO_BIN_EXE_wheretomap`, as the test binary is not wheretomap).
    pub exe: Option<PathBuf>,
}

/// Why the flight bench could not run.
#[derive(Debug, thiserror::Error)]
pub enum FlightBenchError {
    /// valgrind (or callgrind_annotate) is not installed.
    #[error(
        "{tool} is not installed or not on PATH ({detail}); the flight bench counts instructions with valgrind's callgrind: install valgrind (e.g. `apt-get install valgrind`)"
    )]
    ValgrindMissing {
        /// The missing program.
        tool: &'static str,
        /// Why running it failed.
        detail: String,
    },
    /// The scenario could not be set up.
    #[error("scenario: {0}")]
    Mission(#[from] wtm_mission::MissionError),
    /// The planners refused the iteration.
    #[error("iteration: {0}")]
    Iteration(#[from] wtm_planner::iteration::IterationError),
    /// The callgrind child failed or its output could not be read.
    #[error("callgrind: {0}")]
    Callgrind(String),
    /// A stage's function was not in callgrind's profile.
    #[error("callgrind's profile has no function {function} (stage {stage}); was it inlined?")]
    StageMissing {
        /// The stage.
        stage: &'static str,
        /// Its function.
        function: &'static str,
    },
    /// The child's summary line could not be written or read.
    #[error("serialising the report: {0}")]
    Json(#[from] serde_json::Error),
    /// Writing the `--json` report failed.
    #[error(transparent)]
    Report(#[from] wheretomap::report::ReportError),
}

/// One stage's instructions.
#[derive(Debug, Clone, Serialize)]
pub struct StageFigures {
    /// Stage name.
    pub stage: String,
    /// The function it is attributed to.
    pub function: String,
    /// Instructions inside it (inclusive, summed over its calls).
    pub instructions: u64,
    /// Share of the whole iteration, percent.
    pub pct_of_iteration: f64,
    /// Seconds on a 300-MIPS RAD750-class computer.
    pub rad750_s: f64,
    /// Seconds on one Snapdragon 801 core at 2.26 GHz and [`SNAPDRAGON_IPC`].
    pub snapdragon_s: f64,
}

/// What the child's iteration did (its summary line).
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct IterationSummary {
    /// Scenario name.
    pub scenario: String,
    /// Grid width x height, cells.
    pub cells: u64,
    /// Images per flight (n).
    pub images: usize,
    /// Copter plans made (passes of steps 2-4, including the confirming one).
    pub copter_plans: usize,
    /// Whether the plan stopped changing before the cap.
    pub converged: bool,
    /// Reduction rate of the iteration, percent.
    pub reduction_rate_pct: f64,
    /// Images of the final plan.
    pub final_images: usize,
}

/// The report of `wheretomap bench flight`.
#[derive(Debug, Clone, Serialize)]
pub struct FlightBenchReport {
    /// Quick mode.
    pub quick: bool,
    /// What the child ran.
    pub iteration: IterationSummary,
    /// The stages (nested: see the module docs).
    pub stages: Vec<StageFigures>,
    /// Instructions of the whole iteration (`Mission::run`).
    pub iteration_instructions: u64,
    /// Instructions of the whole child program (start-up, site, iteration, exit).
    pub program_instructions: u64,
    /// The target for the whole iteration.
    pub target_instructions: f64,
    /// `iteration_instructions <= target_instructions`.
    pub within_target: bool,
    /// RAD750-class instructions per second assumed.
    pub rad750_ips: f64,
    /// Snapdragon 801 core clock assumed, Hz.
    pub snapdragon_hz: f64,
    /// Snapdragon instructions per cycle assumed.
    pub snapdragon_ipc: f64,
    /// How the counts were taken.
    pub method: String,
}

/// Builds the mission setup (scenario, synthetic site, planner inputs): the "site build"
/// stage, out of line for callgrind.
#[inline(never)]
pub fn stage_site_build(quick: bool) -> Result<MissionSetup, wtm_mission::MissionError> {
    let overrides = Overrides { images: Some(IMAGES), ..Overrides::default() };
    if quick {
        let text = include_str!("../../config/small.toml");
        MissionSetup::from_toml(text, "config/small.toml", Path::new("."), &overrides)
    } else {
        MissionSetup::load_or_default(None, &overrides)
    }
}

/// One whole iteration (`Mission::run`): the "total iteration" stage, out of line for
/// callgrind.
#[inline(never)]
pub fn stage_iteration(
    mission: &mut Mission,
    setup: &MissionSetup,
) -> Result<IterationSummary, FlightBenchError> {
    let out = mission.run(&setup.inputs(), &setup.settings)?;
    let g = setup.grid();
    Ok(IterationSummary {
        scenario: setup.scenario.site.name.clone(),
        cells: g.cells() as u64,
        images: setup.constraints.max_images,
        copter_plans: out.trace.len() + usize::from(out.converged),
        converged: out.converged,
        reduction_rate_pct: out.reduction_rate_pct,
        final_images: out.plan.observations().len(),
    })
}

/// The prefix of the child's summary line on stdout.
const CHILD_LINE: &str = "flight-child: ";

/// The callgrind child (`wtm-bench flight --callgrind-child`): builds the mission and runs one
/// iteration, then prints its summary line. Nothing else is done, so the profile holds
/// only the measured work and the process's start-up.
pub fn run_callgrind_child(quick: bool) -> Result<(), FlightBenchError> {
    let setup = stage_site_build(quick)?;
    let mut mission = Mission::new(*setup.grid(), setup.capacities)?;
    let summary = stage_iteration(&mut mission, &setup)?;
    println!("{CHILD_LINE}{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// Checks that `tool` can be started (`valgrind --help` exits 0; callgrind_annotate 3.19
/// exits 255 on `--help` and `--version`, so for it only the start counts).
fn require(tool: &'static str, must_succeed: bool) -> Result<(), FlightBenchError> {
    match Command::new(tool).arg("--help").stdout(Stdio::null()).stderr(Stdio::null()).status() {
        Ok(s) if s.success() || !must_succeed => Ok(()),
        Ok(s) => Err(FlightBenchError::ValgrindMissing {
            tool,
            detail: format!("`{tool} --help` exited with {s}"),
        }),
        Err(e) => Err(FlightBenchError::ValgrindMissing { tool, detail: e.to_string() }),
    }
}

/// Inclusive instructions per function from `callgrind_annotate --inclusive=yes` output:
/// lines `  1,234,567 (12.34%)  file:function [object]`. Returns (function, count) pairs.
pub fn parse_annotate(text: &str) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    for line in text.lines() {
        let t = line.trim_start();
        let Some((num, rest)) = t.split_once(char::is_whitespace) else { continue };
        let Ok(n) = num.replace(',', "").parse::<u64>() else { continue };
        // Skip the "(12.34%)" column if present.
        let rest = rest.trim_start();
        let rest = if rest.starts_with('(') { rest.split_once(')').map_or(rest, |(_, r)| r) } else { rest };
        let rest = rest.trim();
        // "file:function [object]": drop the object, then the file.
        let rest = rest.rsplit_once(" [").map_or(rest, |(f, _)| f);
        let function =
            rest.split_once(':').map_or(rest, |(file, f)| if file.contains(' ') { rest } else { f });
        out.push((function.trim().to_string(), n));
    }
    out
}

/// The summary total of a callgrind output file (`summary:` or `totals:` line).
fn callgrind_total(text: &str) -> Option<u64> {
    text.lines()
        .find_map(|l| l.strip_prefix("summary:").or_else(|| l.strip_prefix("totals:")))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
}

/// The instructions of `function`: the largest inclusive count of a profile entry whose name
/// is the function (possibly with a generic or hash suffix).
fn find_function(profile: &[(String, u64)], function: &str) -> Option<u64> {
    profile
        .iter()
        .filter(|(name, _)| {
            name == function
                || name
                    .strip_prefix(function)
                    .is_some_and(|rest| rest.starts_with("::h") || rest.starts_with('<'))
                || name.ends_with(&format!("<{function}>"))
        })
        .map(|&(_, n)| n)
        .max()
}

/// Runs the flight bench (see the module docs).
pub fn run_flight_bench(opts: &FlightBenchOptions) -> Result<FlightBenchReport, FlightBenchError> {
    require("valgrind", true)?;
    require("callgrind_annotate", false)?;
    let exe = match &opts.exe {
        Some(p) => p.clone(),
        None => std::env::current_exe()
            .map_err(|e| FlightBenchError::Callgrind(format!("current executable: {e}")))?,
    };
    let out_file = std::env::temp_dir().join(format!("wtm-bench-flight-{}.callgrind", std::process::id()));
    let mut cmd = Command::new("valgrind");
    cmd.arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out_file.display()))
        .arg(&exe)
        .args(["flight", "--callgrind-child"]);
    if opts.quick {
        cmd.arg("--quick");
    }
    let child = cmd
        .stderr(Stdio::piped())
        .stdout(Stdio::piped())
        .output()
        .map_err(|e| FlightBenchError::ValgrindMissing { tool: "valgrind", detail: e.to_string() })?;
    let stdout = String::from_utf8_lossy(&child.stdout);
    let summary_line = stdout.lines().find_map(|l| l.strip_prefix(CHILD_LINE));
    if !child.status.success() || summary_line.is_none() {
        let _ = std::fs::remove_file(&out_file);
        let stderr = String::from_utf8_lossy(&child.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(8).collect();
        return Err(FlightBenchError::Callgrind(format!(
            "child `{} flight --callgrind-child` exited with {}: {}",
            exe.display(),
            child.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
        )));
    }
    let iteration: IterationSummary = serde_json::from_str(summary_line.unwrap_or_default())?;
    let raw = std::fs::read_to_string(&out_file)
        .map_err(|e| FlightBenchError::Callgrind(format!("{}: {e}", out_file.display())))?;
    let program_instructions =
        callgrind_total(&raw).ok_or_else(|| FlightBenchError::Callgrind("no summary line".into()))?;
    let annotate = Command::new("callgrind_annotate")
        .args(["--inclusive=yes", "--threshold=100"])
        .arg(&out_file)
        .output()
        .map_err(|e| FlightBenchError::ValgrindMissing {
            tool: "callgrind_annotate",
            detail: e.to_string(),
        })?;
    let _ = std::fs::remove_file(&out_file);
    if !annotate.status.success() {
        return Err(FlightBenchError::Callgrind(format!(
            "callgrind_annotate exited with {}: {}",
            annotate.status,
            String::from_utf8_lossy(&annotate.stderr)
        )));
    }
    let profile = parse_annotate(&String::from_utf8_lossy(&annotate.stdout));
    let mut counts = Vec::with_capacity(STAGES.len());
    for (stage, function) in STAGES {
        counts.push(
            find_function(&profile, function).ok_or(FlightBenchError::StageMissing { stage, function })?,
        );
    }
    let iteration_instructions = counts[STAGES.len() - 1];
    let stages = STAGES
        .iter()
        .zip(&counts)
        .map(|(&(stage, function), &n)| StageFigures {
            stage: stage.to_string(),
            function: function.to_string(),
            instructions: n,
            pct_of_iteration: 100.0 * n as f64 / iteration_instructions.max(1) as f64,
            rad750_s: n as f64 / RAD750_IPS,
            snapdragon_s: n as f64 / (SNAPDRAGON_HZ * SNAPDRAGON_IPC),
        })
        .collect();
    let report = FlightBenchReport {
        quick: opts.quick,
        iteration,
        stages,
        iteration_instructions,
        program_instructions,
        target_instructions: TARGET_INSTRUCTIONS,
        within_target: iteration_instructions as f64 <= TARGET_INSTRUCTIONS,
        rad750_ips: RAD750_IPS,
        snapdragon_hz: SNAPDRAGON_HZ,
        snapdragon_ipc: SNAPDRAGON_IPC,
        method: format!(
            "valgrind --tool=callgrind on `{} flight --callgrind-child{}`; callgrind_annotate --inclusive=yes per out-of-line stage function",
            exe.file_name().map_or_else(|| exe.display().to_string(), |f| f.to_string_lossy().to_string()),
            if opts.quick { " --quick" } else { "" }
        ),
    };
    if let Some(path) = &opts.json {
        super::write_report(path, &report)?;
    }
    Ok(report)
}

impl fmt::Display for FlightBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let it = &self.iteration;
        writeln!(
            f,
            "flight bench{}: one iteration of {} ({} cells), n = {}: {} copter plan(s), converged {}, reduction {:.2} %, {} image(s)",
            if self.quick { " (quick)" } else { "" },
            it.scenario,
            it.cells,
            it.images,
            it.copter_plans,
            it.converged,
            it.reduction_rate_pct,
            it.final_images
        )?;
        writeln!(
            f,
            "  {:<18} {:>15} {:>8} {:>12} {:>14}",
            "stage", "instructions", "% iter", "RAD750 s", "Snapdragon s"
        )?;
        for s in &self.stages {
            writeln!(
                f,
                "  {:<18} {:>15} {:>7.1}% {:>12.3} {:>14.4}",
                s.stage, s.instructions, s.pct_of_iteration, s.rad750_s, s.snapdragon_s
            )?;
        }
        writeln!(
            f,
            "  whole iteration {} instructions vs target {:.1e}: {} ({:.1} % of it); whole child program {}",
            self.iteration_instructions,
            self.target_instructions,
            if self.within_target { "within target" } else { "OVER target" },
            100.0 * self.iteration_instructions as f64 / self.target_instructions,
            self.program_instructions
        )?;
        writeln!(
            f,
            "  RAD750-class: {:.0} MIPS; Snapdragon 801 core: {:.2} GHz at an assumed IPC of {:.1}",
            self.rad750_ips / 1e6,
            self.snapdragon_hz / 1e9,
            self.snapdragon_ipc
        )?;
        writeln!(
            f,
            "  stages nest: rover solves include the hull search; the iteration includes rover, copter and predictive stages"
        )?;
        writeln!(f, "  method: {}", self.method)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_callgrind_annotate_lines() {
        let text = "\
--------------------------------------------------------------------------------
Ir
--------------------------------------------------------------------------------
1,234,567,890 (100.0%)  PROGRAM TOTALS
  987,654 (80.00%)  ???:wtm_benches::flight::stage_iteration [/x/wtm-bench]
  12,345 ( 1.00%)  shared/planner/src/copter/predict.rs:wtm_planner::copter::predict::predict_belief [/x/wtm-bench]
";
        let p = parse_annotate(text);
        assert_eq!(find_function(&p, "wtm_benches::flight::stage_iteration"), Some(987_654));
        assert_eq!(find_function(&p, "wtm_planner::copter::predict::predict_belief"), Some(12_345));
        assert_eq!(find_function(&p, "wtm_planner::rover::RoverPlanner::plan"), None);
    }
}
