//! What Bittle's policy sees and emits, the one contract the simulator, the robot link and the
//! board share: 8 joint targets in OpenCat order, and a 17-value state of the previous action
//! and the IMU in the body frame.

/// Number of actuated joints (and action values).
pub const ACTION_DIM: usize = 8;
/// Number of state values: previous action (8), IMU linear velocity (3), angular velocity (3),
/// specific force (3).
pub const STATE_DIM: usize = 17;

/// An action: 8 joint position targets (rad) in OpenCat order.
pub type Action = [f32; ACTION_DIM];
/// A state as the policy sees it (see [`STATE_DIM`] for the layout).
pub type State = [f32; STATE_DIM];

/// One IMU reading, body frame (x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuReading {
    /// Linear velocity (m/s).
    pub linear_velocity: [f32; 3],
    /// Angular velocity (rad/s).
    pub angular_velocity: [f32; 3],
    /// Specific force (m/s²): +9.81 along body z when level and at rest.
    pub acceleration: [f32; 3],
}

/// Assembles the 17-value state.
pub fn make_state(previous_action: &Action, imu: &ImuReading) -> State {
    let mut s = [0.0; STATE_DIM];
    s[..8].copy_from_slice(previous_action);
    s[8..11].copy_from_slice(&imu.linear_velocity);
    s[11..14].copy_from_slice(&imu.angular_velocity);
    s[14..17].copy_from_slice(&imu.acceleration);
    s
}
