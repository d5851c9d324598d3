//! The Bittle locomotion environment: 8 joint targets in, 17 IMU-derived values and the
//! paper's reward out, at 50 Hz over 200 Hz physics.

use std::sync::Arc;

use rapier3d::math::{Pose, Rot3, Vec3};

use crate::error::SimError;
use crate::imu::{Imu, ImuConfig, ImuReading, ImuVelocity};
use crate::legs::Legs;
use crate::physics::{Physics, PhysicsConfig};
use crate::randomization::{EpisodeParams, RandomizationConfig};
use crate::reward::{RewardConfig, StepTerms};
use crate::rng::Rng;
use crate::robot::{RobotModel, Shape};
use crate::servo::ServoConfig;
use dt_runtime::{EstimatorConfig, VelocityEstimator};

pub use crate::legs::{BITTLE_FEET, BITTLE_JOINTS};
pub use dt_runtime::{make_state, Action, State, ACTION_DIM, STATE_DIM};

/// The "balance" stance: all eight joints at +30°.
pub const BALANCE_POSE: Action = [std::f32::consts::FRAC_PI_6; ACTION_DIM];

/// When an episode ends early because the robot fell.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct TerminationConfig {
    /// Largest tilt of the body's up axis from vertical (rad). Default 1.0 (57°).
    pub max_tilt: f32,
    /// Lowest height of the body origin (the hip axes) above the floor (m). Default 0.04,
    /// less than half the 0.087 m stance height.
    pub min_height: f32,
    /// End the episode when the body itself touches the floor. Default true.
    pub body_contact: bool,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        Self {
            max_tilt: 1.0,
            min_height: 0.04,
            body_contact: true,
        }
    }
}

/// Everything that defines the environment.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct EnvConfig {
    /// Physics integration and contacts.
    pub physics: PhysicsConfig,
    /// The servos on all 8 joints. Default: the paper preset.
    pub servo: ServoConfig,
    /// IMU noise and bias.
    pub imu: ImuConfig,
    /// Reward coefficients.
    pub reward: RewardConfig,
    /// Per-episode randomisation.
    pub randomization: RandomizationConfig,
    /// Fall detection.
    pub termination: TerminationConfig,
    /// Physics steps per control step. Default 4 (200 Hz physics, 50 Hz control).
    pub substeps: usize,
    /// Episode time limit in control steps. Default 1000 (20 s).
    pub max_steps: usize,
    /// Joint positions at reset, before any offset (rad). Default [`BALANCE_POSE`].
    pub initial_pose: Action,
    /// Height of the lowest toe above the floor at reset (m). Default 0.0005.
    pub drop_height: f32,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            physics: PhysicsConfig::default(),
            servo: ServoConfig::paper(),
            imu: ImuConfig::default(),
            reward: RewardConfig::default(),
            randomization: RandomizationConfig::default(),
            termination: TerminationConfig::default(),
            substeps: 4,
            max_steps: 1000,
            initial_pose: BALANCE_POSE,
            drop_height: 0.0005,
        }
    }
}

impl EnvConfig {
    /// The same configuration with episodes of at most `max_steps` control steps.
    pub fn with_max_steps(self, max_steps: usize) -> Self {
        EnvConfig { max_steps, ..self }
    }

    /// No noise, no randomisation: for tests and for looking at a gait as it is.
    pub fn deterministic() -> Self {
        Self {
            imu: ImuConfig::ideal(),
            randomization: RandomizationConfig::none(),
            ..Self::default()
        }
    }

    /// Control period (s).
    pub fn control_dt(&self) -> f32 {
        self.physics.dt * self.substeps as f32
    }

    /// Checks every setting.
    pub fn validate(&self) -> Result<(), SimError> {
        self.servo.validate()?;
        self.randomization.validate()?;
        let p = &self.physics;
        if !(p.dt.is_finite() && p.dt > 0.0 && p.dt <= 0.05) {
            return Err(SimError::Config(format!(
                "physics dt must be in (0, 0.05] s, got {}",
                p.dt
            )));
        }
        if p.solver_iterations == 0 || self.substeps == 0 || self.max_steps == 0 {
            return Err(SimError::Config(
                "solver_iterations, substeps and max_steps must be at least 1".into(),
            ));
        }
        if self.initial_pose.iter().any(|q| !q.is_finite()) {
            return Err(SimError::Config("initial_pose must be finite".into()));
        }
        Ok(())
    }
}

/// What the environment reports besides the observation: the ground truth, for logging,
/// evaluation and tests (a policy must not read it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// Episode time (s).
    pub time: f32,
    /// Control steps taken.
    pub step: usize,
    /// World position of the body frame (m).
    pub base_position: [f32; 3],
    /// World orientation of the body frame, quaternion `[x, y, z, w]`.
    pub base_orientation: [f32; 4],
    /// World linear velocity of the body frame origin (m/s).
    pub base_linear_velocity: [f32; 3],
    /// World angular velocity (rad/s).
    pub base_angular_velocity: [f32; 3],
    /// Joint positions (rad), OpenCat order.
    pub joint_positions: Action,
    /// Joint velocities (rad/s).
    pub joint_velocities: Action,
    /// The targets the servos were given: action plus offsets and noise, clamped to the limits.
    pub applied_action: Action,
    /// Toe on the floor, legs LF, RF, RB, LB.
    pub foot_contacts: [bool; 4],
    /// The exact IMU reading (no noise, no bias).
    pub imu_truth: ImuReading,
    /// A push acted during this step.
    pub pushed: bool,
    /// The robot fell (tilt, height or body contact).
    pub fell: bool,
    /// The time limit was reached.
    pub truncated: bool,
}

/// The result of one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The state after the action.
    pub observation: State,
    /// The step's reward.
    pub reward: f32,
    /// Its terms before the clip.
    pub terms: StepTerms,
    /// The episode is over (fell or time limit).
    pub done: bool,
    /// Ground truth.
    pub info: StepInfo,
}

/// One robot in one world, reset for every episode.
pub struct Env {
    model: Arc<RobotModel>,
    config: EnvConfig,
    /// Model joint index of each action entry.
    joint_map: [usize; ACTION_DIM],
    /// (body, collider) of each toe sphere.
    toes: [(usize, usize); 4],
    toe_offsets: [Vec3; 4],
    toe_radius: f32,
    /// Joint limits per action entry.
    limits: [[f32; 2]; ACTION_DIM],
    physics: Physics,
    params: EpisodeParams,
    imu: Imu,
    /// The on-board velocity estimator (used for the state when `config.imu.velocity` is
    /// [`ImuVelocity::Estimated`]).
    estimator: VelocityEstimator,
    noise: Rng,
    step: usize,
    previous_action: Action,
    /// The yaw turned since the episode began, the gyro's reading integrated (rad): the
    /// forward reward's starting heading.
    heading: f32,
    observation: State,
    info: StepInfo,
    done: bool,
    /// Time driven by [`Env::drive_servos`] since the reset (s).
    servo_time: f64,
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("robot", &self.model.name)
            .field("seed", &self.params.seed)
            .field("step", &self.step)
            .finish_non_exhaustive()
    }
}

impl Env {
    /// The bundled Bittle with `config`, reset with seed 0.
    pub fn bittle(config: EnvConfig) -> Result<Self, SimError> {
        Self::new(Arc::new(RobotModel::bittle()), config)
    }

    /// An environment for `model`, which must have the Bittle joints and feet by name.
    pub fn new(model: Arc<RobotModel>, config: EnvConfig) -> Result<Self, SimError> {
        config.validate()?;
        let (joint_map, limits) = joints_of(&model)?;
        let Toes {
            toes,
            offsets: toe_offsets,
            radius: toe_radius,
        } = toes_of(&model)?;
        let estimator = estimator_for(&model, &config)?;
        let params = config
            .randomization
            .sample(0, config.control_dt(), config.max_steps);
        let physics = build_physics(
            &model,
            &config,
            &joint_map,
            &toe_offsets,
            toe_radius,
            &params,
        );
        let mut env = Self {
            imu: Imu::new(config.imu, 1.0, 0.0, &mut Rng::new(0, 2)),
            estimator,
            noise: Rng::new(0, 3),
            model,
            config,
            joint_map,
            toes,
            toe_offsets,
            toe_radius,
            limits,
            physics,
            params,
            step: 0,
            previous_action: BALANCE_POSE,
            heading: 0.0,
            observation: [0.0; STATE_DIM],
            info: StepInfo::default(),
            done: false,
            servo_time: 0.0,
        };
        env.reset(0);
        Ok(env)
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The robot.
    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }

    /// What this episode drew.
    pub fn episode(&self) -> &EpisodeParams {
        &self.params
    }

    /// Ground truth after the last reset or step.
    pub fn info(&self) -> &StepInfo {
        &self.info
    }

    /// Starts a new episode drawn from `seed` and returns its first observation. The world is
    /// rebuilt (about 50 µs), so nothing of the previous episode carries over.
    pub fn reset(&mut self, seed: u64) -> State {
        let c = &self.config;
        self.params = c.randomization.sample(seed, c.control_dt(), c.max_steps);
        self.physics = build_physics(
            &self.model,
            c,
            &self.joint_map,
            &self.toe_offsets,
            self.toe_radius,
            &self.params,
        );
        self.imu = Imu::new(
            c.imu,
            self.params.noise_scale,
            c.randomization.bias_scale,
            &mut Rng::new(seed, 2),
        );
        self.noise = Rng::new(seed, 3);
        self.step = 0;
        self.done = false;
        self.servo_time = 0.0;
        self.previous_action = c.initial_pose;
        self.heading = 0.0;
        let truth = self.imu_truth(Vec3::ZERO);
        let reading = self.imu.read(&truth, &mut self.noise);
        // A refused reading (NaN from a broken model) also reaches the observation, where
        // every policy refuses it; the estimator itself never takes it in.
        let _ = self
            .estimator
            .reset(reading.acceleration, &self.previous_action);
        let initial = self.previous_action;
        self.observation = self.make_observation(&initial, &reading);
        self.info = self.make_info(truth, c.initial_pose, false);
        self.observation
    }

    /// Applies `action` for one control step.
    pub fn step(&mut self, action: &Action) -> Result<Step, SimError> {
        if self.done {
            return Err(SimError::EpisodeOver);
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(SimError::NonFiniteAction { index, value });
        }
        let c = &self.config;
        let noise_std = c.randomization.action_noise_std * self.params.noise_scale;
        let mut applied = [0.0; ACTION_DIM];
        for i in 0..ACTION_DIM {
            let target = action[i] + self.params.joint_offsets[i] + self.noise.normal(noise_std);
            applied[i] = target.clamp(self.limits[i][0], self.limits[i][1]);
        }
        for (i, &j) in self.joint_map.iter().enumerate() {
            self.physics.set_target(j, applied[i]);
        }

        let pushed = self
            .params
            .pushes
            .iter()
            .find(|p| (p.start_step..p.start_step + p.steps).contains(&self.step))
            .map(|p| Vec3::from(p.force));
        self.physics.set_push(pushed);
        let (v_before, _) = self.physics.body_velocity(0);
        let turned_from = self.physics.body_pose(0).rotation;
        for _ in 0..c.substeps {
            self.physics.step();
        }
        self.step += 1;
        if !self.physics.is_finite() {
            self.done = true;
            return Err(SimError::NonFiniteState {
                time: self.step as f32 * c.control_dt(),
                seed: self.params.seed,
            });
        }
        let (v_after, _) = self.physics.body_velocity(0);
        let acceleration = (v_after - v_before) / c.control_dt();
        let truth = self.imu_truth(acceleration);
        let reading = self.imu.read(&truth, &mut self.noise);
        self.heading += reading.angular_velocity[2] * c.control_dt();
        let terms = c
            .reward
            .terms(&reading, action, &self.previous_action, self.heading);
        let reward = c.reward.total(&terms);
        self.previous_action = *action;
        // The estimator gets the gyro averaged over the step (the rotation over it), with the
        // reading's noise and bias, as firmware integrating its IMU would.
        let mut turned = turned_from.inverse() * self.physics.body_pose(0).rotation;
        if turned.w < 0.0 {
            // The same rotation; the short way round.
            turned = -turned;
        }
        let mean_rate = turned.to_scaled_axis() / c.control_dt();
        let gyro = [0, 1, 2]
            .map(|i| mean_rate[i] + reading.angular_velocity[i] - truth.angular_velocity[i]);
        self.estimator.update(gyro, reading.acceleration, action);
        self.observation = self.make_observation(action, &reading);
        self.info = self.make_info(truth, applied, pushed.is_some());
        self.info.fell = self.fell();
        self.info.truncated = !self.info.fell && self.step >= c.max_steps;
        self.done = self.info.fell || self.info.truncated;
        Ok(Step {
            observation: self.observation,
            reward,
            terms,
            done: self.done,
            info: self.info,
        })
    }

    /// Holds the servo targets `targets` (rad, OpenCat order; the episode's joint offsets are
    /// added and the joint limits applied, but no action noise) for `physics_steps` physics
    /// steps, outside the policy loop: no control step is counted, no reward earned, no push
    /// applied, and a fall does not end anything. For a controller with its own clock, such as
    /// the robot emulator's firmware, which moves the joints every 8 ms. The ground truth
    /// ([`Env::info`]) is updated, with `time` counting the time driven this way.
    pub fn drive_servos(
        &mut self,
        targets: &Action,
        physics_steps: usize,
    ) -> Result<&StepInfo, SimError> {
        if let Some((index, &value)) = targets.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(SimError::NonFiniteAction { index, value });
        }
        let mut applied = [0.0; ACTION_DIM];
        for i in 0..ACTION_DIM {
            applied[i] = (targets[i] + self.params.joint_offsets[i])
                .clamp(self.limits[i][0], self.limits[i][1]);
        }
        for (i, &j) in self.joint_map.iter().enumerate() {
            self.physics.set_target(j, applied[i]);
        }
        self.physics.set_push(None);
        let (v_before, _) = self.physics.body_velocity(0);
        for _ in 0..physics_steps {
            self.physics.step();
        }
        let dt = self.config.physics.dt * physics_steps.max(1) as f32;
        self.servo_time += dt as f64;
        if !self.physics.is_finite() {
            return Err(SimError::NonFiniteState {
                time: self.servo_time as f32,
                seed: self.params.seed,
            });
        }
        let (v_after, _) = self.physics.body_velocity(0);
        let truth = self.imu_truth((v_after - v_before) / dt);
        self.info = self.make_info(truth, applied, false);
        self.info.time = self.servo_time as f32;
        self.info.fell = self.fell();
        Ok(&self.info)
    }

    /// The state: the previous action and the IMU, its velocity the estimator's when the
    /// configuration says so.
    fn make_observation(&self, previous_action: &Action, reading: &ImuReading) -> State {
        let mut seen = *reading;
        if self.config.imu.velocity == ImuVelocity::Estimated {
            seen.linear_velocity = self.estimator.velocity();
        }
        make_state(previous_action, &seen)
    }

    /// The on-board velocity estimate after the last reset or step (m/s, body frame), whatever
    /// the state's velocity is (for measuring the estimator against the truth).
    pub fn estimated_velocity(&self) -> [f32; 3] {
        self.estimator.velocity()
    }

    fn imu_truth(&self, acceleration: Vec3) -> ImuReading {
        let pose = self.physics.body_pose(0);
        let (v, w) = self.physics.body_velocity(0);
        crate::imu::exact_reading(
            pose.rotation,
            v,
            w,
            acceleration,
            self.config.physics.gravity,
        )
    }

    fn fell(&self) -> bool {
        let t = &self.config.termination;
        let pose = self.physics.body_pose(0);
        let up = pose.rotation * Vec3::Z;
        let tilt = up.z.clamp(-1.0, 1.0).acos();
        tilt > t.max_tilt
            || pose.translation.z < t.min_height
            || (t.body_contact && self.physics.body_touches_floor(0))
    }

    fn make_info(&self, imu_truth: ImuReading, applied: Action, pushed: bool) -> StepInfo {
        let pose = self.physics.body_pose(0);
        let (v, w) = self.physics.body_velocity(0);
        StepInfo {
            time: self.step as f32 * self.config.control_dt(),
            step: self.step,
            base_position: pose.translation.to_array(),
            base_orientation: pose.rotation.to_array(),
            base_linear_velocity: v.to_array(),
            base_angular_velocity: w.to_array(),
            joint_positions: self.joint_map.map(|j| self.physics.joint_position(j)),
            joint_velocities: self.joint_map.map(|j| self.physics.joint_velocity(j)),
            applied_action: applied,
            foot_contacts: self.toes.map(|(b, s)| self.physics.touches_floor(b, s)),
            imu_truth,
            pushed,
            fell: false,
            truncated: false,
        }
    }
}

/// The model's index of each Bittle joint, in our order, and its limits (rad; none: ±∞).
fn joints_of(
    model: &RobotModel,
) -> Result<([usize; ACTION_DIM], [[f32; 2]; ACTION_DIM]), SimError> {
    let mut joint_map = [0; ACTION_DIM];
    let mut limits = [[f32::NEG_INFINITY, f32::INFINITY]; ACTION_DIM];
    for (i, name) in BITTLE_JOINTS.iter().enumerate() {
        joint_map[i] = model
            .joint_index(name)
            .ok_or_else(|| SimError::MissingJoint(name.to_string()))?;
        if let Some(l) = model.joints[joint_map[i]].limits {
            limits[i] = l;
        }
    }
    Ok((joint_map, limits))
}

/// Each foot's toe: its body and ball shape, the ball's offset in the body, and its radius.
struct Toes {
    toes: [(usize, usize); 4],
    offsets: [Vec3; 4],
    radius: f32,
}

/// The toes of the model's four feet (each shank's ball shape).
fn toes_of(model: &RobotModel) -> Result<Toes, SimError> {
    let mut toes = [(0, 0); 4];
    let mut offsets = [Vec3::ZERO; 4];
    let mut radius = 0.0;
    for (i, foot) in BITTLE_FEET.iter().enumerate() {
        let body = model
            .body_of_link(foot)
            .ok_or_else(|| SimError::MissingFootLink(foot.to_string()))?;
        let (shape, r, offset) = model.bodies[body]
            .shapes
            .iter()
            .enumerate()
            .find_map(|(s, c)| match c.shape {
                Shape::Ball { radius } => Some((s, radius, c.pose.translation)),
                _ => None,
            })
            .ok_or_else(|| SimError::NoToe(foot.to_string()))?;
        toes[i] = (body, shape);
        offsets[i] = offset;
        radius = r;
    }
    Ok(Toes {
        toes,
        offsets,
        radius,
    })
}

/// The on-board velocity estimator for the model's legs (Bittle's when the model's cannot be
/// read and the state does not use it) at the control period.
fn estimator_for(model: &RobotModel, config: &EnvConfig) -> Result<VelocityEstimator, SimError> {
    let legs = Legs::of(model)?.geometry(model);
    let legs = match (config.imu.velocity, legs) {
        (_, Ok(legs)) => legs,
        (ImuVelocity::Ideal, Err(_)) => dt_runtime::LegGeometry::BITTLE,
        (ImuVelocity::Estimated, Err(e)) => return Err(e),
    };
    let settings = EstimatorConfig {
        dt: config.control_dt(),
        gravity: config.physics.gravity,
        ..EstimatorConfig::default()
    };
    VelocityEstimator::new(legs, settings).ok_or_else(|| {
        SimError::Config(format!(
            "the velocity estimator cannot run with a control period of {} s and \
             gravity {} m/s²",
            settings.dt, settings.gravity
        ))
    })
}

fn build_physics(
    model: &RobotModel,
    config: &EnvConfig,
    joint_map: &[usize; ACTION_DIM],
    toe_offsets: &[Vec3; 4],
    toe_radius: f32,
    params: &EpisodeParams,
) -> Physics {
    let mut q0 = vec![0.0; model.joints.len()];
    let mut servos = vec![None; model.joints.len()];
    for (i, &j) in joint_map.iter().enumerate() {
        q0[j] = config.initial_pose[i] + params.joint_offsets[i];
        servos[j] = Some(config.servo);
    }
    // Drop the robot so that its lowest toe starts just above the floor.
    let poses = model.body_poses(Pose::IDENTITY, &q0);
    let lowest = BITTLE_FEET
        .iter()
        .zip(toe_offsets)
        .filter_map(|(foot, offset)| Some((poses[model.body_of_link(foot)?] * *offset).z))
        .fold(f32::INFINITY, f32::min);
    let height = -lowest + toe_radius + config.drop_height;
    let root = Pose::from_parts(
        Vec3::new(params.position[0], params.position[1], height),
        Rot3::from_rotation_z(params.yaw),
    );
    Physics::new(model, &config.physics, params.friction, &servos, root, &q0)
}
