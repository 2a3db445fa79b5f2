//! The smallest pair of members that proves the plumbing: a 1 kHz ticker (clock master) that
//! publishes sensor-state-sized samples, and an echo that answers each with a joint command.
//!
//! The ticker checks that every echo comes back in order and writes a [`TickerReport`] into the
//! run folder (`$CB_OUT/<member>.json`), which the integration tests read.

/// What the ticker saw, written as JSON at its end.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TickerReport {
    /// Ticks published.
    pub sent: u64,
    /// Echoes received.
    pub received: u64,
    /// Echoes whose tick was lower than one already seen.
    pub out_of_order: u64,
    /// Ticks never echoed (gaps in the echoed ticks).
    pub missed: u64,
    /// Lockstep re-sends after an echo timed out (e.g. while the echo restarted).
    pub resends: u64,
    /// Tick of the last echo.
    pub last_echo_tick: u64,
    /// Echoes received in the last 20% of the run (the group still works at its end).
    pub received_late: u64,
    /// Echoes whose tick lies outside this ticker's window (another group's samples).
    pub foreign: u64,
    /// The ticks this ticker publishes, `[first, end)`.
    pub window: (u64, u64),
}

impl TickerReport {
    /// The report as a JSON object.
    pub fn to_json(&self) -> String {
        format!(
            "{{\"sent\":{},\"received\":{},\"out_of_order\":{},\"missed\":{},\"resends\":{},\"last_echo_tick\":{},\"received_late\":{},\"foreign\":{}}}",
            self.sent, self.received, self.out_of_order, self.missed, self.resends, self.last_echo_tick, self.received_late, self.foreign
        )
    }

    /// Accounts for one echo of `tick`, given the highest echoed tick so far (0 = none).
    pub fn on_echo(&mut self, tick: u64, late_from: u64) {
        if self.window.1 > 0 && (tick < self.window.0 || tick >= self.window.1) {
            self.foreign += 1;
            return;
        }
        self.received += 1;
        if self.received > 1 && tick <= self.last_echo_tick {
            self.out_of_order += 1;
            return;
        }
        if self.received > 1 && tick > self.last_echo_tick + 1 {
            self.missed += tick - self.last_echo_tick - 1;
        }
        self.last_echo_tick = tick;
        if tick >= late_from {
            self.received_late += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn echo_accounting_counts_gaps_and_reorders() {
        let mut r = TickerReport::default();
        for t in [1, 2, 3, 5, 4, 6] {
            r.on_echo(t, 5);
        }
        assert_eq!(r.received, 6);
        assert_eq!(r.missed, 1);
        assert_eq!(r.out_of_order, 1);
        assert_eq!(r.last_echo_tick, 6);
        assert_eq!(r.received_late, 2);
    }
}
