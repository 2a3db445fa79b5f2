//! Refits one run's stepping KDR feature from `exploration.csv` (written by `cb experiment`,
//! with the whole state x^f per transition) and compares, by the objective of eq. 6 at the
//! learner's settings (its defaults: s = 0.75, ε = 10⁻³; u(k) passed through), the direction the learner's
//! fit found (the `feature` column, rebuilt by least squares on the standardised state), a
//! refit with many random starts, and the direction that best reproduces ψ_roll(k) linearly.
//! A lower J is a better fit; if the ψ_roll direction has the lower J, the optimiser missed it.
//!
//! Regenerates the refit figures of docs/DECISIONS.md ("KDR's starts"):
//! `cargo run --release --manifest-path research/Cargo.toml --bin kdrrefit -- DIR/exploration.csv RUN`
//! (`--seed`: the run's learner seed, `--seed S` of the experiment × 1000 + RUN).
use anyhow::{bail, Context};
use cb_kdr::{fit, KdrOptions, Objective, Standardizer};
use cb_learner::{FeatureKind, LearnTask, LearnerConfig};
use clap::Parser;
use nalgebra::{DMatrix, DVector};

#[derive(Parser)]
#[command(about = "Refits a stepping run's KDR feature from its exploration.csv")]
struct Args {
    /// `exploration.csv` of a `cb experiment stepping` run folder.
    path: String,
    /// The run's index.
    #[arg(default_value = "0")]
    run: String,
    /// Random starts of the refit.
    #[arg(long, default_value_t = 20)]
    restarts: usize,
    /// The run's learner seed (`cb experiment --seed S` gives run R's learner S·1000 + R).
    #[arg(long, default_value_t = 1000)]
    seed: u64,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let (path, run, restarts, learner_seed) = (args.path, args.run, args.restarts, args.seed);
    let txt = std::fs::read_to_string(&path).with_context(|| path.clone())?;
    let mut lines = txt.lines();
    let header: Vec<&str> = lines.next().context("empty file")?.split(',').collect();
    if header.len() < 8 {
        bail!("{path} has no state columns (an exploration.csv of another version)");
    }
    let mut xs = Vec::new();
    let (mut u, mut y, mut psi, mut feat) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for l in lines {
        let c: Vec<&str> = l.split(',').collect();
        if c[0] != "kdr" || c[1] != run {
            continue;
        }
        u.push(c[3].parse::<f64>()?);
        psi.push(c[4].parse::<f64>()?);
        y.push(c[5].parse::<f64>()?);
        feat.push(c[6].parse::<f64>()?);
        xs.push(
            c[7..]
                .iter()
                .map(|v| v.parse::<f64>())
                .collect::<Result<Vec<_>, _>>()?,
        );
    }
    let n = xs.len();
    if n < 10 {
        bail!("run {run}: {n} KDR rows");
    }
    // The learner's live columns: those that moved.
    let m_all = xs[0].len();
    let live: Vec<usize> = (0..m_all)
        .filter(|&c| {
            let mean = xs.iter().map(|r| r[c]).sum::<f64>() / n as f64;
            xs.iter().map(|r| (r[c] - mean).powi(2)).sum::<f64>() / n as f64 > 1e-16
        })
        .collect();
    let x = DMatrix::from_fn(n, live.len(), |r, c| xs[r][live[c]]);
    let um = DMatrix::from_fn(n, 1, |r, _| u[r]);
    let ym = DMatrix::from_fn(n, 1, |r, _| y[r]);
    let xm = Standardizer::fit(&x, "x", true)?.apply(&x);
    let us = Standardizer::fit(&um, "u", true)?.apply(&um);
    let ys = Standardizer::fit(&ym, "y", true)?.apply(&ym);
    // The stepping learner's kernel width and ε, from its own defaults.
    let cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, learner_seed);
    let (s, eps) = (cfg.kdr_sigma, cfg.kdr_eps);
    let obj = Objective::new(xm.clone(), Some(&us), &ys, s, s, eps);
    // A unit direction b whose projection xm·b best matches the target t (least squares).
    let direction = |t: &[f64]| -> DMatrix<f64> {
        let tv = DVector::from_column_slice(t);
        let mean = tv.mean();
        let tv = tv.add_scalar(-mean);
        let svd = xm.clone().svd(true, true);
        let b = svd.solve(&tv, 1e-9).expect("svd solve");
        let b = b.normalize();
        DMatrix::from_column_slice(b.len(), 1, b.as_slice())
    };
    let corr = |b: &DMatrix<f64>| {
        let z: Vec<f64> = (xm.clone() * b).column(0).iter().copied().collect();
        cb_kdr::correlation(&DVector::from_vec(z), &DVector::from_column_slice(&psi))
    };
    let b_learner = direction(&feat);
    let b_roll = direction(&psi);
    println!(
        "run {run}: {n} transitions, {} live state columns",
        live.len()
    );
    for (name, b) in [("learner's fit", &b_learner), ("ψ_roll direction", &b_roll)] {
        println!(
            "{name:>28}: J = {:.5}, corr(feature, ψ_roll) = {:+.3}",
            obj.value(b),
            corr(b)
        );
    }
    for (r, finalists) in [(2, 1), (2, 3), (5, 1), (10, 1), (10, 3), (restarts, 1)] {
        let seed = learner_seed;
        let opts = KdrOptions {
            dim: 1,
            sigma_x: Some(s),
            sigma_y: Some(s),
            eps,
            restarts: r,
            finalists,
            seed,
            ..Default::default()
        };
        let f = fit(&x, &ym, Some(&um), &opts)?;
        println!(
            "{:>28}: J = {:.5}, corr(feature, ψ_roll) = {:+.3}",
            format!("{r} restarts, {finalists} finalists"),
            obj.value(&f.b),
            corr(&f.b)
        );
    }
    Ok(())
}
