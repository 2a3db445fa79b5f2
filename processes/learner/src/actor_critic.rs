//! Actor-critic policy gradient with eligibility traces (Kimura & Kobayashi, ICML 1998; the
//! paper's ref. \[12\]), one step per Poincaré section.
//!
//! * Critic: V(x) = NGnet_v(x), TD(λ): δ = r + γV(x') − V(x); e_v ← γλe_v + ∇V(x);
//!   w_v ← w_v + α_v δ e_v.
//! * Actor: Gaussian π(u|x) = N(μ(x), σ²), μ = NGnet_μ(x), σ = σ_min + (σ_max − σ_min)·sig(θ_σ);
//!   e_a ← γλe_a + ∇ log π(u|x); θ ← θ + α_a δ e_a.
//! * Optionally ([`AcConfig::actor_delta_clip`], [`AcConfig::bound_mean`]) the actor's and σ's
//!   steps see δ clipped to ±δ_max, and the actor's weights stay inside the action range.
//!
//! * Optionally ([`ActorCritic::with_second`]) a second action beside u, past the paper: its own
//!   Gaussian head (mean NGnet and σ) on the same basis, learning from the same TD error; the
//!   policy is the product of the two Gaussians.
//!
//! Units: u in the caller's units (the learner uses degrees of amplitude); the second action in
//! its own.

use crate::ngnet::NgNet;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Hyper-parameters (chosen here; the paper gives none).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcConfig {
    /// Discount γ (eq. 9).
    pub gamma: f64,
    /// Trace decay λ of critic and actor.
    pub lambda: f64,
    /// Critic learning rate α_v.
    pub alpha_critic: f64,
    /// Actor (mean) learning rate α_a.
    pub alpha_actor: f64,
    /// Learning rate of θ_σ.
    pub alpha_sigma: f64,
    /// Smallest and largest σ.
    pub sigma_range: [f64; 2],
    /// Initial σ.
    pub sigma_init: f64,
    /// Actions are clipped to this range.
    pub u_range: [f64; 2],
    /// Initial policy mean.
    pub u_init: f64,
    /// NGnet centres per feature dimension.
    pub grid: usize,
    /// NGnet grid span (standardised feature units).
    pub grid_span: f64,
    /// The actor's and σ's updates see the TD error clipped to ±this (scaled reward units);
    /// `None` leaves it unclipped. The critic always learns from the full TD error. Chosen
    /// here (docs/EXPERIMENTS.md, "What decided the settings"): a fall's TD error is ~10⁴ times a section's roll
    /// error, and unclipped it moves the policy mean by ~13° in one step.
    #[serde(default)]
    pub actor_delta_clip: Option<f64>,
    /// Keeps the actor's weights, and with them the policy mean, inside `u_range` (the
    /// NGnet's output is a convex combination of its weights). Chosen here: a
    /// mean far outside the range is one the clipped actions cannot tell apart.
    #[serde(default)]
    pub bound_mean: bool,
}

impl Default for AcConfig {
    fn default() -> Self {
        Self {
            gamma: 0.9,
            lambda: 0.5,
            alpha_critic: 0.2,
            alpha_actor: 0.1,
            // σ's rate and floor (docs/DECISIONS.md): at 0.02 and 0.1 σ shrank to
            // 0.15–0.3 within a few trials in about half the runs of either task, and those
            // runs stopped exploring.
            alpha_sigma: 0.005,
            sigma_range: [0.5, 2.0],
            sigma_init: 1.0,
            u_range: [-3.0, 3.0],
            u_init: 0.0,
            grid: 7,
            grid_span: 2.5,
            actor_delta_clip: None,
            bound_mean: false,
        }
    }
}

/// A second action's Gaussian: its range, initial mean and σ, in its own units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeadConfig {
    /// Actions are clipped to this range, and the head's mean is kept inside it.
    pub u_range: [f64; 2],
    /// Initial mean.
    pub u_init: f64,
    /// Smallest and largest σ.
    pub sigma_range: [f64; 2],
    /// Initial σ.
    pub sigma_init: f64,
}

/// A second action's Gaussian head: its mean network over the critic's basis, its σ and its
/// traces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Head {
    /// Range and σ.
    pub cfg: HeadConfig,
    /// Its mean.
    pub actor: NgNet,
    /// σ parameter (logit).
    pub theta_sigma: f64,
    e_actor: Vec<f64>,
    e_sigma: f64,
    /// The last (u, μ, σ) awaiting its reward.
    pending: Option<(f64, f64, f64)>,
}

impl Head {
    fn new(like: &NgNet, cfg: HeadConfig) -> Self {
        let mut actor = like.clone();
        actor.weights.fill(cfg.u_init);
        Self {
            theta_sigma: sigma_logit(cfg.sigma_init, cfg.sigma_range),
            e_actor: vec![0.0; actor.units()],
            e_sigma: 0.0,
            pending: None,
            actor,
            cfg,
        }
    }

    /// σ now.
    pub fn sigma(&self) -> f64 {
        sigma_of(self.theta_sigma, self.cfg.sigma_range)
    }

    /// μ(x), inside the range.
    pub fn mean(&self, x: &[f64]) -> f64 {
        self.actor
            .eval(x)
            .clamp(self.cfg.u_range[0], self.cfg.u_range[1])
    }

    fn clear(&mut self) {
        self.e_actor.fill(0.0);
        self.e_sigma = 0.0;
        self.pending = None;
    }
}

/// θ_σ for σ = `sigma` in `range` (the inverse of [`sigma_of`], kept off the sigmoid's ends).
fn sigma_logit(sigma: f64, [lo, hi]: [f64; 2]) -> f64 {
    let p = ((sigma - lo) / (hi - lo)).clamp(1e-3, 1.0 - 1e-3);
    (p / (1.0 - p)).ln()
}

/// σ = lo + (hi − lo)·sig(θ_σ).
fn sigma_of(theta: f64, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * sigmoid(theta)
}

/// ∂log π/∂μ and ∂log π/∂θ_σ of the draw `u` of N(μ, σ²), σ = [`sigma_of`]`(theta, range)`.
fn log_grads(u: f64, mu: f64, sigma: f64, theta: f64, [lo, hi]: [f64; 2]) -> (f64, f64) {
    let s = sigmoid(theta);
    let dsigma = (hi - lo) * s * (1.0 - s);
    let dlog_mu = (u - mu) / (sigma * sigma);
    let dlog_sigma = ((u - mu).powi(2) / sigma.powi(3) - 1.0 / sigma) * dsigma;
    (dlog_mu, dlog_sigma)
}

/// The learner's networks and traces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorCritic {
    /// Configuration.
    pub cfg: AcConfig,
    /// Value function.
    pub critic: NgNet,
    /// Policy mean.
    pub actor: NgNet,
    /// σ parameter (logit).
    pub theta_sigma: f64,
    e_critic: Vec<f64>,
    e_actor: Vec<f64>,
    e_sigma: f64,
    /// The last (basis, u, μ, σ) awaiting its reward.
    pending: Option<(Vec<f64>, f64, f64, f64)>,
    /// The second action's head ([`with_second`](Self::with_second)); `None`: u alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub second: Option<Head>,
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl ActorCritic {
    /// Fresh networks over a `dim`-dimensional feature.
    pub fn new(dim: usize, cfg: AcConfig) -> Self {
        let per = if dim <= 1 { cfg.grid } else { cfg.grid.min(4) };
        let critic = NgNet::grid(dim, per, -cfg.grid_span, cfg.grid_span, 0.0);
        let actor = NgNet::grid(dim, per, -cfg.grid_span, cfg.grid_span, cfg.u_init);
        let n = critic.units();
        Self {
            theta_sigma: sigma_logit(cfg.sigma_init, cfg.sigma_range),
            e_critic: vec![0.0; n],
            e_actor: vec![0.0; n],
            e_sigma: 0.0,
            pending: None,
            second: None,
            critic,
            actor,
            cfg,
        }
    }

    /// [`new`](Self::new) with a second action beside u, on the same features and TD error.
    pub fn with_second(dim: usize, cfg: AcConfig, second: HeadConfig) -> Self {
        let mut ac = Self::new(dim, cfg);
        ac.second = Some(Head::new(&ac.actor, second));
        ac
    }

    /// σ now.
    pub fn sigma(&self) -> f64 {
        sigma_of(self.theta_sigma, self.cfg.sigma_range)
    }

    /// V(x).
    pub fn value(&self, x: &[f64]) -> f64 {
        self.critic.eval(x)
    }

    /// μ(x), clipped to the action range.
    pub fn mean(&self, x: &[f64]) -> f64 {
        self.actor
            .eval(x)
            .clamp(self.cfg.u_range[0], self.cfg.u_range[1])
    }

    /// Learns from reward `r` received since the last action (if any), arriving in feature
    /// state `x` (`terminal`: the trial ended there, V(x) counts as 0). Returns the TD error.
    pub fn learn(&mut self, r: f64, x: &[f64], terminal: bool) -> f64 {
        let Some((b, u, mu, sigma)) = self.pending.take() else {
            return 0.0;
        };
        let c = &self.cfg;
        let v_next = if terminal { 0.0 } else { self.critic.eval(x) };
        let v = self.critic.eval_basis(&b);
        let delta = r + c.gamma * v_next - v;
        let gl = c.gamma * c.lambda;
        let (dlog_mu, dlog_sigma) = log_grads(u, mu, sigma, self.theta_sigma, c.sigma_range);
        for i in 0..b.len() {
            self.e_critic[i] = gl * self.e_critic[i] + b[i];
            self.e_actor[i] = gl * self.e_actor[i] + dlog_mu * b[i];
        }
        self.e_sigma = gl * self.e_sigma + dlog_sigma;
        let delta_a = match c.actor_delta_clip {
            Some(m) => delta.clamp(-m, m),
            None => delta,
        };
        let [ulo, uhi] = c.u_range;
        for i in 0..b.len() {
            self.critic.weights[i] += c.alpha_critic * delta * self.e_critic[i];
            // The actor step is scaled by σ² (the natural scale of a Gaussian mean's gradient).
            let w =
                self.actor.weights[i] + c.alpha_actor * sigma * sigma * delta_a * self.e_actor[i];
            self.actor.weights[i] = if c.bound_mean { w.clamp(ulo, uhi) } else { w };
        }
        self.theta_sigma =
            (self.theta_sigma + c.alpha_sigma * delta_a * self.e_sigma).clamp(-8.0, 8.0);
        if let Some(h) = self.second.as_mut() {
            if let Some((u2, mu2, sigma2)) = h.pending.take() {
                let (dm, ds) = log_grads(u2, mu2, sigma2, h.theta_sigma, h.cfg.sigma_range);
                let [lo, hi] = h.cfg.u_range;
                for i in 0..b.len() {
                    h.e_actor[i] = gl * h.e_actor[i] + dm * b[i];
                    let w = h.actor.weights[i]
                        + c.alpha_actor * sigma2 * sigma2 * delta_a * h.e_actor[i];
                    h.actor.weights[i] = w.clamp(lo, hi);
                }
                h.e_sigma = gl * h.e_sigma + ds;
                h.theta_sigma =
                    (h.theta_sigma + c.alpha_sigma * delta_a * h.e_sigma).clamp(-8.0, 8.0);
            }
        }
        if terminal {
            self.end_trial();
        }
        delta
    }

    /// Draws an action in state `x` and remembers it for the next [`learn`](Self::learn).
    ///
    /// The plant gets the sample clipped to the action range; the likelihood gradient uses the
    /// unclipped sample and mean, so a mean at a bound is not pushed further out by the clip.
    pub fn act(&mut self, x: &[f64], rng: &mut impl Rng) -> f64 {
        self.act_both(x, rng).0
    }

    /// [`act`](Self::act) for both actions: u, and the second action's draw (clipped to its
    /// range, drawn after u's from the same `rng`) when there is one.
    pub fn act_both(&mut self, x: &[f64], rng: &mut impl Rng) -> (f64, Option<f64>) {
        let mut b = vec![0.0; self.critic.units()];
        self.critic.basis(x, &mut b);
        let mu = self.actor.eval_basis(&b);
        let sigma = self.sigma();
        let e: f64 = StandardNormal.sample(rng);
        let u_raw = mu + sigma * e;
        let second = self.second.as_mut().map(|h| {
            let mu2 = h.actor.eval_basis(&b);
            let sigma2 = h.sigma();
            let e2: f64 = StandardNormal.sample(rng);
            let u2 = mu2 + sigma2 * e2;
            h.pending = Some((u2, mu2, sigma2));
            u2.clamp(h.cfg.u_range[0], h.cfg.u_range[1])
        });
        self.pending = Some((b, u_raw, mu, sigma));
        (
            u_raw.clamp(self.cfg.u_range[0], self.cfg.u_range[1]),
            second,
        )
    }

    /// The second action's μ(x), inside its range; `None` without one.
    pub fn mean_second(&self, x: &[f64]) -> Option<f64> {
        self.second.as_ref().map(|h| h.mean(x))
    }

    /// Clears the traces and the pending action (a trial ended).
    pub fn end_trial(&mut self) {
        self.e_critic.fill(0.0);
        self.e_actor.fill(0.0);
        self.e_sigma = 0.0;
        self.pending = None;
        if let Some(h) = self.second.as_mut() {
            h.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn it_learns_a_1d_toy_problem_with_a_known_optimum() {
        // State x ~ U(−2, 2); reward −(u − 0.8·x)², one-step episodes; optimum μ*(x) = 0.8x.
        let cfg = AcConfig {
            u_range: [-5.0, 5.0],
            sigma_init: 1.0,
            alpha_actor: 0.2,
            ..Default::default()
        };
        let mut ac = ActorCritic::new(1, cfg);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let err = |ac: &ActorCritic| {
            (0..21)
                .map(|k| {
                    let x = -2.0 + 0.2 * k as f64;
                    (ac.mean(&[x]) - 0.8 * x).powi(2)
                })
                .sum::<f64>()
                / 21.0
        };
        let before = err(&ac);
        for _ in 0..20_000 {
            let x: f64 = rng.gen_range(-2.0..2.0);
            let u = ac.act(&[x], &mut rng);
            let r = -(u - 0.8 * x).powi(2);
            ac.learn(r, &[x], true);
        }
        let after = err(&ac);
        assert!(
            after < 0.05 * before && after < 0.03,
            "mean squared policy error {before} -> {after}"
        );
        assert!(ac.sigma() < 1.0, "σ did not shrink: {}", ac.sigma());
    }

    #[test]
    fn a_second_action_learns_its_own_optimum_beside_the_first() {
        // x ~ U(−2, 2); reward −(u − 0.8x)² − 4(v + 0.3x)², one-step episodes: μ*(x) = 0.8x and
        // ν*(x) = −0.3x, the second action in its own range of ±1.
        let cfg = AcConfig {
            u_range: [-5.0, 5.0],
            sigma_init: 1.0,
            alpha_actor: 0.2,
            ..Default::default()
        };
        let second = HeadConfig {
            u_range: [-1.0, 1.0],
            u_init: 0.0,
            sigma_range: [0.05, 0.5],
            sigma_init: 0.25,
        };
        let mut ac = ActorCritic::with_second(1, cfg, second);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let err = |ac: &ActorCritic| {
            (0..21)
                .map(|k| {
                    let x = -2.0 + 0.2 * k as f64;
                    (ac.mean_second(&[x]).unwrap() + 0.3 * x).powi(2)
                })
                .sum::<f64>()
                / 21.0
        };
        let before = err(&ac);
        for _ in 0..20_000 {
            let x: f64 = rng.gen_range(-2.0..2.0);
            let (u, v) = ac.act_both(&[x], &mut rng);
            let v = v.unwrap();
            assert!((-1.0..=1.0).contains(&v));
            let r = -(u - 0.8 * x).powi(2) - 4.0 * (v + 0.3 * x).powi(2);
            ac.learn(r, &[x], true);
        }
        let after = err(&ac);
        assert!(
            after < 0.1 * before && after < 0.01,
            "mean squared error of the second action's policy {before} -> {after}"
        );
        // Without a second head, the same seed draws the same first actions: the second
        // action's noise is drawn after u's.
        let mut a = ActorCritic::new(1, AcConfig::default());
        let mut b = ActorCritic::with_second(1, AcConfig::default(), ac.second.unwrap().cfg);
        let (mut ra, mut rb) = (
            rand_chacha::ChaCha8Rng::seed_from_u64(9),
            rand_chacha::ChaCha8Rng::seed_from_u64(9),
        );
        assert_eq!(a.act(&[0.3], &mut ra), b.act_both(&[0.3], &mut rb).0);
    }

    #[test]
    fn a_clipped_td_error_and_a_bounded_mean_limit_one_penalty_step() {
        // One action 1σ above the mean, then a penalty of −100 (a scaled fall): unclipped,
        // the weight of the unit at x = 0 falls by α·σ²·δ·b·(u−μ)/σ² = 0.1·100·b = 10·b
        // units (b ≈ 0.4), below the range's bottom of −3.
        let run = |clip: Option<f64>, bound: bool| {
            let cfg = AcConfig {
                actor_delta_clip: clip,
                bound_mean: bound,
                ..Default::default()
            };
            let mut ac = ActorCritic::new(1, cfg);
            // The basis at x = 0 (its nearest unit's share is about 0.4).
            let mut b = vec![0.0; ac.critic.units()];
            ac.critic.basis(&[0.0], &mut b);
            ac.pending = Some((b, 1.0, 0.0, 1.0));
            let delta = ac.learn(-100.0, &[0.0], true);
            let lo = ac
                .actor
                .weights
                .iter()
                .cloned()
                .fold(f64::INFINITY, f64::min);
            (delta, lo)
        };
        let (delta, lo_free) = run(None, false);
        assert!(
            delta < -99.0,
            "the critic's TD error is the full penalty: {delta}"
        );
        assert!(
            lo_free < -3.5,
            "unclipped, a weight falls below the range: {lo_free}"
        );
        let (delta, lo_clip) = run(Some(1.0), false);
        assert!(
            delta < -99.0,
            "clipping leaves the critic's TD error whole: {delta}"
        );
        assert!((-0.5..0.0).contains(&lo_clip), "clipped step: {lo_clip}");
        let (_, lo_bound) = run(None, true);
        assert!((lo_bound + 3.0).abs() < 1e-12, "bounded mean: {lo_bound}");
    }
}
