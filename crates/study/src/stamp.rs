//! Stage stamps: a digest of everything a pipeline stage depends on (the bytes of the files it
//! reads and its options, never their paths), stored in `.stamps/STAGE.json` when the stage
//! finished, so a later run skips it only while that digest is unchanged.

use std::path::Path;

use crate::error::Context;
use serde::{Deserialize, Serialize};

/// FNV-1a, 64 bits, over length-prefixed parts: a change detector, not a cryptographic hash
/// (nobody attacks their own run directory).
#[derive(Debug, Clone)]
pub struct Digest(u64);

impl Default for Digest {
    fn default() -> Self {
        Digest(0xcbf2_9ce4_8422_2325)
    }
}

impl Digest {
    fn eat(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }

    /// Adds one part (its length first, so `ab`+`c` and `a`+`bc` differ).
    pub fn bytes(&mut self, part: &[u8]) -> &mut Self {
        self.eat(&(part.len() as u64).to_le_bytes());
        self.eat(part);
        self
    }

    /// Adds a value by its JSON form (options, configs, upstream digests).
    pub fn value(&mut self, v: &impl Serialize) -> &mut Self {
        // Plain data always serializes.
        let json = serde_json::to_vec(v).expect("serializable stage input");
        self.bytes(&json)
    }

    /// Adds a file's bytes.
    pub fn file(&mut self, path: &Path) -> crate::Result<&mut Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
        Ok(self.bytes(&bytes))
    }

    /// Adds the name and bytes of every file in `dir` whose name ends in `suffix`, in name
    /// order.
    pub fn files_in(&mut self, dir: &Path, suffix: &str) -> crate::Result<&mut Self> {
        let mut names: Vec<_> = std::fs::read_dir(dir)
            .with_context(|| format!("{}: cannot read", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.file_name()))
            .filter(|n| n.to_string_lossy().ends_with(suffix))
            .collect();
        names.sort();
        for name in names {
            self.bytes(name.to_string_lossy().as_bytes());
            self.file(&dir.join(name))?;
        }
        Ok(self)
    }

    /// Adds what a robot is: its URDF's text and every physics, servo, IMU, reward,
    /// randomisation and termination setting, by their JSON form (a stable format; Rust's
    /// `Debug` text is not one).
    pub fn robot(&mut self, urdf: &str, env: &dt_sim::EnvConfig) -> &mut Self {
        self.bytes(urdf.as_bytes()).value(env)
    }

    /// The digest as 16 hex digits.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// What `.stamps/STAGE.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stamp {
    /// The digest of the stage's inputs when it ran.
    pub inputs: String,
    /// Seconds it took.
    pub seconds: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_known_answers() {
        // FNV-1a 64 of "a" is af63dc4c8601ec8c; here the 8-byte length comes first, so check
        // the raw hash through `eat` and the framing separately.
        let mut d = Digest::default();
        d.eat(b"a");
        assert_eq!(d.hex(), "af63dc4c8601ec8c");
        let mut e = Digest::default();
        e.eat(b"");
        assert_eq!(e.hex(), "cbf29ce484222325");
    }

    #[test]
    fn the_robot_digest_follows_every_setting_and_the_urdf() {
        let env = dt_sim::EnvConfig::default();
        let base = Digest::default().robot("<robot/>", &env).hex();
        assert_eq!(base, Digest::default().robot("<robot/>", &env).hex());
        let mut servo = env.clone();
        servo.servo = dt_sim::ServoConfig::realistic();
        let mut imu = env.clone();
        imu.imu.velocity = dt_sim::ImuVelocity::Ideal;
        for other in [
            Digest::default().robot("<robot />", &env).hex(),
            Digest::default().robot("<robot/>", &servo).hex(),
            Digest::default().robot("<robot/>", &imu).hex(),
        ] {
            assert_ne!(other, base);
        }
    }

    #[test]
    fn parts_are_framed() {
        let (mut a, mut b) = (Digest::default(), Digest::default());
        a.bytes(b"ab").bytes(b"c");
        b.bytes(b"a").bytes(b"bc");
        assert_ne!(a.hex(), b.hex());
    }
}
