//! What a locomotion group tells its members beyond the runtime's environment
//! ([`cb_runtime::member`]).
//!
//! | variable | meaning |
//! |---|---|
//! | `CB_TRIALS` | learning trials, over a learner's own `--trials` (`cb launch --trials`) |

/// The environment variable of [`GroupSettings::trials`].
pub const TRIALS_ENV: &str = "CB_TRIALS";

/// The group's settings every locomotion node constructor is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GroupSettings {
    /// Learning trials asked of the group, over the learner's own; `None`: its own.
    pub trials: Option<u64>,
    /// The learner prints one line per trial (a member process always does; an in-process run
    /// with `--verbose`).
    pub trial_lines: bool,
}

impl Default for GroupSettings {
    fn default() -> Self {
        Self {
            trials: None,
            trial_lines: true,
        }
    }
}

impl GroupSettings {
    /// A member process's settings, read from its environment; a malformed value is an error
    /// naming the variable.
    pub fn from_env() -> Result<Self, String> {
        let trials = match std::env::var(TRIALS_ENV).ok().filter(|v| !v.is_empty()) {
            None => None,
            Some(s) => Some(parse_trials(&s)?),
        };
        Ok(Self {
            trials,
            trial_lines: true,
        })
    }

    /// The environment a supervisor gives each member for these settings.
    pub fn to_env(&self) -> Vec<(String, String)> {
        self.trials
            .map(|t| (TRIALS_ENV.to_string(), t.to_string()))
            .into_iter()
            .collect()
    }
}

fn parse_trials(s: &str) -> Result<u64, String> {
    s.parse::<u64>()
        .ok()
        .filter(|t| *t > 0)
        .ok_or_else(|| format!("{TRIALS_ENV}: `{s}` is not a positive whole number"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trials_must_be_positive_whole_numbers() {
        assert_eq!(parse_trials("40"), Ok(40));
        for bad in ["0", "-3", "4.5", "forty"] {
            let e = parse_trials(bad).unwrap_err();
            assert!(e.contains("CB_TRIALS") && e.contains(bad), "{e}");
        }
    }

    #[test]
    fn the_environment_carries_only_what_is_set() {
        assert!(GroupSettings::default().to_env().is_empty());
        let s = GroupSettings {
            trials: Some(7),
            trial_lines: true,
        };
        assert_eq!(s.to_env(), vec![("CB_TRIALS".into(), "7".into())]);
    }
}
