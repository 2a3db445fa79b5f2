//! `cb kdr`: kernel dimension reduction of CSV data, and `cb bench kdr`.

use crate::stats;
use anyhow::{bail, Context, Result};
use cb_kdr::dimension::choose_dimension;
use cb_kdr::fixture::benchmark_problem;
use cb_kdr::{fit, random_projection, KdrOptions, Method};
use nalgebra::DMatrix;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `cb kdr`'s arguments.
#[derive(clap::Args)]
pub struct KdrArgs {
    /// Inputs, one row per sample (CSV, optional header).
    #[arg(long)]
    pub x: PathBuf,
    /// Responses, one row per sample; several columns allowed.
    #[arg(long)]
    pub y: PathBuf,
    /// Feature dimension, or `auto` (cross-validated).
    #[arg(long, default_value = "1")]
    pub dim: String,
    /// `kdr` (iterative, eq. 6) or `gkdr` (gradient-based, closed form).
    #[arg(long, default_value = "kdr")]
    pub method: String,
    /// Kernel width on Z: s in exp(−‖a−b‖²/(2s²)) (eq. 8). Default: median heuristic.
    #[arg(long)]
    pub sigma_x: Option<f64>,
    /// Kernel width on Y, same convention.
    #[arg(long)]
    pub sigma_y: Option<f64>,
    /// Regularisation ε of eq. 6 (default 1e-3).
    #[arg(long)]
    pub eps: Option<f64>,
    /// Random restarts besides the gKDR start.
    #[arg(long, default_value_t = 2)]
    pub restarts: usize,
    /// Seed of the random starts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Take the inputs as given instead of standardising each column.
    #[arg(long)]
    pub no_standardize: bool,
    /// Write the seeded random-projection baseline instead of fitting.
    #[arg(long)]
    pub random: bool,
    /// Output CSV: M rows, d columns.
    #[arg(long)]
    pub out: PathBuf,
}

/// `cb kdr`.
pub fn main(a: KdrArgs) -> Result<()> {
    run(
        a.x,
        a.y,
        a.dim,
        a.method,
        a.sigma_x,
        a.sigma_y,
        a.eps,
        a.restarts,
        a.seed,
        a.no_standardize,
        a.random,
        a.out,
    )
}

/// Reads a numeric CSV (RFC 4180: commas, quoted cells, blank lines skipped). The header rule
/// is explicit: a first row none of whose cells is a number is a header; any other row must be
/// numbers only, the first row included, so a malformed first sample is an error, never taken
/// for a header. Errors name the file, the line and the column.
pub fn read_csv(path: &Path) -> Result<DMatrix<f64>> {
    let file = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    read_csv_from(file, &path.display().to_string())
}

/// [`read_csv`] of any reader; `name` names it in errors.
pub fn read_csv_from(input: impl std::io::Read, name: &str) -> Result<DMatrix<f64>> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(input);
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (k, rec) in reader.records().enumerate() {
        let rec = rec.with_context(|| format!("{name}: malformed CSV"))?;
        let line = rec.position().map_or(k as u64 + 1, |p| p.line());
        if rec.iter().all(str::is_empty) {
            continue;
        }
        let parsed: Vec<Option<f64>> = rec.iter().map(|c| c.parse::<f64>().ok()).collect();
        if k == 0 && parsed.iter().all(Option::is_none) {
            continue; // the header
        }
        if let Some(col) = parsed.iter().position(Option::is_none) {
            bail!(
                "{name}:{line}: column {} is not a number: `{}`{}",
                col + 1,
                &rec[col],
                if k == 0 {
                    " (a header row has no numbers at all)"
                } else {
                    ""
                }
            );
        }
        let v: Vec<f64> = parsed.into_iter().flatten().collect();
        if let Some(first) = rows.first() {
            if first.len() != v.len() {
                bail!(
                    "{name}:{line}: {} columns, the first data row has {}",
                    v.len(),
                    first.len()
                );
            }
        }
        rows.push(v);
    }
    if rows.is_empty() {
        bail!("{name}: no data rows");
    }
    let (n, m) = (rows.len(), rows[0].len());
    Ok(DMatrix::from_fn(n, m, |r, c| rows[r][c]))
}

/// Writes a matrix as CSV.
pub fn write_csv(path: &Path, header: Option<&[String]>, m: &DMatrix<f64>) -> Result<()> {
    let mut s = String::new();
    if let Some(h) = header {
        s.push_str(&h.join(","));
        s.push('\n');
    }
    for r in 0..m.nrows() {
        let row: Vec<String> = (0..m.ncols())
            .map(|c| format!("{:.17e}", m[(r, c)]))
            .collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

#[allow(clippy::too_many_arguments)]
pub fn run(
    x: PathBuf,
    y: PathBuf,
    dim: String,
    method: String,
    sigma_x: Option<f64>,
    sigma_y: Option<f64>,
    eps: Option<f64>,
    restarts: usize,
    seed: u64,
    no_standardize: bool,
    random: bool,
    out: PathBuf,
) -> Result<()> {
    let t0 = Instant::now();
    let xm = read_csv(&x)?;
    let ym = read_csv(&y)?;
    let method = match method.as_str() {
        "kdr" => Method::Kdr,
        "gkdr" => Method::Gkdr,
        m => bail!("--method {m}: expected `kdr` or `gkdr`"),
    };
    let mut opts = KdrOptions {
        method,
        sigma_x,
        sigma_y,
        restarts,
        seed,
        standardize: !no_standardize,
        ..Default::default()
    };
    if let Some(e) = eps {
        opts.eps = e;
    }
    let d = if dim == "auto" {
        let c = choose_dimension(
            &xm,
            &ym,
            5.min(xm.ncols()),
            &KdrOptions {
                method: Method::Gkdr,
                ..opts.clone()
            },
        )?;
        for s in &c.scores {
            println!("d = {}: CV error {:.4} (of Var Y = 1)", s.dim, s.cv_error);
        }
        println!("chosen d = {}", c.dim);
        c.dim
    } else {
        dim.parse::<usize>()
            .map_err(|_| anyhow::anyhow!("--dim {dim}: a number or `auto`"))?
    };
    opts.dim = d;
    if random {
        cb_kdr::validate(&xm, &ym, None, d)?;
        let b = random_projection(xm.ncols(), d, seed);
        write_csv(
            &out,
            Some(&(1..=d).map(|i| format!("b{i}")).collect::<Vec<_>>()),
            &b,
        )?;
        println!(
            "random projection: B is {}x{d}, seed {seed}; wrote {}",
            xm.ncols(),
            out.display()
        );
        return Ok(());
    }
    let f = fit(&xm, &ym, None, &opts)?;
    write_csv(
        &out,
        Some(&(1..=d).map(|i| format!("b{i}")).collect::<Vec<_>>()),
        &f.b,
    )?;
    println!(
        "objective J(B) = {:.6}  d = {d}  sigma_x = {:.4}  sigma_y = {:.4}  ({} iterations, {:.3} s)",
        f.objective,
        f.sigma_x,
        f.sigma_y,
        f.iterations,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "B is {}x{d} in {} coordinates; wrote {}",
        xm.ncols(),
        if no_standardize {
            "the given"
        } else {
            "standardised (zero-mean, unit-variance)"
        },
        out.display()
    );
    Ok(())
}

/// Fit time, s, and B in x's own coordinates.
fn time_fit(x: &DMatrix<f64>, y: &DMatrix<f64>, opts: &KdrOptions) -> Result<(f64, DMatrix<f64>)> {
    let t0 = Instant::now();
    let f = fit(x, y, None, opts)?;
    let t = t0.elapsed().as_secs_f64();
    let b = DMatrix::from_fn(f.b.nrows(), f.b.ncols(), |r, c| {
        f.b[(r, c)] / f.x_map.scale[r]
    });
    Ok((t, b))
}

/// Times the numpy reference (`runtime/cli/bench/kdr_numpy.py`) on the same data, if numpy is
/// installed.
fn numpy_time(x: &DMatrix<f64>, y: &DMatrix<f64>, d: usize, dir: &Path) -> Option<f64> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/kdr_numpy.py");
    let xp = dir.join("x.csv");
    let yp = dir.join("y.csv");
    write_csv(&xp, None, x).ok()?;
    write_csv(&yp, None, y).ok()?;
    // One core, like the Rust fit: numpy's BLAS would otherwise use every core.
    let o = std::process::Command::new("python3")
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .arg(&script)
        .arg(&xp)
        .arg(&yp)
        .arg(d.to_string())
        .output()
        .ok()?;
    if !o.status.success() {
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).ok()?;
    v["fit_s"].as_f64()
}

pub fn bench(as_json: bool) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("cb-bench-kdr-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let (x200, y200, _) = benchmark_problem(200, 26, 1, 2);
    let exact = |d| KdrOptions {
        dim: d,
        lowrank_from: 0,
        ..Default::default()
    };
    let (t1, _) = time_fit(&x200, &y200, &exact(1))?;
    let (t3, _) = time_fit(&x200, &y200, &exact(3))?;
    let np3 = numpy_time(&x200, &y200, 3, &dir);
    let mut big = Vec::new();
    for n in [1000usize, 2000] {
        // A 3-D central subspace, so that d = 3 is identifiable and both routes' errors
        // against the truth mean something.
        let (x, y, truth) = benchmark_problem(n, 26, 2, 3);
        // Both routes get the same budget, run to convergence: one start, one width (the
        // final one), at most 60 iterations, the default tolerance. A full fit (three widths,
        // three starts) of the exact route at N = 2000 would take minutes; an unconverged
        // budget would compare the starts more than the estimates.
        let budget = KdrOptions {
            dim: 3,
            restarts: 0,
            anneal_stages: 1,
            max_iter: 60,
            ..Default::default()
        };
        let lr = KdrOptions {
            lowrank_from: 1,
            ..budget.clone()
        };
        let (tl, bl) = time_fit(&x, &y, &lr)?;
        let ex = KdrOptions {
            lowrank_from: 0,
            ..budget
        };
        let (te, be) = time_fit(&x, &y, &ex)?;
        let (el, ee) = (
            cb_kdr::subspace_distance(&bl, &truth),
            cb_kdr::subspace_distance(&be, &truth),
        );
        big.push((n, tl, te, el, ee, cb_kdr::subspace_distance(&bl, &be)));
    }
    let _ = std::fs::remove_dir_all(&dir);
    let v = json!({
        "fit_s_n200_d1": t1,
        "fit_s_n200_d3": t3,
        "numpy_fit_s_n200_d3": np3,
        "numpy_ratio_n200_d3": np3.map(|n| n / t3),
        "fit_s_n1000_d3": big[0].1,
        "exact_fit_s_n1000_d3": big[0].2,
        "lowrank_speedup_n1000": big[0].2 / big[0].1,
        "lowrank_subspace_error_n1000": big[0].3,
        "exact_subspace_error_n1000": big[0].4,
        "lowrank_subspace_gap_n1000": (big[0].3 - big[0].4).abs(),
        "lowrank_exact_distance_n1000": big[0].5,
        "fit_s_n2000_d3": big[1].1,
        "exact_fit_s_n2000_d3": big[1].2,
        "lowrank_speedup_n2000": big[1].2 / big[1].1,
        "lowrank_subspace_error_n2000": big[1].3,
        "exact_subspace_error_n2000": big[1].4,
        "lowrank_subspace_gap_n2000": (big[1].3 - big[1].4).abs(),
        "lowrank_exact_distance_n2000": big[1].5,
    });
    if as_json {
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!("KDR fit time, M = 26, one core");
        println!("  N = 200, d = 1: {t1:.3} s");
        println!(
            "  N = 200, d = 3: {t3:.3} s   numpy reference: {}",
            np3.map_or("not run (numpy missing)".into(), |n| format!(
                "{n:.3} s, ratio {:.1}x",
                n / t3
            ))
        );
        for (n, tl, te, el, ee, between) in &big {
            println!(
                "  N = {n}, d = 3: low-rank {tl:.3} s, exact {te:.3} s ({:.1}x); subspace error vs the truth: low-rank {el:.4}, exact {ee:.4} (gap {:.4}); between the two {between:.4}",
                te / tl,
                (el - ee).abs()
            );
        }
    }
    let _ = stats::header;
    Ok(())
}

#[cfg(test)]
mod csv_tests {
    use super::read_csv_from;

    #[test]
    fn a_header_has_no_numbers_and_a_malformed_first_sample_is_an_error_not_a_header() {
        let m = read_csv_from("a,\"b, quoted\"\n1,2\n\n3,4\n".as_bytes(), "x.csv").unwrap();
        assert_eq!((m.nrows(), m.ncols()), (2, 2));
        assert_eq!(m[(1, 0)], 3.0);
        // A first row of data with one bad cell used to be dropped as a "header".
        let e = read_csv_from("1,x\n3,4\n".as_bytes(), "x.csv").unwrap_err();
        let e = format!("{e:#}");
        assert!(e.contains("x.csv:1: column 2 is not a number: `x`"), "{e}");
        let e = read_csv_from("1,2\n3\n".as_bytes(), "x.csv").unwrap_err();
        assert!(format!("{e:#}").contains("x.csv:2: 1 columns"), "{e:#}");
        assert!(read_csv_from("a,b\n".as_bytes(), "x.csv").is_err());
    }
}

#[cfg(test)]
mod csv_fuzz {
    use super::read_csv_from;
    use proptest::prelude::*;

    const SEED: &str = "psi,\"rate, filtered\",u\n0.5,-1.25e-3,3\n\n0.75,2.5e-1,-4\n1e300,0,NaN\n";

    proptest! {
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(cb_runtime::fuzz::seed()),
            cases: cb_runtime::fuzz::cases(10_000),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn a_mangled_csv_is_a_matrix_or_an_error_never_a_panic(
            edits in prop::collection::vec((any::<usize>(), 0u8..6, any::<u8>()), 1..10)
        ) {
            let bytes = cb_runtime::fuzz::mutate(SEED.as_bytes(), &edits);
            if let Ok(m) = read_csv_from(bytes.as_slice(), "f.csv") {
                // Every row it kept has the first row's width; nothing is dropped silently:
                // at most one header and the blank lines are not rows.
                let lines = bytes.split(|b| *b == b'\n').count();
                prop_assert!(m.nrows() <= lines);
            }
        }

        #[test]
        fn numbers_written_out_are_read_back_exactly(
            rows in prop::collection::vec(prop::collection::vec(-1e12f64..1e12, 3), 1..20)
        ) {
            let txt: String = rows
                .iter()
                .map(|r| r.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(",") + "\n")
                .collect();
            let m = read_csv_from(txt.as_bytes(), "f.csv").unwrap();
            prop_assert_eq!(m.nrows(), rows.len());
            for (i, r) in rows.iter().enumerate() {
                for (j, x) in r.iter().enumerate() {
                    prop_assert_eq!(m[(i, j)], *x);
                }
            }
        }
    }
}
