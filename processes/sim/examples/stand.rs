use cb_sim::{Sim, REST_POSTURE};
fn main() {
    let mut sim = Sim::default_robot().unwrap();
    let s0 = sim.state();
    println!(
        "mass {} top {:.3} base {:?} com {:?}",
        sim.total_mass(),
        sim.top_height(),
        s0.base_pos,
        s0.com
    );
    println!("q0 {:?}", s0.joint_pos);
    let (kp, kd) = (2000.0, 50.0);
    let t0 = std::time::Instant::now();
    let mut s = s0;
    for k in 0..10000 {
        let mut tau = [0.0; 10];
        for i in 0..10 {
            tau[i] = kp * (REST_POSTURE[i] - s.joint_pos[i]) - kd * s.joint_vel[i];
        }
        s = sim.step(&tau);
        if k % 1000 == 0 || k < 5 {
            println!("t {:.3} base {:.3?} rpy {:.3?} F {:.1?} sum {:.1} mg {:.1} cop {:.3?} com {:.3?} fl {}", s.time_s, s.base_pos, s.base_rpy, s.foot_force, s.foot_force[0]+s.foot_force[1], sim.total_mass()*9.81, s.cop, s.com, s.flags);
        }
    }
    println!("{:?} per step", t0.elapsed() / 10000);
}
