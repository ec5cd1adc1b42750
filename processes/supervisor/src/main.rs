//! `wtm-supervisor`: starts the bare onboard process set (map-fusion, rover-nav,
//! copter-sched, as `config/processes.toml` lists them) in an iceoryx2 domain and keeps it
//! running, restarting what crashes or hangs, until SIGINT or SIGTERM; then stops every
//! process and removes the domain's resources.
//!
//! Unlike `wheretomap launch`, it runs no synthetic mission day: the measurements come from
//! the deployment's own copter (or `wheretomap inject`), and `wheretomap status` reads the set.
//!
//! ```text
//! wtm-supervisor [--domain NAME] [--processes FILE] [--scenario FILE] [--seed S] [--quiet]
//!                [-- ARGS...]
//! ```
//! `ARGS` after `--` are passed to every process (scenario overrides such as `--images 3`).

use std::path::PathBuf;
use std::process::ExitCode;

use wtm_supervisor::{SupervisorOptions, serve};

const USAGE: &str = "usage: wtm-supervisor [--domain NAME] [--processes FILE] [--scenario FILE] [--seed S] \
                     [--quiet] [-- ARGS passed to every process]";

/// The command line.
#[derive(Debug, Default, PartialEq)]
struct Args {
    domain: Option<String>,
    processes: Option<PathBuf>,
    scenario: Option<PathBuf>,
    seed: Option<u64>,
    quiet: bool,
    rest: Vec<String>,
}

fn parse(args: impl IntoIterator<Item = String>) -> Result<Option<Args>, String> {
    let mut out = Args::default();
    let mut it = args.into_iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--domain" => {
                let d = value()?;
                wtm_ipc::validate_domain(&d).map_err(|e| format!("--domain: {e}"))?;
                out.domain = Some(d);
            }
            "--processes" => out.processes = Some(PathBuf::from(value()?)),
            "--scenario" => out.scenario = Some(PathBuf::from(value()?)),
            "--seed" => {
                let v = value()?;
                out.seed = Some(v.parse().map_err(|_| format!("--seed: `{v}` is not an unsigned integer"))?);
            }
            "--quiet" => out.quiet = true,
            "-h" | "--help" => return Ok(None),
            "--" => {
                out.rest = it.collect();
                break;
            }
            other => return Err(format!("unknown argument `{other}`")),
        }
    }
    Ok(Some(out))
}

fn main() -> ExitCode {
    let args = match parse(std::env::args().skip(1)) {
        Ok(Some(a)) => a,
        Ok(None) => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("wtm-supervisor: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let mut opts = match SupervisorOptions::load(args.processes.as_deref()) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("wtm-supervisor: {e}");
            return ExitCode::from(2);
        }
    };
    opts.domain = args.domain;
    opts.scenario = args.scenario;
    opts.seed = args.seed;
    opts.log = !args.quiet;
    for p in &mut opts.processes {
        p.args.extend(args.rest.iter().cloned());
    }
    let started = |domain: &str| eprintln!("wtm-supervisor: serving in domain {domain}; stop with Ctrl-C");
    match serve(opts, started) {
        Ok(report) => {
            eprintln!("wtm-supervisor: stopped ({:?})", report.reason);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("wtm-supervisor: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(a: &[&str]) -> Result<Option<Args>, String> {
        parse(a.iter().map(|s| s.to_string()))
    }

    #[test]
    fn parses_flags_and_passes_the_rest_on() {
        let a = args(&["--domain", "d1", "--seed", "7", "--quiet", "--", "--images", "3"])
            .expect("ok")
            .expect("args");
        assert_eq!(a.domain.as_deref(), Some("d1"));
        assert_eq!((a.seed, a.quiet), (Some(7), true));
        assert_eq!(a.rest, ["--images", "3"]);
        assert_eq!(args(&["--help"]), Ok(None));
    }

    #[test]
    fn refuses_bad_input_by_name() {
        assert_eq!(args(&["--seed", "x"]), Err("--seed: `x` is not an unsigned integer".into()));
        assert_eq!(args(&["--domain"]), Err("--domain needs a value".into()));
        assert_eq!(args(&["--bogus"]), Err("unknown argument `--bogus`".into()));
        assert!(args(&["--domain", "no/slash"]).expect_err("bad domain").starts_with("--domain:"));
    }
}
