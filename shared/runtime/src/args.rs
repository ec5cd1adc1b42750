//! The command-line arguments every process of the set accepts.
//!
//! ```text
//! <process> --domain NAME [--scenario FILE] [--seed S] [--config FILE] [--heartbeat-ms MS] [own flags..]
//! ```
//! Flags may also be written `--flag=value`. Flags this parser does not know are returned
//! in [`CommonArgs::rest`] (in order) for the process's own parser.

use std::path::PathBuf;
use std::time::Duration;

/// Default `--config`.
pub const DEFAULT_CONFIG: &str = "config/processes.toml";
/// Default heartbeat period when `--heartbeat-ms` is not given, ms.
pub const DEFAULT_HEARTBEAT_MS: u64 = 100;

/// Errors of [`CommonArgs::parse`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ArgsError {
    /// `--domain` is missing.
    #[error("--domain NAME is required")]
    MissingDomain,
    /// A flag without its value.
    #[error("{0} needs a value")]
    MissingValue(String),
    /// A value that does not parse.
    #[error("invalid value {value:?} for {flag}: {reason}")]
    InvalidValue {
        /// The flag.
        flag: String,
        /// The value given.
        value: String,
        /// Why it was rejected.
        reason: String,
    },
}

/// Arguments common to every process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommonArgs {
    /// iceoryx2 domain (`--domain`, required): every resource carries the prefix `<domain>_`.
    pub domain: String,
    /// Scenario file (`--scenario`), `None` for the default scenario.
    pub scenario: Option<PathBuf>,
    /// Site seed override (`--seed`); `None` keeps the scenario's.
    pub seed: Option<u64>,
    /// Process-set configuration (`--config`, default `config/processes.toml`).
    pub config: PathBuf,
    /// Heartbeat period (`--heartbeat-ms`, default 100 ms; the supervisor always passes it).
    pub heartbeat_period: Duration,
    /// Arguments not recognised here, in order, for the process's own parser.
    pub rest: Vec<String>,
}

impl CommonArgs {
    /// Parses `std::env::args()` (skipping the program name).
    pub fn from_env() -> Result<Self, ArgsError> {
        Self::parse(std::env::args().skip(1))
    }

    /// Parses arguments (without the program name).
    pub fn parse<I, S>(args: I) -> Result<Self, ArgsError>
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        let mut domain = None;
        let mut scenario = None;
        let mut seed = None;
        let mut config = PathBuf::from(DEFAULT_CONFIG);
        let mut heartbeat_ms = DEFAULT_HEARTBEAT_MS;
        let mut rest = Vec::new();
        let mut it = args.into_iter().map(Into::into);
        while let Some(arg) = it.next() {
            let (flag, inline) = match arg.split_once('=') {
                Some((f, v)) if f.starts_with("--") => (f.to_string(), Some(v.to_string())),
                _ => (arg.clone(), None),
            };
            let known =
                matches!(flag.as_str(), "--domain" | "--scenario" | "--seed" | "--config" | "--heartbeat-ms");
            if !known {
                rest.push(arg);
                continue;
            }
            let value = match inline {
                Some(v) => v,
                None => it.next().ok_or_else(|| ArgsError::MissingValue(flag.clone()))?,
            };
            match flag.as_str() {
                "--domain" => {
                    wtm_ipc::validate_domain(&value).map_err(|e| ArgsError::InvalidValue {
                        flag: flag.clone(),
                        value: value.clone(),
                        reason: e.to_string(),
                    })?;
                    domain = Some(value);
                }
                "--scenario" => scenario = Some(PathBuf::from(value)),
                "--config" => config = PathBuf::from(value),
                "--seed" => seed = Some(parse_u64(&flag, &value)?),
                _ => {
                    heartbeat_ms = parse_u64(&flag, &value)?;
                    if heartbeat_ms == 0 {
                        return Err(ArgsError::InvalidValue {
                            flag,
                            value,
                            reason: "must be at least 1 ms".into(),
                        });
                    }
                }
            }
        }
        Ok(Self {
            domain: domain.ok_or(ArgsError::MissingDomain)?,
            scenario,
            seed,
            config,
            heartbeat_period: Duration::from_millis(heartbeat_ms),
            rest,
        })
    }
}

fn parse_u64(flag: &str, value: &str) -> Result<u64, ArgsError> {
    value.parse::<u64>().map_err(|e| ArgsError::InvalidValue {
        flag: flag.to_string(),
        value: value.to_string(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_common_and_keeps_rest() {
        let a =
            CommonArgs::parse(["--domain", "d1", "--seed=7", "--crash-after", "3", "--heartbeat-ms", "20"])
                .expect("parse");
        assert_eq!(a.domain, "d1");
        assert_eq!(a.seed, Some(7));
        assert_eq!(a.heartbeat_period, Duration::from_millis(20));
        assert_eq!(a.rest, vec!["--crash-after".to_string(), "3".to_string()]);
        assert_eq!(a.config, PathBuf::from(DEFAULT_CONFIG));
    }

    #[test]
    fn rejects_bad_input() {
        assert_eq!(CommonArgs::parse(["--seed", "1"]), Err(ArgsError::MissingDomain));
        assert!(matches!(CommonArgs::parse(["--domain"]), Err(ArgsError::MissingValue(_))));
        assert!(matches!(CommonArgs::parse(["--domain", "a b"]), Err(ArgsError::InvalidValue { .. })));
        assert!(matches!(
            CommonArgs::parse(["--domain", "d", "--seed", "x"]),
            Err(ArgsError::InvalidValue { .. })
        ));
        assert!(matches!(
            CommonArgs::parse(["--domain", "d", "--heartbeat-ms", "0"]),
            Err(ArgsError::InvalidValue { .. })
        ));
    }
}
