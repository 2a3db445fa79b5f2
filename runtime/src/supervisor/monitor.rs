//! The supervisor's extension point: a run monitor that the application supplies.
//!
//! The runtime knows no robot. An application that wants figures of its own in
//! `summary.json` (the locomotion application: robot time, falls, sections, speed) gives the
//! supervisor a [`MonitorFactory`]; the launch file may name the monitor it wants
//! (`monitor = "…"`, [`crate::launch::LaunchFile::monitor`]), and the factory builds it. The
//! monitor is a [`Node`] like any member's behaviour: the supervisor opens its ports on the
//! group's topics and steps it every round, beside the group and never in its data path.
//! Events it raises go into the summary's timeline; its summary fields are merged at the
//! summary's top level. A group without a monitor gets the supervisor's own summary only.

use crate::node::{Bus, Node};
use serde_json::{Map, Value};
use std::sync::Arc;

/// An entry of the summary's timeline raised by a monitor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MonitorEvent {
    /// Whom it is about (a member, or a subject of the application's, e.g. `robot`).
    pub subject: String,
    /// What happened (one word).
    pub what: String,
    /// Details.
    pub detail: String,
}

/// An application's watcher of a run (see the module docs).
pub trait Monitor: Node {
    /// Hands over the events raised since the last call, in order. The supervisor records
    /// each in the summary's timeline; it prints them only with `--verbose`.
    fn take_events(&mut self, each: &mut dyn FnMut(MonitorEvent)) {
        let _ = each;
    }

    /// Its fields of `summary.json`, merged at the top level over the supervisor's own.
    /// `summary` is the supervisor's summary so far (its members with their loop statistics,
    /// the events, the status), for fields that read it; `bus` is the monitor's bus (for its
    /// inputs' loss counts).
    fn summary(&mut self, bus: &dyn Bus, summary: &Map<String, Value>) -> Map<String, Value>;
}

/// What a [`MonitorFactory`] is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MonitorRequest<'a> {
    /// The monitor the launch file names (`monitor = "…"`), if it names one.
    pub name: Option<&'a str>,
    /// The run is verbose (`cb launch --verbose`): the monitor may print its own lines.
    pub verbose: bool,
}

/// What a [`MonitorFactory`] calls: the monitor for a request, `None` for none, or an error
/// that says which names it knows.
pub type MonitorFn =
    dyn Fn(&MonitorRequest) -> Result<Option<Box<dyn Monitor>>, String> + Send + Sync;

/// Builds the application's run monitor ([`crate::supervisor::RunOptions::monitor`]).
#[derive(Clone)]
pub struct MonitorFactory(pub Arc<MonitorFn>);

impl std::fmt::Debug for MonitorFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MonitorFactory")
    }
}
