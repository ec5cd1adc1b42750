//! The campaign's flags of the onboard processes (docs/campaign.md, "Across the process
//! set"): the launcher gives every process of a campaign's set the same
//!
//! ```text
//! --campaign POLICY [--truth-seed S] [--sols N] [--campaign-state DIR]
//! ```
//!
//! (`--campaign-state` only matters to rover-drive). [`CampaignArgs::extract`] takes them out
//! of a process's own flags and leaves the rest (the scenario overrides) in order.

use std::path::PathBuf;

use crate::policy::Policy;

/// Why the campaign's flags were refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CampaignArgsError {
    /// A flag without its value.
    #[error("{0} needs a value")]
    MissingValue(&'static str),
    /// A value that does not parse.
    #[error("invalid value {value:?} for {flag}: {reason}")]
    Invalid {
        /// The flag.
        flag: &'static str,
        /// The value given.
        value: String,
        /// Why.
        reason: String,
    },
    /// `--truth-seed`, `--sols` or `--campaign-state` without `--campaign`.
    #[error("{0} belongs to a campaign: give --campaign POLICY too")]
    WithoutCampaign(&'static str),
}

/// A process's campaign flags.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CampaignArgs {
    /// `--campaign POLICY`.
    pub policy: Policy,
    /// `--truth-seed S`: the truth draw (default 0, the scenario's own hidden truth).
    pub draw: u64,
    /// `--sols N`: at most this many sols (caps `campaign.max_sols`).
    pub sols: Option<u32>,
    /// `--campaign-state DIR`: where rover-drive keeps the campaign's progress.
    pub state_dir: Option<PathBuf>,
}

impl CampaignArgs {
    /// The campaign flags among `args` (`None` without `--campaign`) and the other
    /// arguments, in order. `--flag=value` is accepted too.
    pub fn extract(args: &[String]) -> Result<(Option<Self>, Vec<String>), CampaignArgsError> {
        let mut rest = Vec::with_capacity(args.len());
        let (mut policy, mut draw, mut sols, mut state_dir) = (None, None, None, None);
        let mut it = args.iter();
        while let Some(arg) = it.next() {
            let (flag, inline) = match arg.split_once('=') {
                Some((f, v)) if f.starts_with("--") => (f, Some(v.to_string())),
                _ => (arg.as_str(), None),
            };
            let name: &'static str = match flag {
                "--campaign" => "--campaign",
                "--truth-seed" => "--truth-seed",
                "--sols" => "--sols",
                "--campaign-state" => "--campaign-state",
                _ => {
                    rest.push(arg.clone());
                    continue;
                }
            };
            let value = match inline {
                Some(v) => v,
                None => it.next().cloned().ok_or(CampaignArgsError::MissingValue(name))?,
            };
            let invalid = |reason: &str| CampaignArgsError::Invalid {
                flag: name,
                value: value.clone(),
                reason: reason.to_string(),
            };
            match name {
                "--campaign" => {
                    policy = Some(
                        Policy::from_name(&value)
                            .ok_or_else(|| invalid("not a policy (never, one-shot, greedy, when-to-map)"))?,
                    );
                }
                "--truth-seed" => draw = Some(value.parse::<u64>().map_err(|e| invalid(&e.to_string()))?),
                "--sols" => {
                    let n = value.parse::<u32>().map_err(|e| invalid(&e.to_string()))?;
                    if n == 0 {
                        return Err(invalid("a campaign needs at least one sol"));
                    }
                    sols = Some(n);
                }
                _ => state_dir = Some(PathBuf::from(&value)),
            }
        }
        let Some(policy) = policy else {
            for (given, flag) in [
                (draw.is_some(), "--truth-seed"),
                (sols.is_some(), "--sols"),
                (state_dir.is_some(), "--campaign-state"),
            ] {
                if given {
                    return Err(CampaignArgsError::WithoutCampaign(flag));
                }
            }
            return Ok((None, rest));
        };
        Ok((Some(Self { policy, draw: draw.unwrap_or(0), sols, state_dir }), rest))
    }

    /// The flags that give a process these arguments (what the launcher appends).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = vec!["--campaign".to_string(), self.policy.name().to_string()];
        a.extend(["--truth-seed".to_string(), self.draw.to_string()]);
        if let Some(n) = self.sols {
            a.extend(["--sols".to_string(), n.to_string()]);
        }
        if let Some(d) = &self.state_dir {
            a.extend(["--campaign-state".to_string(), d.display().to_string()]);
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn takes_the_campaign_flags_and_keeps_the_rest() {
        let (c, rest) = CampaignArgs::extract(&strings(&[
            "--images",
            "2",
            "--campaign",
            "when-to-map",
            "--sols=4",
            "--truth-seed",
            "7",
            "--camera",
            "low-res",
        ]))
        .expect("parse");
        let c = c.expect("a campaign");
        assert_eq!((c.policy, c.draw, c.sols, c.state_dir.clone()), (Policy::WhenToMap, 7, Some(4), None));
        assert_eq!(rest, strings(&["--images", "2", "--camera", "low-res"]));
        assert_eq!(CampaignArgs::extract(&c.to_args()).expect("again").0, Some(c));
        assert_eq!(
            CampaignArgs::extract(&strings(&["--images", "1"])).expect("none"),
            (None, strings(&["--images", "1"]))
        );
    }

    #[test]
    fn refuses_bad_flags_clearly() {
        for (args, what) in [
            (&["--campaign"][..], "needs a value"),
            (&["--campaign", "sometimes"], "not a policy"),
            (&["--campaign", "never", "--sols", "0"], "at least one sol"),
            (&["--campaign", "never", "--truth-seed", "-1"], "invalid value"),
            (&["--sols", "3"], "give --campaign"),
        ] {
            let e = CampaignArgs::extract(&strings(args)).expect_err("refused").to_string();
            assert!(e.contains(what), "{args:?}: {e}");
        }
    }
}
