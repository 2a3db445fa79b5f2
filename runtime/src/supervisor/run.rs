//! The run: the group started in dependency order, each member awaited to its first
//! heartbeat, then the supervisor's rounds (heartbeats, the monitor, the watchdog, exits and
//! restarts) until the run ends, and the stop and clean-up whatever ended it.

use super::monitor::{Monitor, MonitorRequest};
use super::options::PROGRESS_EVERY_NS;
use super::shm::{remove_domain_if_unused, remove_stale_resources};
use super::state::{load_state, running_supervisor, state_dir, state_file};
use super::{Supervisor, SupervisorError, POLL_NS};
use crate::clock::{monotonic_ns, sleep_ns};
use crate::ipc::GroupContext;
use crate::launch::Mode;
use crate::node::{IoxBus, StepContext};
use crate::signals;
use crate::state_dir as private_dir;

/// How often the supervisor seals the group's domain while it runs, ns (1 s; chosen here: a
/// readdir of /dev/shm each time).
const SEAL_EVERY_NS: u64 = 1_000_000_000;
use cb_shm_types::{Heartbeat, LoopStats};
use serde_json::Value;

/// The application's run monitor and its bus on the group's topics.
pub(super) struct Watching {
    pub monitor: Box<dyn Monitor>,
    pub bus: IoxBus,
}

impl Supervisor {
    /// Runs the group to its end: the clock master's clean exit, the duration (realtime, or no
    /// clock master), SIGINT/SIGTERM, or a member failing beyond its restart policy. Always
    /// stops every member and cleans up before it returns the summary.
    pub fn run(mut self) -> Result<Value, SupervisorError> {
        signals::install();
        let dir = state_dir();
        private_dir::ensure_private(&dir)?;
        if let Some(pid) = load_state(&self.group)
            .ok()
            .as_ref()
            .and_then(running_supervisor)
        {
            // A pid now held by another process is a stale file, not a running group.
            return Err(SupervisorError::AlreadyRunning {
                group: self.group.clone(),
                pid,
            });
        }
        if let Some(out) = &self.opts.out {
            // A folder another user made first (links planted in it) is refused.
            private_dir::ensure_run_folder(out)?;
        }
        if crate::run_key::wanted(self.launch.members.iter().flat_map(|m| m.args.iter())) {
            let p = crate::run_key::create(&dir, &self.group).map_err(|source| {
                SupervisorError::Io {
                    path: dir.join(format!("{}.run-key", self.group)),
                    source,
                }
            })?;
            self.run_key = Some(p);
        }
        // Made last before the run, so an error above leaves nothing of it behind.
        self.domain = match crate::domain::Domain::create(&self.group) {
            Ok(d) => Some(d),
            Err(e) => {
                if let Some(p) = self.run_key.take() {
                    let _ = std::fs::remove_file(p);
                }
                return Err(e.into());
            }
        };
        self.start_ns = monotonic_ns();
        let mut watching = None;
        let result = self.run_inner(&mut watching);
        // Whatever happened, stop everyone, then clean.
        self.stop_all();
        let _ = std::fs::remove_file(state_file(&self.group));
        for i in 0..self.members.len() {
            let _ = std::fs::remove_file(self.error_file(i));
        }
        if let Some(p) = self.run_key.take() {
            let _ = std::fs::remove_file(p);
        }
        let error = result
            .as_ref()
            .err()
            .map(|e| e.to_string())
            .or_else(|| self.failure.clone());
        let alarms = self.collect_alarms();
        // The monitor's figures, for a run that did not fail to start, taken from a summary so
        // far; then its ports go, so the clean-up below leaves nothing of the group.
        let fields = match (&result, watching.take()) {
            (Ok(()), Some(mut w)) => {
                let so_far = self.summary(error.clone(), alarms.clone());
                Some(w.monitor.summary(&w.bus, &so_far))
            }
            _ => None,
        };
        self.remove_stale();
        if let Some(d) = &self.domain {
            remove_domain_if_unused(d);
        }
        let mut summary = self.summary(error, alarms);
        summary.extend(fields.unwrap_or_default());
        let summary = Value::Object(summary);
        if let Some(out) = &self.opts.out {
            let p = out.join("summary.json");
            // Through a fresh temporary renamed into place: a link in the folder is replaced,
            // never written through.
            private_dir::write_file(
                out,
                "summary.json",
                &serde_json::to_vec_pretty(&summary).unwrap_or_default(),
            )
            .map_err(|source| SupervisorError::Io {
                path: p.clone(),
                source,
            })?;
        }
        result.map(|_| summary)
    }

    fn run_inner(&mut self, watching: &mut Option<Watching>) -> Result<(), SupervisorError> {
        let Some(domain) = self.domain.clone() else {
            return Err(SupervisorError::Startup {
                member: "supervisor".into(),
                reason: "no iceoryx2 domain".into(),
            });
        };
        let ctx = GroupContext::new(&self.group, "supervisor", &domain)?;
        let mut health = ctx.subscriber::<Heartbeat>(256)?;
        let mut stats = ctx.subscriber::<LoopStats>(256)?;
        // iceoryx2 made the management segment 0666: close that before any member starts.
        domain.seal()?;
        *watching = self.watching(&ctx)?;
        let order = self
            .launch
            .start_order()
            .ok_or_else(|| SupervisorError::Startup {
                member: "-".into(),
                reason: "dependency cycle".into(),
            })?;
        let timeout_ns = (self.launch.startup_timeout_s * 1e9) as u64;
        for &i in &order {
            self.spawn(i)?;
            self.write_state();
            if !self.launch.members[i].heartbeat {
                continue;
            }
            let t0 = monotonic_ns();
            loop {
                self.drain_health(&mut health, &mut stats);
                self.watch_run(watching);
                if self.members[i].health.first_beat {
                    self.seal_domain();
                    break;
                }
                if let Some(child) = self.members[i].child.as_mut() {
                    if let Ok(Some(st)) = child.try_wait() {
                        if self.launch.members[i].optional {
                            // An optional member (a logger) that cannot start is reported;
                            // the group starts without it.
                            let name = self.name(i);
                            self.members[i].child = None;
                            self.members[i].exit = Some(st);
                            let detail = self.exit_detail(i, &st);
                            self.event(&name, "died", detail);
                            self.event(
                                "group",
                                "continuing",
                                format!(
                                    "optional member `{name}` failed to start; the group goes on"
                                ),
                            );
                            break;
                        }
                        return Err(SupervisorError::Startup {
                            member: self.name(i),
                            reason: format!(
                                "exited before its first heartbeat: {}",
                                self.exit_detail(i, &st)
                            ),
                        });
                    }
                }
                if signals::terminate_requested() {
                    return Ok(());
                }
                if monotonic_ns() - t0 > timeout_ns {
                    return Err(SupervisorError::Startup {
                        member: self.name(i),
                        reason: format!("no heartbeat within {} s", self.launch.startup_timeout_s),
                    });
                }
                sleep_ns(1_000_000);
            }
        }
        self.event(
            "group",
            "up",
            format!("{} members, mode {}", self.members.len(), self.mode),
        );
        let has_master = self.launch.members.iter().any(|m| m.clock_master);
        let wall_limit_ns = self.duration_s.and_then(|d| {
            (self.mode == Mode::Realtime || !has_master).then_some((d * 1e9) as u64 + 2_000_000_000)
        });
        let run_t0 = monotonic_ns();
        let mut next_progress = run_t0 + PROGRESS_EVERY_NS;
        let mut next_seal = run_t0;
        loop {
            // The round's time is taken before the beats are drained, so a pause of the
            // supervisor itself (SIGSTOP, a preempted core) between draining and judging
            // cannot make a member that beat meanwhile look silent.
            let round_ns = monotonic_ns();
            self.drain_health(&mut health, &mut stats);
            self.watch_run(watching);
            if let (Some(hook), Some(w)) = (&self.opts.progress, watching.as_ref()) {
                let now = monotonic_ns();
                if now >= next_progress {
                    next_progress = now + PROGRESS_EVERY_NS;
                    (hook.0)(w.monitor.as_ref(), (now - run_t0) as f64 * 1e-9);
                }
            }
            if signals::terminate_requested() {
                self.event(
                    "group",
                    "stopping",
                    format!("signal {}", signals::last_signal()),
                );
                break;
            }
            if let Some(lim) = wall_limit_ns {
                if monotonic_ns() - run_t0 > lim {
                    self.event("group", "stopping", "duration reached".into());
                    break;
                }
            }
            if round_ns >= next_seal {
                next_seal = round_ns + SEAL_EVERY_NS;
                self.seal_domain();
            }
            let mut end = self.watch_stalls(round_ns);
            self.restart_due()?;
            if self.reap() {
                end = true;
            }
            if end {
                break;
            }
            sleep_ns(POLL_NS.min(2_000_000));
        }
        // Final drain: the last statistics the members published.
        sleep_ns(20_000_000);
        self.drain_health(&mut health, &mut stats);
        self.watch_run(watching);
        Ok(())
    }

    /// Removes the iceoryx2 resources of the group's dead nodes (a member that died).
    pub(super) fn remove_stale(&self) {
        if let Some(d) = &self.domain {
            let _ = remove_stale_resources(d);
        }
    }

    /// Seals the group's domain again ([`crate::domain::Domain::seal`]): a segment a member
    /// created since with group or other bits loses them; a file of another user's in the
    /// domain is an event, once, and makes the run `degraded`.
    fn seal_domain(&mut self) {
        let Some(d) = &self.domain else { return };
        if let Err(e) = d.seal() {
            if self.intrusion.is_none() {
                let msg = e.to_string();
                self.intrusion = Some(msg.clone());
                self.event("group", "intruded", msg);
            }
        }
    }

    /// The run monitor the application's factory builds for this launch file, on its ports;
    /// `None` without a factory, or when the factory gives none.
    fn watching(&self, ctx: &GroupContext) -> Result<Option<Watching>, SupervisorError> {
        let name = self.launch.monitor.as_deref();
        let Some(factory) = &self.opts.monitor else {
            return match name {
                None => Ok(None),
                Some(n) => Err(SupervisorError::Monitor(format!(
                    "the launch file names monitor `{n}`, and this program has no monitors"
                ))),
            };
        };
        let request = MonitorRequest {
            name,
            verbose: self.opts.verbose,
        };
        let Some(monitor) = (factory.0)(&request).map_err(SupervisorError::Monitor)? else {
            return Ok(None);
        };
        let bus = IoxBus::open(ctx, &monitor.ports())
            .map_err(|e| SupervisorError::Monitor(format!("the run monitor's ports: {e}")))?;
        Ok(Some(Watching { monitor, bus }))
    }

    /// Steps the run monitor over what arrived, and records the events it raised.
    fn watch_run(&mut self, watching: &mut Option<Watching>) {
        let Some(w) = watching.as_mut() else {
            return;
        };
        let cx = StepContext {
            mode: self.mode,
            idle_ns: 0,
            skipped: 0,
        };
        // A monitor that fails a step loses that step's figures, never the run.
        let _ = w.monitor.step(&cx, &mut w.bus);
        w.monitor.take_events(&mut |e| self.monitor_event(e));
    }
}
