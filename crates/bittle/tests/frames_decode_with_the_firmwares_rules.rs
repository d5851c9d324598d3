//! Every frame a driver builds from any action (clamped with `joints::clamp_frame`, encoded
//! as an `I` command) is read back by the firmware's reader as exactly those pairs, and the
//! firmware then clamps nothing.

use dt_bittle::joints::{action_to_degrees, clamp_frame, FIRMWARE_LIMITS, OPENCAT_INDEX};
use dt_bittle::{Command, CommandReader};

/// A small deterministic generator (no dependency for one test).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

#[test]
fn any_action_becomes_a_frame_the_firmware_reads_whole() {
    let mut rng = Lcg(7);
    let mut previous = [30i16; 8];
    let mut reader = CommandReader::new();
    for k in 0..20_000u64 {
        // Actions from calm to wild, including far past every limit.
        let scale = [0.2, 1.0, 4.0][(k % 3) as usize];
        let action: [f32; 8] = std::array::from_fn(|_| 0.5 + scale * rng.next());
        let (frame, _) = clamp_frame(&previous, &action_to_degrees(&action), 10);
        let pairs: Vec<(u8, i8)> = (0..8).map(|i| (OPENCAT_INDEX[i], frame[i])).collect();
        let bytes = Command::Indexed(pairs.clone())
            .encode()
            .expect("every clamped frame encodes");
        assert_eq!(
            bytes.iter().filter(|&&b| b == b'~').count(),
            1,
            "one terminator: {bytes:?}"
        );
        reader.push(&bytes);
        let got = reader.poll(k * 20).expect("a whole frame is read at once");
        assert_eq!(got.token, b'I');
        let decoded: Vec<(u8, i8)> = got.payload.chunks(2).map(|c| (c[0], c[1] as i8)).collect();
        assert_eq!(decoded, pairs);
        for (index, angle) in decoded {
            let [lo, hi] = FIRMWARE_LIMITS[index as usize];
            assert!(
                (lo..=hi).contains(&(angle as i16)),
                "joint {index} at {angle}"
            );
        }
        for i in 0..8 {
            assert!((frame[i] as i16 - previous[i]).abs() <= 10);
        }
        previous = frame.map(|d| d as i16);
    }
}
