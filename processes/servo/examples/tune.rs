//! In-process sim + servo, for tuning: `cargo run --release -p cb-servo --features probes --example tune -- stepping 30`
use cb_physics::Sim;
use cb_servo::{Servo, ServoParams};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let task = args.get(1).map(String::as_str).unwrap_or("stepping");
    let secs: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20.0);
    let mut p = if task == "walking" {
        ServoParams::walking()
    } else {
        ServoParams::stepping()
    };
    for kv in args.iter().skip(3) {
        let (k, v) = kv.split_once('=').unwrap();
        let v: f64 = v.parse().unwrap();
        match k {
            "roll_sign" => p.roll_sign = v,
            "lift_sign" => p.lift_sign = v,
            "a_roll" => {
                p.a_hip_roll_deg = v;
                p.a_ankle_roll_deg = v;
            }
            "a_pitch" => p.a_pitch_deg = v,
            "a_walk" => p.a_walk_nominal_deg = v,
            "delta" => p.walk_phase_deg = v,
            "kp" => p.kp = [v; 10],
            "kd" => p.kd = [v; 10],
            "ankle" => p.walk_ankle_offset_deg = v,
            "kc" => p.k_c = v,
            "wstart" => p.walk_start_s = v,
            "a_step" => p.a_step_nominal_deg = v,
            "wramp" => p.walk_ramp_s = v,
            _ => panic!("unknown {k}"),
        }
    }
    let mut sim = match std::env::var("URDF") {
        Ok(path) => Sim::new(
            cb_physics::Model::load(std::path::Path::new(&path)).unwrap(),
            cb_physics::SimConfig::default(),
        )
        .unwrap(),
        Err(_) => Sim::default_robot().unwrap(),
    };
    let mut servo = Servo::new(p);
    let mut s = sim.state();
    let n = (secs * 1000.0) as usize;
    let mut secs_list = vec![];
    let mut minf = [f64::MAX; 2];
    for k in 0..n {
        let out = servo.step(Some(&s));
        if let Some(sec) = out.section {
            secs_list.push(sec);
        }
        s = sim.step(&out.command.torque);
        if s.flags & 1 != 0 {
            println!(
                "FELL at {:.2}s base {:.3?} rpy {:.3?}",
                s.time_s, s.base_pos, s.base_rpy
            );
            break;
        }
        if k > 3000 {
            minf[0] = minf[0].min(s.foot_force[0]);
            minf[1] = minf[1].min(s.foot_force[1]);
        }
        if k % std::env::var("EVERY")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1000usize)
            == 0
        {
            println!("t {:5.1} x {:+.3} y {:+.3} z {:.3} rpy {:+.3} {:+.3} {:+.3} F {:4.0} {:4.0} psi {:+.2}deg phi {:.2} osc {:.2}",
              s.time_s, s.base_pos[0], s.base_pos[1], s.base_pos[2], s.base_rpy[0], s.base_rpy[1], s.base_rpy[2], s.foot_force[0], s.foot_force[1], out.oscillator.psi_roll.to_degrees(), out.oscillator.robot_phase, out.oscillator.phase[0]);
        }
    }
    let periods: Vec<f64> = secs_list
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    let mean_p = periods.iter().sum::<f64>() / periods.len().max(1) as f64;
    let psis: Vec<f64> = secs_list.iter().map(|s| s.psi_roll.to_degrees()).collect();
    println!(
        "sections {} mean period {:.3}s psi_roll at sections: {:.2?}",
        secs_list.len(),
        mean_p,
        &psis[psis.len().saturating_sub(8)..]
    );
    println!(
        "min foot force after 3s: R {:.0} L {:.0} (0 = foot lifted)",
        minf[0], minf[1]
    );
    println!(
        "final x {:.3} speed {:.3} m/s",
        s.base_pos[0],
        s.base_pos[0] / s.time_s
    );
}
