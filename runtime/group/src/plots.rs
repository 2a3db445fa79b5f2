//! PNG plots (plotters, bitmap backend) beside the CSVs of an experiment.
//!
//! Text uses DejaVu Sans from the system (Debian's fonts-dejavu-core); where it is missing
//! the plots are drawn without labels rather than not at all.

use anyhow::Result;
use plotters::prelude::*;
use std::path::Path;

const FONT_PATHS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the label font once; returns whether text can be drawn.
pub fn init_font() -> bool {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FONT.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// One line with an optional ±band.
pub struct Series<'a> {
    /// Legend.
    pub name: &'a str,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Half-width of the band at each point (same length), if any.
    pub band: Option<Vec<f64>>,
    /// Colour.
    pub color: RGBColor,
    /// Draw points instead of a line.
    pub scatter: bool,
}

fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Draws `series` into `path` (800×500 PNG), with an optional horizontal reference line.
pub fn line_plot(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    hline: Option<(f64, &str)>,
) -> Result<()> {
    let text = init_font();
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (x0, x1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let ys = series.iter().flat_map(|s| {
        s.points.iter().enumerate().flat_map(move |(i, p)| {
            let b = s.band.as_ref().map_or(0.0, |b| b[i]);
            [p.1 - b, p.1 + b]
        })
    });
    let (mut y0, mut y1) = range(ys.chain(hline.map(|h| h.0)));
    if y0 == y1 {
        y0 -= 1.0;
        y1 += 1.0;
    }
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(15)
        .x_label_area_size(if text { 40 } else { 5 })
        .y_label_area_size(if text { 70 } else { 5 });
    if text {
        builder.caption(title, ("sans-serif", 20));
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(xlabel).y_desc(ylabel);
    } else {
        mesh.disable_x_mesh()
            .disable_y_mesh()
            .x_labels(0)
            .y_labels(0);
    }
    mesh.draw()?;
    for s in series {
        if let Some(b) = &s.band {
            let upper: Vec<(f64, f64)> = s
                .points
                .iter()
                .zip(b)
                .map(|(p, b)| (p.0, p.1 + b))
                .collect();
            let mut poly = upper.clone();
            poly.extend(s.points.iter().zip(b).rev().map(|(p, b)| (p.0, p.1 - b)));
            chart.draw_series(std::iter::once(Polygon::new(poly, s.color.mix(0.2))))?;
        }
        let color = s.color;
        if s.scatter {
            let a =
                chart.draw_series(s.points.iter().map(|p| Circle::new(*p, 3, color.filled())))?;
            if text {
                a.label(s.name)
                    .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
            }
        } else {
            let a = chart.draw_series(LineSeries::new(s.points.clone(), color.stroke_width(2)))?;
            if text {
                a.label(s.name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
        }
    }
    if let Some((h, name)) = hline {
        let a = chart.draw_series(DashedLineSeries::new(
            vec![(x0, h), (x1, h)],
            6,
            4,
            BLACK.into(),
        ))?;
        if text {
            a.label(name)
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// The pose of every link of the robot at one moment: a sensor state's base pose and joint
/// angles through the URDF ([`cb_logger::kinematics`]). Returns (link, parent link, world
/// position of the link's frame, world rotation) in the tree's order, root first.
fn link_poses(
    kin: &cb_logger::kinematics::Kinematics,
    s: &cb_shm_types::SensorState,
) -> Vec<(String, String, nalgebra::Isometry3<f64>)> {
    use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
    let mut ts = Vec::new();
    kin.transforms(s, &mut ts);
    let mut world: std::collections::HashMap<&str, Isometry3<f64>> = Default::default();
    let mut out = Vec::new();
    for t in &ts {
        let [x, y, z, w] = t.rotation;
        let local = Isometry3::from_parts(
            Translation3::new(t.translation[0], t.translation[1], t.translation[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        );
        let pose = world.get(t.parent).map_or(local, |p| p * local);
        world.insert(t.child, pose);
        out.push((t.child.to_string(), t.parent.to_string(), pose));
    }
    out
}

/// Fig. 9: a side view (x forward, z up) of the robot at each of `poses` (sensor states of one
/// walk), every link of the URDF `urdf` drawn as a stick from its parent's frame to its own,
/// the torso up its z axis to its top and each foot as its sole; the right leg red, the left
/// blue, later snapshots darker. A dashed line marks the start (the first pose's base x).
pub fn walk_strip(
    path: &Path,
    title: &str,
    urdf: &str,
    poses: &[cb_shm_types::SensorState],
) -> Result<()> {
    robot_strip(path, title, urdf, poses, View::Side)
}

/// Fig. 6: a frontal view (y to the robot's left, z up, as seen from in front of it) of the
/// robot at each of `poses` (sensor states of one stepping run), drawn as [`walk_strip`] draws
/// them, each snapshot [`FRONT_SPACING_M`] to the right of the one before, the feet as their
/// soles across.
pub fn step_strip(
    path: &Path,
    title: &str,
    urdf: &str,
    poses: &[cb_shm_types::SensorState],
) -> Result<()> {
    robot_strip(path, title, urdf, poses, View::Front)
}

/// How far apart [`step_strip`] draws its snapshots, m (chosen here: the model's hips are
/// 0.2 m apart, so a rolling robot stays clear of its neighbours).
pub const FRONT_SPACING_M: f64 = 0.8;

/// Which plane a strip of the robot is drawn in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum View {
    /// x forward, z up.
    Side,
    /// y to the left, z up, snapshots side by side.
    Front,
}

fn robot_strip(
    path: &Path,
    title: &str,
    urdf: &str,
    poses: &[cb_shm_types::SensorState],
    view: View,
) -> Result<()> {
    use nalgebra::{Point3, Vector3};
    let kin = cb_logger::kinematics::Kinematics::from_urdf(urdf)?;
    // Drawn sizes from the model (assets/cb_biped.urdf): the torso's box is 0.71 m tall from
    // its frame, a foot's sole 0.24 m long and 0.12 m wide, centred 0.03 m ahead of and
    // 0.08 m below its frame.
    const TORSO_TOP_M: f64 = 0.71;
    const SOLE: (f64, f64, f64) = (-0.09, 0.15, -0.08);
    const SOLE_HALF_WIDTH_M: f64 = 0.06;
    // (snapshot, side: 'r', 'l' or 't', the stick's two ends (horizontal, z)).
    type Stick = (usize, char, [(f64, f64); 2]);
    let mut sticks: Vec<Stick> = Vec::new();
    for (k, s) in poses.iter().enumerate() {
        let flat = |p: Point3<f64>| match view {
            View::Side => (p.x, p.z),
            View::Front => (p.y + k as f64 * FRONT_SPACING_M, p.z),
        };
        let links = link_poses(&kin, s);
        for (link, parent, pose) in &links {
            let side = link.chars().next().unwrap_or('t');
            let at = pose * Point3::origin();
            if let Some((_, _, pp)) = links.iter().find(|(l, _, _)| l == parent) {
                let from = pp * Point3::origin();
                sticks.push((k, side, [flat(from), flat(at)]));
            }
            if parent == cb_logger::kinematics::WORLD_FRAME {
                let top = pose * Point3::from(Vector3::new(0.0, 0.0, TORSO_TOP_M));
                sticks.push((k, 't', [flat(at), flat(top)]));
            }
            if link.ends_with("foot") {
                let (a, b) = match view {
                    View::Side => (
                        Point3::new(SOLE.0, 0.0, SOLE.2),
                        Point3::new(SOLE.1, 0.0, SOLE.2),
                    ),
                    View::Front => {
                        let mid = 0.5 * (SOLE.0 + SOLE.1);
                        (
                            Point3::new(mid, -SOLE_HALF_WIDTH_M, SOLE.2),
                            Point3::new(mid, SOLE_HALF_WIDTH_M, SOLE.2),
                        )
                    }
                };
                sticks.push((k, side, [flat(pose * a), flat(pose * b)]));
            }
        }
    }
    let text = init_font();
    let (x0, x1) = range(sticks.iter().flat_map(|(_, _, p)| [p[0].0, p[1].0]));
    let (x0, x1) = (x0 - 0.2, x1 + 0.2);
    let (z0, z1) = (0.0, 1.7);
    // Metres to pixels alike on both axes, so the robot is not stretched.
    let h = 420u32;
    let w = (((x1 - x0) / (z1 - z0)) * f64::from(h - 60)).clamp(400.0, 2400.0) as u32 + 90;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(15)
        .x_label_area_size(if text { 35 } else { 5 })
        .y_label_area_size(if text { 45 } else { 5 });
    if text {
        builder.caption(title, ("sans-serif", 18));
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, z0..z1)?;
    let mut mesh = chart.configure_mesh();
    if text {
        match view {
            View::Side => mesh.x_desc("x (m)"),
            View::Front => mesh.x_desc(format!(
                "y (m), each snapshot {FRONT_SPACING_M} m to the right of the one before"
            )),
        };
        mesh.y_desc("z (m)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.disable_x_mesh().disable_y_mesh().draw()?;
    chart.draw_series(LineSeries::new(
        vec![(x0, 0.0), (x1, 0.0)],
        BLACK.stroke_width(1),
    ))?;
    if let (View::Side, Some(first)) = (view, poses.first()) {
        let x = first.base_pos[0];
        chart.draw_series(DashedLineSeries::new(
            vec![(x, z0), (x, z1)],
            6,
            4,
            BLACK.stroke_width(1),
        ))?;
    }
    let n = poses.len().max(1) as f64;
    for (k, side, seg) in &sticks {
        // Later snapshots darker: 0.35 → 1.0 opacity.
        let alpha = 0.35 + 0.65 * (*k as f64 + 1.0) / n;
        let color = match side {
            'r' => RGBColor(200, 30, 30),
            'l' => RGBColor(30, 60, 200),
            _ => RGBColor(40, 40, 40),
        };
        chart.draw_series(std::iter::once(PathElement::new(
            seg.to_vec(),
            color.mix(alpha).stroke_width(2),
        )))?;
    }
    root.present()?;
    Ok(())
}

/// The plots of a run folder, drawn by `cb launch --out DIR` after the group ends from the CSVs
/// the members wrote: `learning_curve.png` (from the learner's `learning_curve.csv`), and from
/// its `sections.csv`: `section_psi_roll.png` (stepping, Fig. 5: ψ_roll at each section, with
/// ψ_d) or `section_pitch_rate.png` (walking, Fig. 8); and `feature_vs_roll.png` (stepping,
/// Fig. 4) from the learner's `feature_vs_roll.csv`: the exploration samples, as `cb
/// experiment` plots them. Returns the files written.
pub fn run_folder(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut written = Vec::new();
    let read = |name: &str| -> Option<Vec<Vec<String>>> {
        let text = std::fs::read_to_string(dir.join(name)).ok()?;
        Some(
            text.lines()
                .skip(1)
                .map(|l| l.split(',').map(str::to_string).collect())
                .collect(),
        )
    };
    let num = |s: &str| s.parse::<f64>().unwrap_or(f64::NAN);
    if let Some(rows) = read("learning_curve.csv") {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.len() >= 2)
            .map(|r| (num(&r[0]), num(&r[1])))
            .collect();
        if !pts.is_empty() {
            let p = dir.join("learning_curve.png");
            line_plot(
                &p,
                "learning curve (return per trial)",
                "trial",
                "return",
                &[Series {
                    name: "return",
                    points: pts,
                    band: None,
                    color: BLUE,
                    scatter: false,
                }],
                None,
            )?;
            written.push(p);
        }
    }
    if let Some(rows) = read("sections.csv") {
        let rows: Vec<&Vec<String>> = rows.iter().filter(|r| r.len() >= 14).collect();
        let learn = |r: &&&Vec<String>| r[1] == "learn";
        // Walking learns on a 3-D feature; stepping on a 1-D one.
        let walking = rows.iter().filter(learn).any(|r| num(&r[11]).is_finite());
        let (col, file, title, unit, target) = if walking {
            (
                6,
                "section_pitch_rate.png",
                "Fig. 8: dψ_pitch/dt at the Poincaré section",
                "dψ_pitch/dt (rad/s)",
                None,
            )
        } else {
            (
                5,
                "section_psi_roll.png",
                "Fig. 5: ψ_roll at the Poincaré section",
                "ψ_roll (deg)",
                Some((2.0, "ψ_d")),
            )
        };
        let pick = |phase: &str| -> Vec<(f64, f64)> {
            rows.iter()
                .enumerate()
                .filter(|(_, r)| r[1] == phase)
                .map(|(i, r)| (i as f64, num(&r[col])))
                .filter(|p| p.1.is_finite())
                .collect()
        };
        let p = dir.join(file);
        line_plot(
            &p,
            title,
            "section (in order)",
            unit,
            &[
                Series {
                    name: "exploration",
                    points: pick("explore"),
                    band: None,
                    color: RGBColor(150, 150, 150),
                    scatter: true,
                },
                Series {
                    name: "learning",
                    points: pick("learn"),
                    band: None,
                    color: BLUE,
                    scatter: true,
                },
            ],
            target,
        )?;
        written.push(p);
    }
    // Fig. 4 as `cb experiment` draws it: the exploration samples KDR was fitted on (the
    // learner's `feature_vs_roll.csv`), not the learning sections, whose falls (ψ_roll near
    // ±36°) would make the correlation.
    if let Some(rows) = read("feature_vs_roll.csv") {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.len() >= 2)
            .map(|r| (num(&r[0]), num(&r[1])))
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        if pts.len() > 2 {
            let n = pts.len() as f64;
            let (mx, my) = (
                pts.iter().map(|p| p.0).sum::<f64>() / n,
                pts.iter().map(|p| p.1).sum::<f64>() / n,
            );
            let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
            for (x, y) in &pts {
                sxy += (x - mx) * (y - my);
                sxx += (x - mx) * (x - mx);
                syy += (y - my) * (y - my);
            }
            let r = sxy / (sxx * syy).sqrt().max(f64::MIN_POSITIVE);
            let p = dir.join("feature_vs_roll.png");
            line_plot(
                &p,
                &format!(
                    "Fig. 4: KDR feature vs ψ_roll, {} exploration samples (r = {r:.2})",
                    pts.len()
                ),
                "feature x = Bᵀx^f",
                "ψ_roll (deg)",
                &[Series {
                    name: "exploration samples (KDR's data)",
                    points: pts,
                    band: None,
                    color: BLUE,
                    scatter: true,
                }],
                None,
            )?;
            written.push(p);
        }
    }
    Ok(written)
}
