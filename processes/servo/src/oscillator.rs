//! Phase detection from the centre of pressure (eq. 12) and the four coupled phase
//! oscillators (eq. 13).

use std::f64::consts::TAU;

/// Wraps an angle to [0, 2π).
#[inline]
pub fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w.is_finite() {
        w
    } else {
        0.0
    }
}

/// Wraps an angle difference to (−π, π].
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    let w = wrap(a + std::f64::consts::PI) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + TAU
    } else {
        w
    }
}

/// A first-order low-pass filtered derivative (backward difference through a one-pole filter).
#[derive(Debug, Clone, Copy)]
pub struct RateFilter {
    alpha: f64,
    dt: f64,
    prev: Option<f64>,
    rate: f64,
}

impl RateFilter {
    /// A filter with cut-off `cutoff_hz` for samples every `dt` s.
    pub fn new(cutoff_hz: f64, dt: f64) -> Self {
        let rc = 1.0 / (std::f64::consts::TAU * cutoff_hz);
        Self {
            alpha: dt / (rc + dt),
            dt,
            prev: None,
            rate: 0.0,
        }
    }

    /// Feeds a sample, returns the filtered rate (units of the sample per s).
    #[inline]
    pub fn update(&mut self, x: f64) -> f64 {
        if let Some(p) = self.prev {
            let raw = (x - p) / self.dt;
            self.rate += self.alpha * (raw - self.rate);
        }
        self.prev = Some(x);
        self.rate
    }

    /// The current rate.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.prev = None;
        self.rate = 0.0;
    }
}

/// The simplified COP detection of the paper's ref. \[8\]: the normalised lateral load balance
/// y = (F_left − F_right)/(F_left + F_right), in [−1, 1] (positive: weight on the left foot).
#[inline]
pub fn simplified_cop(f_right: f64, f_left: f64) -> f64 {
    let total = f_right + f_left;
    if total > 1.0 && total.is_finite() {
        ((f_left - f_right) / total).clamp(-1.0, 1.0)
    } else {
        0.0
    }
}

/// Robot phase, eq. 12, on the full circle: φ = atan2(−ẏ/ω_c, y), in [0, 2π).
///
/// The paper writes φ = −arctan(ẏ/y); `atan2` gives the same angle on all four quadrants, and
/// scaling ẏ by 1/ω_c makes a sinusoidal y = cos(ω_c t) advance at a uniform rate (φ = ω_c t).
#[inline]
pub fn robot_phase(y: f64, y_rate: f64, omega_c: f64) -> f64 {
    wrap((-y_rate / omega_c).atan2(y))
}

/// Four phase oscillators coupled to the robot phase, eq. 13:
/// φ̇_c^i = ω_c + K_c·sin(φ − φ_c^i + α^i). At lock, φ_c^i = φ + α^i.
#[derive(Debug, Clone, Copy)]
pub struct Oscillators {
    /// Phases φ_c^1..4, rad in [0, 2π).
    pub phase: [f64; 4],
    omega_c: f64,
    k_c: f64,
    alpha: [f64; 4],
}

impl Oscillators {
    /// Oscillators starting at φ_c^i = α^i (the robot at phase 0).
    pub fn new(omega_c: f64, k_c: f64, alpha: [f64; 4]) -> Self {
        Self {
            phase: alpha.map(wrap),
            omega_c,
            k_c,
            alpha,
        }
    }

    /// Advances by `dt` s given the robot phase (explicit Euler; at dt = 1 ms and K_c = 10 the
    /// step is 1% of the coupling time constant).
    #[inline]
    pub fn step(&mut self, robot_phase: f64, dt: f64) {
        for i in 0..4 {
            let d = self.omega_c + self.k_c * (robot_phase - self.phase[i] + self.alpha[i]).sin();
            self.phase[i] = wrap(self.phase[i] + d * dt);
        }
    }

    /// Restarts at φ_c^i = α^i.
    pub fn reset(&mut self) {
        self.phase = self.alpha.map(wrap);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_phase_of_a_cosine_advances_uniformly() {
        let w = 3.5;
        for k in 0..100 {
            let t = k as f64 * 0.05;
            let y = (w * t).cos();
            let yd = -w * (w * t).sin();
            let phi = robot_phase(y, yd, w);
            assert!(wrap_pi(phi - wrap(w * t)).abs() < 1e-9, "t={t}");
        }
    }

    #[test]
    fn oscillators_lock_to_the_robot_phase_plus_alpha() {
        // A synthetic sinusoidal COP at a frequency off ω_c; the phase is detected from it.
        let (w_c, k_c, dt) = (3.5, 10.0, 1e-3);
        let w_robot = 3.2;
        let alpha = [-PI / 2.0, 0.0, PI / 2.0, PI];
        let mut osc = Oscillators::new(w_c, k_c, alpha);
        osc.phase = [1.0, 2.0, 3.0, 4.0]; // start far from lock
        let mut f = RateFilter::new(50.0, dt);
        let mut phi = 0.0;
        for k in 0..20_000 {
            let t = k as f64 * dt;
            let y = (w_robot * t).cos();
            let yd = f.update(y);
            phi = robot_phase(y, yd, w_robot);
            osc.step(phi, dt);
        }
        // With detuning Δω = ω_c − ω_robot the lock sits at sin(e) = Δω/K_c off α^i.
        let offset = ((w_c - w_robot) / k_c).asin();
        for i in 0..4 {
            let e = wrap_pi(osc.phase[i] - phi - alpha[i]);
            assert!(
                (e - offset).abs() < 0.05,
                "oscillator {i}: phase error {e}, expected {offset}"
            );
        }
    }

    #[test]
    fn simplified_cop_is_the_normalised_load_balance() {
        assert_eq!(simplified_cop(500.0, 500.0), 0.0);
        assert_eq!(simplified_cop(0.0, 900.0), 1.0);
        assert_eq!(simplified_cop(900.0, 0.0), -1.0);
        assert!((simplified_cop(300.0, 600.0) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(simplified_cop(0.0, 0.0), 0.0);
        assert_eq!(simplified_cop(f64::NAN, 1.0), 0.0);
    }
}
