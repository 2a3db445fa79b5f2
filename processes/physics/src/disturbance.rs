//! Random horizontal pushes on the torso: the disturbance of `cb experiment walking|stepping
//! --disturbance pushes` and of `cb-sim --push-impulse`.
//!
//! After each reset the torso is pushed at random times, each push a constant horizontal force
//! for [`Pushes::duration_s`] in a random direction ([`PushHeading`]). The times, directions and magnitudes are
//! drawn from the reset's seed as the robot goes ([`PushSchedule`]), so a reset with the same
//! seed is pushed the same way in every runner and for every policy, and the 1 kHz step draws
//! one push at a time without allocating.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How the torso is pushed after a reset. The defaults ([`Pushes::walking`]) are chosen here
/// (docs/EXPERIMENTS.md, "Disturbed walking").
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pushes {
    /// No push before this time after a reset, s.
    pub first_s: f64,
    /// Time from one push's start to the next one's, drawn uniformly in [lo, hi], s. The first
    /// push comes this long after `first_s`.
    pub interval_s: [f64; 2],
    /// Impulse of a push, drawn uniformly in [lo, hi], N·s (the force is impulse / duration).
    pub impulse_ns: [f64; 2],
    /// How long a push acts, s.
    pub duration_s: f64,
    /// Which way a push goes.
    #[serde(default, skip_serializing_if = "PushHeading::is_any")]
    pub heading: PushHeading,
}

/// Which way a push goes, drawn from the push's one uniform draw of an angle θ in [0, 2π).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PushHeading {
    /// θ itself: any horizontal direction.
    #[default]
    Any,
    /// Along the world's +y (θ < π) or −y, within ±`spread_deg` of it (θ's place in its
    /// half-turn spread evenly over that arc): the robot's left or right while it faces +x,
    /// as a stepping robot does.
    Lateral {
        /// Half-width of the arc about ±y, degrees.
        spread_deg: f64,
    },
}

impl PushHeading {
    /// Whether pushes go any way ([`PushHeading::Any`]).
    pub fn is_any(&self) -> bool {
        *self == PushHeading::Any
    }

    /// The heading of a push whose uniform draw is `theta` in [0, 2π), rad (0: +x, π/2: +y).
    pub fn of(self, theta: f64) -> f64 {
        use std::f64::consts::{FRAC_PI_2, PI};
        match self {
            PushHeading::Any => theta,
            PushHeading::Lateral { spread_deg } => {
                let (side, within) = if theta < PI {
                    (FRAC_PI_2, theta / PI)
                } else {
                    (-FRAC_PI_2, (theta - PI) / PI)
                };
                side + (2.0 * within - 1.0) * spread_deg.to_radians()
            }
        }
    }
}

/// Why a push setting is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PushesError {
    /// A value is non-finite, negative, or a range runs backwards.
    #[error("pushes: {0}")]
    Invalid(&'static str),
}

impl Pushes {
    /// The disturbed-walking pushes: from 10 s after a reset (past the 4 s of stepping in
    /// place and the 6 s ramp of A_walk), one every 2–4 s (two to three step cycles of the
    /// walking gait, so at any phase), of 3–8 N·s over 0.1 s (30–80 N; on the robot's 95 kg,
    /// 0.03–0.08 m/s of COM velocity). Chosen here from the pushed constant sweep (`cb
    /// experiment walking --sweep-constant --disturbance pushes`, 10 starts, 30 s each): at
    /// 16°, the best constant amplitude of the undisturbed sweep, 5 walks of 10 fall, at 13° and
    /// below at most 1; 10–30 N·s felled 8 of 10 walks even at 0°.
    pub fn walking() -> Self {
        Self {
            first_s: 10.0,
            interval_s: [2.0, 4.0],
            impulse_ns: [3.0, 8.0],
            duration_s: 0.1,
            heading: PushHeading::Any,
        }
    }

    /// The pushed-stepping pushes: from 3 s after a reset (past the servo's 2 s ramp-in and
    /// the first section), one every 2–4 s (1.3–2.5 step cycles of ~1.6 s, so at any phase),
    /// along the world's ±y within ±30° (the side of a robot facing +x, as a stepping one
    /// does: the roll that the stepping feature reads), over 0.1 s, of [`STEPPING_IMPULSE_NS`].
    pub fn stepping() -> Self {
        Self {
            first_s: 3.0,
            interval_s: [2.0, 4.0],
            impulse_ns: STEPPING_IMPULSE_NS,
            duration_s: 0.1,
            heading: PushHeading::Lateral { spread_deg: 30.0 },
        }
    }

    /// These pushes with impulses drawn from [lo, hi], N·s.
    pub fn with_impulse(mut self, lo: f64, hi: f64) -> Self {
        self.impulse_ns = [lo, hi];
        self
    }

    /// These pushes with intervals drawn from [lo, hi], s.
    pub fn with_interval(mut self, lo: f64, hi: f64) -> Self {
        self.interval_s = [lo, hi];
        self
    }

    /// Refuses a setting no schedule can follow: non-finite or negative values, a range that
    /// runs backwards, a push that lasts no time or outlasts its interval.
    pub fn validate(&self) -> Result<(), PushesError> {
        let all = [
            self.first_s,
            self.interval_s[0],
            self.interval_s[1],
            self.impulse_ns[0],
            self.impulse_ns[1],
            self.duration_s,
        ];
        if all.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(PushesError::Invalid("every value must be finite and ≥ 0"));
        }
        if self.interval_s[0] > self.interval_s[1] || self.impulse_ns[0] > self.impulse_ns[1] {
            return Err(PushesError::Invalid(
                "a range's low end is above its high end",
            ));
        }
        if self.duration_s <= 0.0 || self.duration_s >= self.interval_s[0].max(1e-3) {
            return Err(PushesError::Invalid(
                "a push must last more than 0 s and less than the shortest interval",
            ));
        }
        Ok(())
    }
}

/// Impulse of a pushed-stepping push, drawn uniformly in [lo, hi], N·s (0.21–0.32 m/s of COM
/// velocity on the robot's 95 kg). Chosen here from the pushed constant sweep of A_step (`cb
/// experiment stepping --sweep-constant --disturbance pushes --push-impulse LO,HI`, 10
/// starts each, docs/EXPERIMENTS.md): where the constants start to fall. At 5–10 and
/// 10–20 N·s every A_step ≤ −1° stands through all 10; at 20–30 N·s −2.5° and −1.5° fall
/// once each; at 30–45 N·s every constant falls in 6 or more.
pub const STEPPING_IMPULSE_NS: [f64; 2] = [20.0, 30.0];

/// One reset's pushes, drawn as the robot goes: which force acts at each tick.
#[derive(Debug, Clone)]
pub struct PushSchedule {
    cfg: Pushes,
    dt: f64,
    rng: ChaCha8Rng,
    /// The current (or next) push: its first tick, its end tick (exclusive), its force, N.
    start: u64,
    end: u64,
    force: [f64; 3],
    /// Pushes started so far.
    count: u64,
}

/// The ChaCha stream of the pushes (the reset's joint perturbation draws from stream 0 of the
/// same seed).
const PUSH_STREAM: u64 = 1;

impl PushSchedule {
    /// The schedule of a reset seeded `seed`, for a step of `dt` s.
    pub fn new(cfg: Pushes, seed: u64, dt: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(PUSH_STREAM);
        let mut s = Self {
            cfg,
            dt,
            rng,
            start: 0,
            end: 0,
            force: [0.0; 3],
            count: 0,
        };
        s.draw(cfg.first_s);
        s
    }

    /// Draws the push after time `after_s` (s from the reset).
    fn draw(&mut self, after_s: f64) {
        let [ilo, ihi] = self.cfg.interval_s;
        let [jlo, jhi] = self.cfg.impulse_ns;
        let gap = if ihi > ilo {
            self.rng.gen_range(ilo..ihi)
        } else {
            ilo
        };
        let impulse = if jhi > jlo {
            self.rng.gen_range(jlo..jhi)
        } else {
            jlo
        };
        let heading = self
            .cfg
            .heading
            .of(self.rng.gen_range(0.0..std::f64::consts::TAU));
        let f = impulse / self.cfg.duration_s;
        let t0 = after_s + gap;
        self.start = (t0 / self.dt).round() as u64;
        self.end = self.start + ((self.cfg.duration_s / self.dt).round() as u64).max(1);
        self.force = [f * heading.cos(), f * heading.sin(), 0.0];
    }

    /// The force on the torso during tick `tick` (ticks since the reset, called with every
    /// tick in order), N in the world frame; `None` between pushes.
    pub fn force(&mut self, tick: u64) -> Option<[f64; 3]> {
        if tick >= self.end {
            let start_s = self.start as f64 * self.dt;
            self.draw(start_s);
        }
        if tick == self.start {
            self.count += 1;
        }
        (tick >= self.start && tick < self.end).then_some(self.force)
    }

    /// Pushes started so far.
    pub fn count(&self) -> u64 {
        self.count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every push of the first 60 s: (start tick, end tick, force).
    fn pushes(cfg: Pushes, seed: u64) -> Vec<(u64, u64, [f64; 3])> {
        let mut s = PushSchedule::new(cfg, seed, 1e-3);
        let mut out: Vec<(u64, u64, [f64; 3])> = Vec::new();
        for t in 0..60_000 {
            if let Some(f) = s.force(t) {
                match out.last_mut() {
                    Some(last) if last.1 == t => last.1 = t + 1,
                    _ => out.push((t, t + 1, f)),
                }
            }
        }
        out
    }

    #[test]
    fn pushes_follow_their_ranges_and_the_same_seed_pushes_the_same_way() {
        let cfg = Pushes::walking();
        let a = pushes(cfg, 7);
        assert_eq!(a, pushes(cfg, 7));
        assert_ne!(a, pushes(cfg, 8));
        // 50 s of pushes at one every 2–4 s.
        assert!((12..=26).contains(&a.len()), "{} pushes", a.len());
        assert!(a[0].0 >= 12_000 && a[0].0 <= 14_000, "first at {}", a[0].0);
        for w in a.windows(2) {
            let gap = w[1].0 - w[0].0;
            assert!((2000..=4000).contains(&gap), "gap {gap} ticks");
        }
        let mut headings = Vec::new();
        for (s, e, f) in &a {
            assert_eq!(e - s, 100, "a push lasts 0.1 s");
            assert_eq!(f[2], 0.0, "horizontal");
            let impulse = f[0].hypot(f[1]) * 0.1;
            assert!((3.0..=8.0).contains(&impulse), "impulse {impulse}");
            headings.push(f[1].atan2(f[0]));
        }
        // Directions all round: some push forward, some back.
        assert!(headings.iter().any(|h| h.cos() > 0.3) && headings.iter().any(|h| h.cos() < -0.3));
    }

    #[test]
    fn a_setting_no_schedule_can_follow_is_refused() {
        assert!(Pushes::walking().validate().is_ok());
        assert!(Pushes::walking()
            .with_impulse(30.0, 10.0)
            .validate()
            .is_err());
        assert!(Pushes::walking()
            .with_impulse(f64::NAN, 10.0)
            .validate()
            .is_err());
        assert!(Pushes::walking()
            .with_interval(0.05, 1.0)
            .validate()
            .is_err());
        assert!(Pushes::walking()
            .with_interval(-1.0, 1.0)
            .validate()
            .is_err());
    }

    #[test]
    fn lateral_pushes_go_to_either_side_within_their_arc_and_share_the_draws_of_any_heading() {
        let spread = 30.0_f64;
        let lateral = Pushes::stepping();
        assert_eq!(lateral.heading, PushHeading::Lateral { spread_deg: spread });
        assert!(lateral.validate().is_ok());
        let any = Pushes {
            heading: PushHeading::Any,
            ..lateral
        };
        let (a, b) = (pushes(lateral, 3), pushes(any, 3));
        // The same times and magnitudes: only the direction is mapped.
        assert_eq!(a.len(), b.len());
        let (mut left, mut right) = (0, 0);
        for (p, q) in a.iter().zip(&b) {
            assert_eq!((p.0, p.1), (q.0, q.1));
            let norm = |f: &[f64; 3]| f[0].hypot(f[1]);
            assert!((norm(&p.2) - norm(&q.2)).abs() < 1e-9);
            // Within ±30° of the lateral axis: |x| ≤ sin 30° of the force.
            assert!(
                p.2[0].abs() <= norm(&p.2) * spread.to_radians().sin() + 1e-9,
                "{p:?}"
            );
            if p.2[1] > 0.0 {
                left += 1;
            } else {
                right += 1;
            }
        }
        assert!(left > 0 && right > 0, "{left} left, {right} right");
        // The mapping's ends and middle.
        let h = PushHeading::Lateral { spread_deg: spread };
        let d = |t: f64| h.of(t).to_degrees();
        assert!(
            (d(0.0) - 60.0).abs() < 1e-9 && (d(std::f64::consts::FRAC_PI_2) - 90.0).abs() < 1e-9
        );
        assert!((d(1.5 * std::f64::consts::PI) + 90.0).abs() < 1e-9);
        assert_eq!(PushHeading::Any.of(1.25), 1.25);
    }
}
