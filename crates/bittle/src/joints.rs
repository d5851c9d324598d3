//! Our joints (8 leg joints in radians, OpenCat order LF, RF, RB, LB shoulders then knees) and
//! the firmware's (16 indices in integer degrees).
//!
//! The project's joint convention *is* OpenCat's (`bittle-facts.md`: every leg joint turns
//! positively about the body +y axis; same number on a left/right pair is a mirror-symmetric
//! pose), so the mapping is index 8 + i and degrees = radians · 180/π, with no sign flips or
//! offsets. The firmware's own postures check it: `balance` is 30° on all eight (our
//! [`balance_pose`], dt-sim's `BALANCE_POSE`), `rest` is shoulders 75°, knees −55°.

use crate::protocol::{DOF, FRAME_LIMIT};

pub use dt_runtime::{Action, ACTION_DIM};

/// The firmware's `balance` posture as our action (30° on every joint).
pub fn balance_pose() -> Action {
    degrees_to_action(&BALANCE_DEG)
}

/// Firmware index of each of our joints.
pub const OPENCAT_INDEX: [u8; ACTION_DIM] = [8, 9, 10, 11, 12, 13, 14, 15];

/// `angleLimit` of OpenCatEsp32 for Bittle (`src/OpenCat.h`), degrees, indices 0–15: the
/// firmware clamps every commanded angle to these (`calibratedPWM`).
pub const FIRMWARE_LIMITS: [[i16; 2]; DOF] = [
    [-120, 120],
    [-85, 85],
    [-120, 120],
    [-120, 120],
    [-90, 60],
    [-90, 60],
    [-90, 90],
    [-90, 90],
    [-200, 80],
    [-200, 80],
    [-80, 200],
    [-80, 200],
    [-80, 200],
    [-80, 200],
    [-80, 200],
    [-80, 200],
];

/// The firmware's `balance` posture, indices 0–15 (`InstinctBittleESP.h`).
pub const BALANCE_DEG: [i16; DOF] = [0, 0, 0, 0, 0, 0, 0, 0, 30, 30, 30, 30, 30, 30, 30, 30];
/// The firmware's `rest` posture, indices 0–15.
pub const REST_DEG: [i16; DOF] = [
    0, 60, 0, 0, -3, -3, 3, 3, 75, 75, 75, 75, -55, -55, -55, -55,
];

/// Radians to the firmware's integer degrees, rounded to nearest.
pub fn to_degrees(radians: f32) -> i16 {
    let d = (radians.to_degrees()).round();
    d.clamp(i16::MIN as f32, i16::MAX as f32) as i16
}

/// The firmware's degrees to radians.
pub fn to_radians(degrees: i16) -> f32 {
    (degrees as f32).to_radians()
}

/// Our action (radians) as the 8 leg angles in degrees, firmware order.
pub fn action_to_degrees(action: &Action) -> [i16; ACTION_DIM] {
    action.map(to_degrees)
}

/// The 16 firmware angles' leg joints as our action (radians).
pub fn degrees_to_action(angles: &[i16; DOF]) -> Action {
    std::array::from_fn(|i| to_radians(angles[OPENCAT_INDEX[i] as usize]))
}

/// Safe frame limits for a leg joint `i` (0–7): the firmware's clamp intersected with what
/// a binary frame can carry (±[`FRAME_LIMIT`]).
pub fn frame_limits(i: usize) -> [i16; 2] {
    let [lo, hi] = FIRMWARE_LIMITS[OPENCAT_INDEX[i] as usize];
    [lo.max(-(FRAME_LIMIT as i16)), hi.min(FRAME_LIMIT as i16)]
}

/// The next frame to send: `target` (degrees) clamped to [`frame_limits`] and to at most
/// `max_step` degrees from `previous` per joint. Returns the frame and whether anything was
/// clamped.
pub fn clamp_frame(
    previous: &[i16; ACTION_DIM],
    target: &[i16; ACTION_DIM],
    max_step: i16,
) -> ([i8; ACTION_DIM], bool) {
    let mut clamped = false;
    let frame = std::array::from_fn(|i| {
        let [lo, hi] = frame_limits(i);
        let step = target[i].clamp(
            previous[i].saturating_sub(max_step),
            previous[i].saturating_add(max_step),
        );
        let v = step.clamp(lo, hi);
        clamped |= v != target[i];
        v as i8
    });
    (frame, clamped)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firmware_postures_are_ours() {
        assert_eq!(balance_pose(), dt_sim::BALANCE_POSE);
        assert_eq!(action_to_degrees(&dt_sim::BALANCE_POSE), [30; 8]);
        let rest = degrees_to_action(&REST_DEG);
        assert_eq!(
            action_to_degrees(&rest),
            [75, 75, 75, 75, -55, -55, -55, -55]
        );
    }

    #[test]
    fn frames_are_clamped_to_limits_and_step() {
        let prev = [30i16; 8];
        let (f, c) = clamp_frame(&prev, &[31, 29, 30, 30, 30, 30, 30, 30], 5);
        assert_eq!(f, [31, 29, 30, 30, 30, 30, 30, 30]);
        assert!(!c);
        let (f, c) = clamp_frame(&prev, &[60, -10, 30, 30, 30, 30, 30, 30], 5);
        assert_eq!(&f[..2], &[35, 25]);
        assert!(c);
        // Front shoulders stop at the firmware's +80, everything at ±125.
        let (f, _) = clamp_frame(&[100; 8], &[100, 100, 100, 100, -100, -100, 125, 125], 200);
        assert_eq!(f, [80, 80, 100, 100, -80, -80, 125, 125]);
        let (f, _) = clamp_frame(&[0; 8], &[-200, -200, -200, -200, 300, 300, 300, 300], 500);
        assert_eq!(f, [-125, -125, -80, -80, 125, 125, 125, 125]);
    }

    #[test]
    fn degrees_round_to_nearest() {
        assert_eq!(to_degrees(0.52), 30);
        assert_eq!(to_degrees(-0.0087), 0);
        assert_eq!(to_degrees(-0.0088), -1);
        assert_eq!(to_degrees(f32::NAN), 0);
    }
}
