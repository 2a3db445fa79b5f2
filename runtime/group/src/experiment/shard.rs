//! A run's results and a shard's: what one invocation of `cb experiment` writes into `shard.json`, which `cb experiment merge` joins.

use super::*;

/// What one learning run produced. Serialisable (a shard's `shard.json`), the section samples
/// as the hex of their bytes, so a merge rebuilds it bit for bit.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunResult {
    /// Features used.
    pub features: FeatureKind,
    /// Run index.
    pub run: usize,
    /// Return of each learning trial.
    pub returns: Vec<f64>,
    /// Mean commanded amplitude of each learning trial, degrees.
    pub mean_u: Vec<f64>,
    /// The policy's σ at the end of each learning trial, degrees.
    pub sigma: Vec<f64>,
    /// The exploration data, each transition with its feature x = Bᵀx^f(k) (empty where
    /// no projection was fitted).
    pub explored: Vec<(Transition, Vec<f64>)>,
    /// The fitted B, column-major [`STATE_DIM`] × d, acting on the standardised x^f (each
    /// loading per exploration standard deviation of its state component).
    pub projection: Vec<f64>,
    /// Evaluation sections with the initial (nominal) policy.
    #[serde(with = "sections_hex")]
    pub before: Vec<SectionSample>,
    /// Evaluation sections with the learned (greedy) policy.
    #[serde(with = "sections_hex")]
    pub after: Vec<SectionSample>,
    /// (t, x) over the first 20 s of the learned policy (walking).
    pub walk_trace: Vec<(f64, f64)>,
    /// The learned policy fell within [`SWEEP_WALK_S`] of its start (walking).
    pub walk_fell: bool,
    /// Speed of the learned policy over 10–30 s from its start ([`SWEEP_WINDOW_S`]), m/s
    /// (walking; a fall counts the distance before it).
    #[serde(default)]
    pub walk_speed_10_30: f64,
    /// Whether each learning trial ended in a fall.
    #[serde(default)]
    pub falls: Vec<bool>,
    /// The constant baseline's amplitude, degrees, where this run held one instead of
    /// learning ([`Arm::Constant`]).
    #[serde(default)]
    pub constant_deg: Option<f64>,
    /// The learned walk's pose at its start and at every third step (Fig. 9; walking).
    #[serde(default)]
    pub walk_snapshots: Vec<Snapshot>,
    /// The learned stepping's pose at each section of its evaluation (Fig. 6; stepping).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub step_snapshots: Vec<Snapshot>,
    /// Speed over the first 20 s of the nominal policy from the same start, m/s (walking).
    pub walk_speed_nominal: f64,
    /// Trials ended because the gait stalled (no section for the servo's timeout).
    pub timeouts: u64,
    /// Cross-validated R² of y(k+1) from the exploration data (None where it failed).
    pub predictability: Option<cb_learner::learner::Predictability>,
    /// The learned policy over the exploration's states: (ψ_roll(k), μ(x(k))) in degrees,
    /// μ the final policy mean (the greedy amplitude) at each transition's feature; empty
    /// where learning never started.
    pub policy: Vec<(f64, f64)>,
}

/// Section samples as the hex of their bytes (`cb_shm_types::describe`): exact, and the
/// payload's layout test guards the format.
pub(super) mod sections_hex {
    use cb_shm_types::describe::{as_bytes, from_bytes};
    use cb_shm_types::SectionSample;
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[SectionSample], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| {
            as_bytes(x)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect::<String>()
        }))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<SectionSample>, D::Error> {
        let hex: Vec<String> = Vec::deserialize(d)?;
        hex.iter()
            .map(|h| {
                let bytes: Option<Vec<u8>> = (0..h.len())
                    .step_by(2)
                    .map(|i| h.get(i..i + 2).and_then(|p| u8::from_str_radix(p, 16).ok()))
                    .collect();
                bytes
                    .and_then(|b| from_bytes::<SectionSample>(&b))
                    .ok_or_else(|| {
                        D::Error::custom("a section sample of the wrong size or not hex")
                    })
            })
            .collect()
    }
}

/// A shard's record (`shard.json`): what it ran and what came out, for `cb experiment merge`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// Everything the runs depend on (task, feature kinds, trials, seed, servo parameters,
    /// learner settings, launch file): shards merge only when it is the same.
    pub setup: String,
    /// The task.
    pub task: LearnTask,
    /// Feature kinds, in the order a whole run gives them.
    pub kinds: Vec<FeatureKind>,
    /// Learning trials per run.
    pub trials: usize,
    /// Run indices held, `from..to`.
    pub runs: (usize, usize),
    /// Wall time, s.
    pub wall_s: f64,
    /// Every learning run, in a whole run's order (kind, then run index; the constant
    /// baseline's last).
    pub results: Vec<RunResult>,
    /// Walking: the constant sweep from the resets of these runs.
    #[serde(default)]
    pub sweep: Vec<SweepRow>,
    /// The pushes of a disturbed experiment.
    #[serde(default)]
    pub pushes: Option<Pushes>,
}

/// The file of a shard in its output folder.
pub const SHARD_FILE: &str = "shard.json";

impl RunResult {
    /// (feature, ψ_roll) of the exploration data, for 1-D features only (empty otherwise).
    pub fn feature_vs_roll(&self) -> Vec<(f64, f64)> {
        self.explored
            .iter()
            .filter_map(|(t, x)| match x[..] {
                [f] => Some((f, t.psi_roll)),
                _ => None,
            })
            .collect()
    }
}
