//! The experiment's progress: bars on a terminal, a line every [`PROGRESS_LINE_S`] when not.

use super::*;

/// How often `cb experiment` prints a progress line when stderr is not a terminal, s (chosen
/// here: a batch job's log shows life without filling up).
pub const PROGRESS_LINE_S: u64 = 10;

/// A progress line every [`PROGRESS_LINE_S`] on stderr when it is not a terminal (where the
/// bars are not drawn): runs explored and trials learned so far, the rate, the time left.
pub(super) struct ProgressLines {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ProgressLines {
    pub(super) fn start(
        bars: std::sync::Arc<Mutex<Vec<ProgressBar>>>,
        learners: usize,
        runs: usize,
        trials: usize,
    ) -> Self {
        use std::io::IsTerminal;
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let thread = (!std::io::stderr().is_terminal()).then(|| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let t0 = std::time::Instant::now();
                let mut next = PROGRESS_LINE_S;
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(200));
                    let el = t0.elapsed().as_secs();
                    if el < next {
                        continue;
                    }
                    next = el + PROGRESS_LINE_S;
                    let Ok(v) = bars.lock() else { return };
                    let explore = |b: &&ProgressBar| b.prefix().starts_with("explore");
                    let mut per_run = 0;
                    let (mut xs, mut xd, mut ts, mut td) = (0u64, 0usize, 0u64, 0usize);
                    for b in v.iter() {
                        let (pos, len) = (b.position(), b.length().unwrap_or(0));
                        let finished = len > 1 && pos >= len;
                        if explore(&b) {
                            per_run = per_run.max(len);
                            xs += pos;
                            xd += usize::from(finished);
                        } else {
                            ts += pos;
                            td += usize::from(finished);
                        }
                    }
                    // Time left by the share of the work done: a learning trial costs about
                    // ten exploration samples' sections (chosen here).
                    let done = xs as f64 + 10.0 * ts as f64;
                    let total = (runs as u64 * per_run) as f64 + 10.0 * (learners * trials) as f64;
                    let left = if done > 0.0 {
                        format!(", ~{:.0} s left", el as f64 * (total - done).max(0.0) / done)
                    } else {
                        String::new()
                    };
                    eprintln!(
                        "[experiment] {el} s: explored {xd}/{runs} runs ({xs} samples), learned {td}/{learners} runs ({ts} trials){left}"
                    );
                }
            })
        });
        Self { stop, thread }
    }

    pub(super) fn stop(mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
