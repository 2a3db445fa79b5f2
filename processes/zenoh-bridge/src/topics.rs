//! Which topics a bridge may carry, and how a user names them.
//!
//! `--export section` sends the group's `cb/<group>/section` to Zenoh key `<link>/section`;
//! `--import policy` lands key `<link>/policy` on the group's `cb/<group>/policy`, and
//! `--import policy:policy_remote` on `cb/<group>/policy_remote` instead, beside a local
//! `policy` (a shadow learner whose answers are measured, not used).
//!
//! The hard loop stays on one host: the 1 kHz topics and the e-stop are refused unless
//! `--allow-hard` is given, and the group-internal health topics always are.

use cb_shm_types::*;

/// Topics of the hard loop: 1 kHz state and commands, and the e-stop (refused by default).
pub const HARD_TOPICS: [&str; 4] = [
    SensorState::TOPIC,
    JointCommand::TOPIC,
    OscillatorState::TOPIC,
    EStop::TOPIC,
];

/// Topics each group keeps to itself: its supervisor watches its own members.
pub const GROUP_TOPICS: [&str; 2] = [Heartbeat::TOPIC, LoopStats::TOPIC];

/// One carried topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Route {
    /// The topic on the wire (`<link>/<wire>`): the payload's own topic name.
    pub wire: &'static str,
    /// The local topic (`cb/<group>/<local>`); the wire name unless renamed.
    pub local: String,
    /// The payload's versioned type name.
    pub type_name: &'static str,
}

/// A topic list that cannot be carried.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopicError {
    /// Not a topic of any payload.
    #[error("unknown topic `{0}` (topics: {known})", known = known_topics().join(", "))]
    Unknown(String),
    /// A hard-loop topic without `--allow-hard`.
    #[error("`{0}` is a hard-loop topic (1 kHz state, commands, e-stop): the hard loop stays on one host, so the sim or robot bridge and the servo belong in one group; forward soft topics (section, policy, learner_stats, sim_control, recorder), or pass --allow-hard for a test bench")]
    Hard(String),
    /// A group-internal topic.
    #[error("`{0}` belongs to its own group: each supervisor watches its own members' health")]
    Internal(String),
    /// A rename of an export, or a malformed local name.
    #[error("`{spec}`: {reason}")]
    Spec {
        /// The entry as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// The same topic twice, or both sent and received.
    #[error("`{0}` is listed twice (a bridge sends or receives a topic, not both)")]
    Twice(String),
}

/// The topic name of every payload.
pub fn known_topics() -> Vec<&'static str> {
    let mut v = Vec::new();
    macro_rules! each {
        ($($t:ty),*) => { $(v.push(<$t as Payload>::TOPIC);)* };
    }
    cb_shm_types::for_each_payload!(each);
    v
}

/// The payload carried on `topic`: its topic name (static) and versioned type name.
fn payload_of(topic: &str) -> Option<(&'static str, &'static str)> {
    macro_rules! each {
        ($($t:ty),*) => {
            $(if topic == <$t as Payload>::TOPIC {
                return Some((<$t as Payload>::TOPIC, <$t as Payload>::TYPE_NAME));
            })*
        };
    }
    cb_shm_types::for_each_payload!(each);
    None
}

fn route(spec: &str, rename: bool, allow_hard: bool) -> Result<Route, TopicError> {
    let (wire, local) = match spec.split_once(':') {
        Some((w, l)) => (w.trim(), Some(l.trim())),
        None => (spec.trim(), None),
    };
    let (wire, type_name) =
        payload_of(wire).ok_or_else(|| TopicError::Unknown(wire.to_string()))?;
    if GROUP_TOPICS.contains(&wire) {
        return Err(TopicError::Internal(wire.into()));
    }
    if HARD_TOPICS.contains(&wire) && !allow_hard {
        return Err(TopicError::Hard(wire.into()));
    }
    let local = match local {
        None => wire.to_string(),
        Some(_) if !rename => {
            return Err(TopicError::Spec {
                spec: spec.into(),
                reason: "an exported topic goes out under its own name; rename it where it lands (--import A:B)".into(),
            })
        }
        Some(l) => {
            let ok = !l.is_empty()
                && l.len() <= 64
                && l.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !ok {
                return Err(TopicError::Spec {
                    spec: spec.into(),
                    reason: "a local topic name is 1-64 characters of [A-Za-z0-9_-]".into(),
                });
            }
            l.to_string()
        }
    };
    Ok(Route {
        wire,
        local,
        type_name,
    })
}

/// The routes of `--export` and `--import` (comma-separated lists, each may be repeated).
/// Exports are sent in list order within a round: list a member's outputs in the order it
/// publishes them (the learner: `sim_control,policy,learner_stats`), and they arrive in it.
pub fn routes(
    exports: &[String],
    imports: &[String],
    allow_hard: bool,
) -> Result<(Vec<Route>, Vec<Route>), TopicError> {
    let split = |v: &[String]| -> Vec<String> {
        v.iter()
            .flat_map(|s| s.split(','))
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect()
    };
    let out: Vec<Route> = split(exports)
        .iter()
        .map(|s| route(s, false, allow_hard))
        .collect::<Result<_, _>>()?;
    let inn: Vec<Route> = split(imports)
        .iter()
        .map(|s| route(s, true, allow_hard))
        .collect::<Result<_, _>>()?;
    let mut seen = std::collections::HashSet::new();
    for r in out.iter().chain(&inn) {
        if !seen.insert(r.wire) {
            return Err(TopicError::Twice(r.wire.into()));
        }
    }
    Ok((out, inn))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn soft_topics_route_and_an_import_may_land_under_another_name() {
        let (out, inn) = routes(
            &s(&["section"]),
            &s(&["sim_control,policy:policy_remote", "learner_stats"]),
            false,
        )
        .unwrap();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].local, "section");
        assert_eq!(out[0].type_name, SectionSample::TYPE_NAME);
        let names: Vec<_> = inn.iter().map(|r| (r.wire, r.local.as_str())).collect();
        assert_eq!(
            names,
            [
                ("sim_control", "sim_control"),
                ("policy", "policy_remote"),
                ("learner_stats", "learner_stats")
            ]
        );
    }

    #[test]
    fn hard_internal_unknown_twice_and_malformed_lists_are_refused_with_the_reason() {
        let e = routes(&s(&["sensor"]), &[], false).unwrap_err();
        assert_eq!(e, TopicError::Hard("sensor".into()));
        assert!(e.to_string().contains("hard loop stays on one host"), "{e}");
        assert!(routes(&[], &s(&["command"]), false).is_err());
        assert!(routes(&s(&["sensor"]), &[], true).is_ok());
        assert_eq!(
            routes(&s(&["health"]), &[], true).unwrap_err(),
            TopicError::Internal("health".into())
        );
        let e = routes(&s(&["polcy"]), &[], false).unwrap_err();
        assert!(e.to_string().contains("unknown topic `polcy`"), "{e}");
        assert!(e.to_string().contains("section"), "{e}");
        assert_eq!(
            routes(&s(&["section"]), &s(&["section:x"]), false).unwrap_err(),
            TopicError::Twice("section".into())
        );
        assert!(matches!(
            routes(&s(&["section:x"]), &[], false).unwrap_err(),
            TopicError::Spec { .. }
        ));
        assert!(matches!(
            routes(&[], &s(&["policy:a/b"]), false).unwrap_err(),
            TopicError::Spec { .. }
        ));
    }
}
