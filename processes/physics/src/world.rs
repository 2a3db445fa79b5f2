//! The simulated biped: a rapier multibody on a flat floor, stepped at 1 kHz.
//!
//! [`Sim::step`] takes the joint torques of one command and returns the [`SensorState`] after
//! one `dt` step. Torques act as equal and opposite couples on the two bodies of each joint
//! (a pure generalised force on that joint's degree of freedom). Each joint also has an
//! actuator model integrated implicitly by rapier: a reflected inertia (armature) and a viscous
//! damping, see [`SimConfig`].

use crate::disturbance::{PushSchedule, Pushes};
use crate::model::{Model, ModelError, BASE_LINK, FOOT_LINKS};
use cb_shm_types::{sensor_flags, sim_command, SensorState, SimControl, N_JOINTS};
use rand::{Rng, SeedableRng};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};

/// Physics settings. Every default is "chosen here" unless noted; see `assets/README.md`.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Step, s. 1 ms: the CB controller's 1 kHz (Cheng et al. 2007).
    pub dt: f64,
    /// rapier solver iterations (substeps). 1 keeps a step under 40 µs with the contacts still
    /// holding the robot (docs/ARCHITECTURE.md: 38.5 µs at 1 on a 16-DoF biped).
    pub solver_iterations: usize,
    /// Foot-floor Coulomb friction coefficient (rubber soles on a lab floor).
    pub friction: f64,
    /// Reflected actuator inertia per joint, kg·m². Also keeps the explicit 1 kHz PD of the
    /// servo stable on the light foot links: a damping gain kd needs I_eff > kd·dt/2.
    pub armature: f64,
    /// Passive viscous damping per joint, N·m·s/rad (hydraulic actuator leakage/friction).
    pub joint_damping: f64,
    /// The fall detector fires when the torso origin is below this height, m.
    pub fall_height: f64,
    /// ... or the torso tilts (roll or pitch) beyond this, rad.
    pub fall_tilt: f64,
    /// Joint angles the robot starts in, rad, [`cb_shm_types::JOINT_NAMES`] order.
    pub initial_posture: [f64; N_JOINTS],
    /// Gravity, m/s² (downwards).
    pub gravity: f64,
    /// Continuous collision detection. Off: nothing on the robot moves its own size in 1 ms.
    pub ccd: bool,
    /// Random pushes on the torso after every reset (a disturbance; `None`: none).
    pub pushes: Option<Pushes>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            solver_iterations: 1,
            friction: 1.0,
            armature: 0.05,
            joint_damping: 2.0,
            fall_height: 0.55,
            fall_tilt: 0.7,
            initial_posture: REST_POSTURE,
            gravity: 9.81,
            ccd: false,
            pushes: None,
        }
    }
}

/// The rest posture: knees bent 0.4 rad with the feet flat (hip −0.2, knee +0.4, ankle −0.2
/// rad; chosen here, see the servo's `θ^res`).
pub const REST_POSTURE: [f64; N_JOINTS] = [0.0, -0.2, 0.4, -0.2, 0.0, 0.0, -0.2, 0.4, -0.2, 0.0];

impl SimConfig {
    /// Sets the solver iterations.
    pub fn with_solver_iterations(mut self, n: usize) -> Self {
        self.solver_iterations = n.max(1);
        self
    }
    /// Sets the friction coefficient.
    pub fn with_friction(mut self, mu: f64) -> Self {
        self.friction = mu;
        self
    }
    /// Sets the initial posture.
    pub fn with_initial_posture(mut self, q: [f64; N_JOINTS]) -> Self {
        self.initial_posture = q;
        self
    }
    /// Pushes the torso after every reset ([`Pushes`]).
    pub fn with_pushes(mut self, pushes: Pushes) -> Self {
        self.pushes = Some(pushes);
        self
    }
}

/// Errors building or stepping the simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The model is bad.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// rapier did not build the multibody the model describes.
    #[error("the model did not build into one multibody: {0}")]
    Build(String),
    /// The pushes asked for cannot be followed.
    #[error(transparent)]
    Pushes(#[from] crate::disturbance::PushesError),
}

#[derive(Debug, Clone, Copy)]
struct JointRef {
    child: RigidBodyHandle,
    parent: RigidBodyHandle,
    /// Joint axis in the child body's frame.
    axis: Vector,
    /// Index of this joint's DoF in the multibody's generalised coordinates.
    dof: usize,
    link_id: usize,
}

/// Largest reset perturbation a control request may ask for, rad (chosen here: beyond it
/// the robot starts out falling).
pub const MAX_RESET_PERTURBATION: f64 = 0.2;

/// Stiffness of the passive hold ([`Sim::hold_torque`]), N·m/rad (chosen here).
pub const HOLD_KP: f64 = 2000.0;
/// Damping of the passive hold, N·m·s/rad (chosen here).
pub const HOLD_KD: f64 = 50.0;

/// The simulated robot and its floor.
pub struct Sim {
    model: Model,
    cfg: SimConfig,
    world: PhysicsWorld,
    ground: ColliderHandle,
    base: RigidBodyHandle,
    multibody: MultibodyIndex,
    joints: [JointRef; N_JOINTS],
    feet: [ColliderHandle; 2],
    bodies: Vec<RigidBodyHandle>,
    tick: u64,
    torque: [f64; N_JOINTS],
    rejected: u64,
    reset_count: u32,
    fallen: bool,
    last: SensorState,
    total_mass: f64,
    /// This reset's pushes ([`SimConfig::pushes`]), and whether one acts now.
    pushes: Option<PushSchedule>,
    pushing: bool,
}

/// Intrinsic Z-Y-X (yaw-pitch-roll) angles of `q`: returns (roll, pitch, yaw).
fn rpy_of(q: Rotation) -> [f64; 3] {
    let (yaw, pitch, roll) = q.to_euler(glamx::EulerRot::ZYX);
    [roll as f64, pitch as f64, yaw as f64]
}

/// d/dt of (roll, pitch, yaw) from the world-frame angular velocity `w`.
fn rpy_rates(rpy: [f64; 3], w: [f64; 3]) -> [f64; 3] {
    let (r, p, y) = (rpy[0], rpy[1], rpy[2]);
    // Body rates from world rates: w_b = R^T w.
    let (cr, sr, cp, sp, cy, sy) = (r.cos(), r.sin(), p.cos(), p.sin(), y.cos(), y.sin());
    // R = Rz(y) Ry(p) Rx(r); rows of R^T are the columns of R.
    let r00 = cy * cp;
    let r10 = sy * cp;
    let r20 = -sp;
    let r01 = cy * sp * sr - sy * cr;
    let r11 = sy * sp * sr + cy * cr;
    let r21 = cp * sr;
    let r02 = cy * sp * cr + sy * sr;
    let r12 = sy * sp * cr - cy * sr;
    let r22 = cp * cr;
    let wb = [
        r00 * w[0] + r10 * w[1] + r20 * w[2],
        r01 * w[0] + r11 * w[1] + r21 * w[2],
        r02 * w[0] + r12 * w[1] + r22 * w[2],
    ];
    // Euler-rate kinematics for ZYX.
    let cp_safe = if cp.abs() < 1e-6 {
        1e-6f64.copysign(cp)
    } else {
        cp
    };
    let rdot = wb[0] + (sr * wb[1] + cr * wb[2]) * sp / cp_safe;
    let pdot = cr * wb[1] - sr * wb[2];
    let ydot = (sr * wb[1] + cr * wb[2]) / cp_safe;
    [rdot, pdot, ydot]
}

fn v3(v: Vector) -> [f64; 3] {
    [v.x as f64, v.y as f64, v.z as f64]
}

impl Sim {
    /// Builds the simulation of `model` with `cfg`, at rest, unperturbed (its pushes, if any,
    /// seeded 0 until the first reset).
    pub fn new(model: Model, cfg: SimConfig) -> Result<Self, SimError> {
        let total_mass = model.total_mass();
        let mut sim = Self::build(model, cfg, [0.0; N_JOINTS], 0)?;
        sim.total_mass = total_mass;
        Ok(sim)
    }

    /// The default model with the default configuration.
    pub fn default_robot() -> Result<Self, SimError> {
        Self::new(
            Model::parse(crate::model::DEFAULT_URDF, "cb_biped.urdf")?,
            SimConfig::default(),
        )
    }

    /// `push_seed` seeds the pushes of [`SimConfig::pushes`] (the reset's seed).
    fn build(
        model: Model,
        cfg: SimConfig,
        offsets: [f64; N_JOINTS],
        push_seed: u64,
    ) -> Result<Self, SimError> {
        if let Some(p) = &cfg.pushes {
            p.validate()?;
        }
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -cfg.gravity as Real);
        world.integration_parameters.dt = cfg.dt as Real;
        world.integration_parameters.num_solver_iterations = cfg.solver_iterations.max(1);
        if !cfg.ccd {
            world.integration_parameters.max_ccd_substeps = 0;
        }

        let ground = world.colliders.insert(
            ColliderBuilder::cuboid(50.0, 50.0, 0.5)
                .translation(Vector::new(0.0, 0.0, -0.5))
                .friction(cfg.friction as Real)
                .build(),
        );

        let options = UrdfLoaderOptions {
            create_colliders_from_collision_shapes: true,
            create_colliders_from_visual_shapes: false,
            apply_imported_mass_props: true,
            enable_joint_collisions: false,
            make_roots_fixed: false,
            collider_blueprint: ColliderBuilder::default()
                .density(0.0)
                .friction(cfg.friction as Real),
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            ..Default::default()
        };
        let urdf_robot = UrdfRobot::from_robot(&model.robot, options, std::path::Path::new("."));
        // Names of the rapier links and joints, from the URDF indices they came from.
        let link_names: Vec<String> = urdf_robot
            .links
            .iter()
            .map(|l| model.robot.links[l.urdf_link_index].name.clone())
            .collect();
        let joint_info: Vec<(String, Vector)> = urdf_robot
            .joints
            .iter()
            .map(|j| {
                let uj = &model.robot.joints[j.urdf_joint_index];
                let a = uj.axis.xyz.0;
                (
                    uj.name.clone(),
                    Vector::new(a[0] as Real, a[1] as Real, a[2] as Real),
                )
            })
            .collect();
        let handles = urdf_robot.insert_using_multibody_joints(
            &mut world.bodies,
            &mut world.colliders,
            &mut world.multibody_joints,
            UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
        );
        let find_link = |name: &str| -> Result<usize, SimError> {
            link_names
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| SimError::Build(format!("link `{name}` was not built")))
        };
        let base = handles.links[find_link(BASE_LINK)?].body;
        let mut feet = [ground; 2];
        for (k, name) in FOOT_LINKS.iter().enumerate() {
            let l = &handles.links[find_link(name)?];
            feet[k] = l
                .colliders
                .first()
                .ok_or_else(|| SimError::Build(format!("link `{name}` has no collision box")))?
                .handle;
        }
        let link = world
            .multibody_joints
            .rigid_body_link(base)
            .copied()
            .ok_or_else(|| SimError::Build("the torso is not in a multibody".into()))?;
        let mb_index = link.multibody;
        let mut joints = [JointRef {
            child: base,
            parent: base,
            axis: Vector::X,
            dof: 0,
            link_id: 0,
        }; N_JOINTS];
        for (i, name) in cb_shm_types::JOINT_NAMES.iter().enumerate() {
            let k = joint_info
                .iter()
                .position(|(n, _)| n == name)
                .ok_or_else(|| SimError::Build(format!("joint `{name}` was not built")))?;
            let hj = &handles.joints[k];
            let child_link = world
                .multibody_joints
                .rigid_body_link(hj.link2)
                .copied()
                .ok_or_else(|| {
                    SimError::Build(format!("joint `{name}` is not a multibody joint"))
                })?;
            if child_link.multibody != mb_index {
                return Err(SimError::Build(format!(
                    "joint `{name}` is in another multibody"
                )));
            }
            let mb = world
                .multibody_joints
                .get_multibody(mb_index)
                .ok_or_else(|| SimError::Build("no multibody".into()))?;
            let ml = mb
                .link(child_link.id)
                .ok_or_else(|| SimError::Build(format!("joint `{name}` has no link")))?;
            joints[i] = JointRef {
                child: hj.link2,
                parent: hj.link1,
                axis: joint_info[k].1,
                dof: ml.assembly_id(),
                link_id: child_link.id,
            };
        }
        let bodies: Vec<RigidBodyHandle> = handles.links.iter().map(|l| l.body).collect();

        // Actuator model, initial posture and floor clearance.
        {
            let mb = world
                .multibody_joints
                .get_multibody_mut(mb_index)
                .ok_or_else(|| SimError::Build("no multibody".into()))?;
            let ndofs = mb.ndofs();
            mb.damping_mut().fill(0.0);
            let mut disp: Vec<Real> = vec![0.0; ndofs];
            for (i, j) in joints.iter().enumerate() {
                mb.damping_mut()[j.dof] = cfg.joint_damping as Real;
                mb.armature_mut()[j.dof] = cfg.armature as Real;
                disp[j.dof] = (cfg.initial_posture[i] + offsets[i]) as Real;
            }
            mb.apply_displacements(&disp);
            mb.forward_kinematics(&world.bodies, true);
            mb.update_rigid_bodies(&mut world.bodies, true);
        }
        // Lowest sole corner, then lift the robot so the soles rest 0.5 mm above the floor.
        let mut min_z = f32::INFINITY;
        for &f in &feet {
            let co = &world.colliders[f];
            let parent = co
                .parent()
                .ok_or_else(|| SimError::Build("foot collider has no body".into()))?;
            let pose = *world.bodies[parent].position()
                * *co.position_wrt_parent().unwrap_or(&Pose::IDENTITY);
            let he = co
                .shape()
                .as_cuboid()
                .ok_or_else(|| SimError::Build("feet must be boxes".into()))?
                .half_extents;
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        let p = pose * Vector::new(sx * he.x, sy * he.y, sz * he.z);
                        min_z = min_z.min(p.z);
                    }
                }
            }
        }
        {
            let lift = 0.0005 - min_z;
            let rb = &mut world.bodies[base];
            let mut pos = *rb.position();
            pos.translation.z += lift;
            rb.set_position(pos, true);
            let mb = world
                .multibody_joints
                .get_multibody_mut(mb_index)
                .ok_or_else(|| SimError::Build("no multibody".into()))?;
            mb.forward_kinematics(&world.bodies, true);
            mb.update_rigid_bodies(&mut world.bodies, true);
        }
        let total_mass = model.total_mass();
        let pushes = cfg.pushes.map(|p| PushSchedule::new(p, push_seed, cfg.dt));
        let mut sim = Self {
            model,
            cfg,
            world,
            ground,
            base,
            multibody: mb_index,
            joints,
            feet,
            bodies,
            tick: 0,
            torque: [0.0; N_JOINTS],
            rejected: 0,
            reset_count: 0,
            fallen: false,
            last: SensorState::default(),
            total_mass,
            pushes,
            pushing: false,
        };
        sim.last = sim.sense();
        Ok(sim)
    }

    /// Resets to the initial posture, each joint offset by a normal deviate of standard
    /// deviation `perturbation` rad drawn from `seed` (0 rad: exactly the rest posture).
    /// Rebuilds the world, so a reset run is bit-identical to a fresh one.
    pub fn reset(&mut self, perturbation: f64, seed: u64) -> Result<SensorState, SimError> {
        let mut fresh = Self::reset_world(&self.model, &self.cfg, perturbation, seed)?;
        fresh.adopt_counters(self);
        *self = fresh;
        Ok(self.last)
    }

    /// The world a reset with `perturbation` and `seed` starts (see [`reset`](Self::reset)),
    /// built apart from any running simulation: a helper thread can build it while the
    /// realtime loop steps the old one, which then takes it over with
    /// [`adopt_counters`](Self::adopt_counters).
    pub fn reset_world(
        model: &Model,
        cfg: &SimConfig,
        perturbation: f64,
        seed: u64,
    ) -> Result<Self, SimError> {
        let mut offsets = [0.0; N_JOINTS];
        if perturbation > 0.0 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            for o in offsets.iter_mut() {
                // Box-Muller from two uniforms: deterministic across platforms.
                let u1: f64 = rng.gen_range(1e-12..1.0);
                let u2: f64 = rng.gen_range(0.0..1.0);
                *o = perturbation
                    * (-2.0 * u1.ln()).sqrt()
                    * (2.0 * std::f64::consts::PI * u2).cos();
            }
        }
        Self::build(model.clone(), cfg.clone(), offsets, seed)
    }

    /// Takes over `old`'s counters as its reset: rejected commands, and one reset more.
    /// Cheap (no allocation): the realtime swap of a world built by [`reset_world`](Self::reset_world).
    pub fn adopt_counters(&mut self, old: &Sim) {
        self.rejected = old.rejected;
        self.reset_count = old.reset_count + 1;
        self.last = self.sense();
    }

    /// The reset a control request asks for, as (perturbation clamped to
    /// 0..[`MAX_RESET_PERTURBATION`] rad, a non-finite one taken as 0; seed); `None` for
    /// anything else.
    pub fn reset_request(c: &SimControl) -> Option<(f64, u64)> {
        if c.command != sim_command::RESET {
            return None;
        }
        let p = if c.perturbation.is_finite() {
            c.perturbation.clamp(0.0, MAX_RESET_PERTURBATION)
        } else {
            0.0
        };
        Some((p, u64::from(c.seed)))
    }

    /// A copy of this simulation's counters (resets, rejected commands) on a world rebuilt at
    /// rest: the copy equals the original once a [`reset`](Self::reset) has rebuilt both, and
    /// not before. `cb experiment` forks a group where its learner has just asked for a reset,
    /// so the fork goes on exactly as the original would.
    pub fn fork_for_reset(&self) -> Result<Self, SimError> {
        let mut fresh = Self::build(self.model.clone(), self.cfg.clone(), [0.0; N_JOINTS], 0)?;
        fresh.rejected = self.rejected;
        fresh.reset_count = self.reset_count;
        fresh.total_mass = self.total_mass;
        fresh.last = self.last;
        fresh.tick = self.tick;
        Ok(fresh)
    }

    /// Carries out a control request: a reset (its perturbation clamped to 0..0.2 rad, a
    /// non-finite one taken as 0) returns the new state; anything else is ignored (`None`).
    pub fn apply_control(&mut self, c: &SimControl) -> Result<Option<SensorState>, SimError> {
        match Self::reset_request(c) {
            Some((p, seed)) => Ok(Some(self.reset(p, seed)?)),
            None => Ok(None),
        }
    }

    /// The simulation a process runs: the URDF at `model` (or the embedded CB), the default
    /// settings with `iterations` solver iterations and `pushes` if given, started with joint offsets of
    /// standard deviation `perturbation` rad (seeded) if positive.
    pub fn load(
        model: Option<&std::path::Path>,
        iterations: Option<usize>,
        pushes: Option<Pushes>,
        perturbation: f64,
        seed: u64,
    ) -> Result<Self, SimError> {
        let model = match model {
            Some(p) => Model::load(p)?,
            None => Model::parse(
                crate::model::DEFAULT_URDF,
                "assets/cb_biped.urdf (embedded)",
            )?,
        };
        let mut cfg = SimConfig::default();
        if let Some(n) = iterations {
            cfg = cfg.with_solver_iterations(n);
        }
        if let Some(p) = pushes {
            cfg = cfg.with_pushes(p);
        }
        let mut sim = Self::new(model, cfg)?;
        if perturbation > 0.0 {
            sim.reset(perturbation, seed)?;
        }
        Ok(sim)
    }

    /// Applies `torque` (N·m, clamped to the URDF effort limits) for one step and returns the
    /// sensor state after it. A command with a non-finite entry is rejected whole and counted;
    /// the last valid torques apply instead.
    pub fn step(&mut self, torque: &[f64; N_JOINTS]) -> SensorState {
        if torque.iter().all(|t| t.is_finite()) {
            for (i, t) in torque.iter().enumerate() {
                let e = self.model.limits[i].effort;
                self.torque[i] = t.clamp(-e, e);
            }
        } else {
            self.rejected += 1;
        }
        for &b in &self.bodies {
            if let Some(rb) = self.world.bodies.get_mut(b) {
                rb.reset_torques(false);
            }
        }
        for (i, j) in self.joints.iter().enumerate() {
            let rot = *self.world.bodies[j.child].rotation();
            let tau = rot * j.axis * self.torque[i] as Real;
            self.world.bodies[j.child].add_torque(tau, false);
            self.world.bodies[j.parent].add_torque(-tau, false);
        }
        let push = self.pushes.as_mut().and_then(|p| p.force(self.tick));
        match push {
            Some(f) => {
                self.push(f);
                self.pushing = true;
            }
            None if self.pushing => {
                self.clear_push();
                self.pushing = false;
            }
            None => {}
        }
        self.world.step();
        self.tick += 1;
        self.last = self.sense();
        // A fallen robot stays fallen until a reset.
        self.fallen |= self.last.flags & sensor_flags::FALLEN != 0;
        self.last
    }

    /// Torques of the passive hold, N·m: a stiff PD to the initial posture from state `s`
    /// ([`HOLD_KP`], [`HOLD_KD`]), what a parked hydraulic robot's locked valves do. The sim and
    /// the robot emulator apply it when no command comes.
    pub fn hold_torque(&self, s: &SensorState) -> [f64; N_JOINTS] {
        let q0 = self.cfg.initial_posture;
        let mut t = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            t[i] = HOLD_KP * (q0[i] - s.joint_pos[i]) - HOLD_KD * s.joint_vel[i];
        }
        t
    }

    /// Damping torques, N·m (τ = −kd·θ̇ from state `s`), for an e-stop.
    pub fn damping_torque(s: &SensorState, kd: f64) -> [f64; N_JOINTS] {
        let mut t = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            t[i] = -kd * s.joint_vel[i];
        }
        t
    }

    /// The sensor state now (without stepping).
    pub fn state(&self) -> SensorState {
        self.last
    }

    /// Pushes started since the last reset ([`SimConfig::pushes`]).
    pub fn pushes_so_far(&self) -> u64 {
        self.pushes.as_ref().map_or(0, PushSchedule::count)
    }

    /// Ticks stepped since the last reset.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Total mass, kg.
    pub fn total_mass(&self) -> f64 {
        self.total_mass
    }

    /// Commands rejected so far.
    pub fn rejected_commands(&self) -> u64 {
        self.rejected
    }

    /// Applies an external force (N, world frame) at the torso's centre of mass for the next
    /// step only (a push).
    pub fn push(&mut self, force: [f64; 3]) {
        let f = Vector::new(force[0] as Real, force[1] as Real, force[2] as Real);
        self.world.bodies[self.base].reset_forces(false);
        self.world.bodies[self.base].add_force(f, true);
    }

    /// Clears a push.
    pub fn clear_push(&mut self) {
        self.world.bodies[self.base].reset_forces(false);
    }

    /// Height of the robot's highest collision box above the floor, m (the model's height).
    pub fn top_height(&self) -> f64 {
        let mut top = f32::NEG_INFINITY;
        for (_, co) in self.world.colliders.iter() {
            if co.parent().is_some() {
                let aabb = co.compute_aabb();
                top = top.max(aabb.maxs.z);
            }
        }
        top as f64
    }

    fn sense(&self) -> SensorState {
        let mut s = SensorState::default();
        s.time_s = self.tick as f64 * self.cfg.dt;
        s.header.tick = self.tick;
        let mb = self.world.multibody_joints.get_multibody(self.multibody);
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(mb) = mb {
                if let Some(link) = mb.link(j.link_id) {
                    s.joint_pos[i] = link.joint().coords()[3] as f64;
                    s.joint_vel[i] = mb.joint_velocity(link)[0] as f64;
                }
            }
            s.joint_torque[i] = self.torque[i];
        }
        let rb = &self.world.bodies[self.base];
        let rpy = rpy_of(*rb.rotation());
        let w = v3(rb.angvel());
        s.base_rpy = rpy;
        s.base_ang_vel = w;
        s.base_rpy_rate = rpy_rates(rpy, w);
        s.base_pos = v3(rb.translation());
        s.base_lin_vel = v3(rb.linvel());
        // Centre of mass.
        let (mut m, mut c, mut cv) = (0.0f64, [0.0f64; 3], [0.0f64; 3]);
        for &b in &self.bodies {
            let body = &self.world.bodies[b];
            let bm = body.mass() as f64;
            let com = body.center_of_mass();
            let vel = body.velocity_at_point(com);
            m += bm;
            for k in 0..3 {
                c[k] += bm * com[k] as f64;
                cv[k] += bm * vel[k] as f64;
            }
        }
        if m > 0.0 {
            for k in 0..3 {
                c[k] /= m;
                cv[k] /= m;
            }
        }
        s.com = c;
        s.com_vel = cv;
        // Contacts: per foot, normal force from the manifold impulses and the COP from the
        // manifold contact points (not the solver anchors).
        let inv_dt = 1.0 / self.cfg.dt;
        let (mut ftot, mut cop) = (0.0, [0.0; 2]);
        for (k, &foot) in self.feet.iter().enumerate() {
            let (mut fz, mut px, mut py) = (0.0f64, 0.0f64, 0.0f64);
            if let Some(pair) = self.world.narrow_phase.contact_pair(self.ground, foot) {
                if let PairContacts::Rigid(rc) = &pair.contacts {
                    let ground_is_1 = pair.collider1 == self.ground;
                    let c1 = &self.world.colliders[pair.collider1];
                    for man in rc.solver_manifolds() {
                        for pt in &man.points {
                            let f = pt.data.impulse as f64 * inv_dt;
                            if f <= 0.0 {
                                continue;
                            }
                            let wp = if ground_is_1 {
                                *c1.position() * pt.local_p1
                            } else {
                                *self.world.colliders[pair.collider2].position() * pt.local_p2
                            };
                            fz += f;
                            px += f * wp.x as f64;
                            py += f * wp.y as f64;
                        }
                    }
                }
            }
            s.foot_force[k] = fz;
            if fz > 1e-9 {
                s.foot_cop[k] = [px / fz, py / fz];
            }
            ftot += fz;
            cop[0] += px;
            cop[1] += py;
        }
        if ftot > 1e-9 {
            s.cop = [cop[0] / ftot, cop[1] / ftot];
        } else {
            s.cop = [c[0], c[1]];
        }
        let fallen = self.fallen
            || s.base_pos[2] < self.cfg.fall_height
            || rpy[0].abs() > self.cfg.fall_tilt
            || rpy[1].abs() > self.cfg.fall_tilt;
        s.flags = sensor_flags::GROUND_TRUTH
            | if fallen { sensor_flags::FALLEN } else { 0 }
            | if self.pushing {
                sensor_flags::PUSHED
            } else {
                0
            };
        s.reset_count = self.reset_count;
        s.rejected_commands = self.rejected;
        s
    }
}
