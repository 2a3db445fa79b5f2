use cb_kdr::*;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
fn main() {
    let fs: Vec<(&str, Box<dyn Fn(f64, f64) -> f64>)> = vec![
        (
            "sin+sq",
            Box::new(|a: f64, b: f64| a.sin() * 2.0 + 0.5 * b * b),
        ),
        (
            "tanh*exp",
            Box::new(|a: f64, b: f64| (2.0 * a).tanh() + (0.7 * b).exp()),
        ),
        (
            "a*(1+b)^2 /.. ",
            Box::new(|a: f64, b: f64| a * (1.0 + 0.5 * b).powi(2)),
        ),
        (
            "sin(a)+cos(b)",
            Box::new(|a: f64, b: f64| (1.5 * a).sin() + 2.0 * (b).cos()),
        ),
    ];
    for (name, f) in &fs {
        let (mut ek, mut eg) = (vec![], vec![]);
        for seed in 0..6u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let x = DMatrix::from_fn(200, 10, |_, _| StandardNormal.sample(&mut rng));
            let b = random_projection(10, 2, seed + 100);
            let z = &x * &b;
            let y = DMatrix::from_fn(200, 1, |r, _| {
                let e: f64 = StandardNormal.sample(&mut rng);
                f(z[(r, 0)], z[(r, 1)]) + 0.1 * e
            });
            for (m, v) in [(Method::Kdr, &mut ek), (Method::Gkdr, &mut eg)] {
                let fit = fit(
                    &x,
                    &y,
                    None,
                    &KdrOptions {
                        dim: 2,
                        method: m,
                        ..Default::default()
                    },
                )
                .unwrap();
                let back = DMatrix::from_fn(10, 2, |r, c| fit.b[(r, c)] / fit.x_map.scale[r]);
                v.push(subspace_distance(&back, &b));
            }
        }
        let mx = |v: &Vec<f64>| v.iter().cloned().fold(0.0, f64::max);
        println!("{name}: kdr max {:.3} gkdr max {:.3}", mx(&ek), mx(&eg));
    }
}
