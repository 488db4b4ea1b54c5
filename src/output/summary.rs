//! The run summary: size, speed and conservation drifts of one run, as pretty JSON.
//!
//! Benchmarks and work-precision studies read these files back, so the format is plain JSON
//! with stable key names. Non-finite numbers (a drift that became NaN in a run that blew up, a
//! rate over a zero wall time) are written as `null` and read back as NaN, because JSON has no
//! NaN or infinity. Keys this struct does not name land in [`Summary::extra`] and are written
//! back unchanged.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{OutputError, write_atomic};

/// What one run did and how well it conserved mass, momentum and energy.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct Summary {
    /// Scene name (the scene file's stem or its `name` key).
    pub scene: String,
    /// Numerical method, e.g. "csph-acoustic" or "sph-monaghan".
    pub method: String,
    /// Spatial dimension.
    pub dim: usize,
    /// Worker threads used.
    pub threads: usize,
    /// csph version that made the run (`env!("CARGO_PKG_VERSION")`).
    pub version: String,
    /// Number of particles.
    pub n_particles: usize,
    /// Time steps taken.
    pub steps: u64,
    /// Wall-clock time of the stepping loop, seconds.
    #[serde(with = "finite_or_null")]
    pub wall_s: f64,
    /// Throughput: `n_particles * steps / wall_s`.
    #[serde(with = "finite_or_null")]
    pub particle_steps_per_s: f64,
    /// Simulation time reached.
    #[serde(with = "finite_or_null")]
    pub t_end: f64,
    /// Relative change of total mass, `(M_end - M_0) / M_0`.
    #[serde(with = "finite_or_null")]
    pub mass_drift: f64,
    /// Change of total momentum, `|P_end - P_0|` divided by a reference momentum (the scene
    /// says which; e.g. `M_0 * c_0`).
    #[serde(with = "finite_or_null")]
    pub momentum_drift: f64,
    /// Relative change of total (kinetic + internal) energy, `(E_end - E_0) / E_0`.
    #[serde(with = "finite_or_null")]
    pub energy_drift: f64,
    /// Anything else (error norms, probe values, scene parameters), written as top-level keys.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl Summary {
    /// Writes the summary as pretty-printed JSON, atomically.
    pub fn write_json(&self, path: impl AsRef<Path>) -> Result<(), OutputError> {
        let path = path.as_ref();
        let mut bytes = serde_json::to_vec_pretty(self).map_err(|cause| OutputError::Json {
            path: path.to_path_buf(),
            cause,
        })?;
        bytes.push(b'\n');
        write_atomic(path, &bytes)
    }

    /// Reads a summary written by [`Summary::write_json`] (or by hand: missing named keys are
    /// an error, unknown keys go to [`Summary::extra`]).
    pub fn read_json(path: impl AsRef<Path>) -> Result<Self, OutputError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| OutputError::io("reading", path, e))?;
        serde_json::from_slice(&bytes).map_err(|cause| OutputError::Json {
            path: path.to_path_buf(),
            cause,
        })
    }
}

/// Serde adapter: finite `f64` as a number, NaN and infinities as `null`; `null` reads as NaN.
mod finite_or_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() {
            s.serialize_f64(*value)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::test_dir;

    fn sample() -> Summary {
        let mut extra = serde_json::Map::new();
        extra.insert("l1_rho".into(), serde_json::json!(3.25e-3));
        extra.insert("cells".into(), serde_json::json!(8));
        Summary {
            scene: "sod".into(),
            method: "csph-acoustic".into(),
            dim: 1,
            threads: 4,
            version: "0.1.0".into(),
            n_particles: 400,
            steps: 1234,
            wall_s: 0.75,
            particle_steps_per_s: 400.0 * 1234.0 / 0.75,
            t_end: 0.2,
            mass_drift: 0.0,
            momentum_drift: 1e-16 / 3.0,
            energy_drift: -2.5e-9,
            extra,
        }
    }

    #[test]
    fn json_round_trip_is_exact_and_flattens_extra() {
        // Exact equality: serde_json writes shortest round-trip floats.
        let dir = test_dir("summary");
        let path = dir.join("summary.json");
        let summary = sample();
        summary.write_json(&path).expect("write");
        let back = Summary::read_json(&path).expect("read");
        assert_eq!(back, summary);
        let text = std::fs::read_to_string(&path).expect("text");
        assert!(text.contains("\n  \"l1_rho\": 0.00325"), "extra is top-level: {text}");
        assert!(!text.contains("\"extra\""));
    }

    #[test]
    fn non_finite_values_become_null_and_read_back_as_nan() {
        let dir = test_dir("summary_nan");
        let path = dir.join("summary.json");
        let mut summary = sample();
        summary.energy_drift = f64::NAN;
        summary.particle_steps_per_s = f64::INFINITY;
        summary.write_json(&path).expect("write must not fail on NaN");
        let text = std::fs::read_to_string(&path).expect("text");
        assert!(text.contains("\"energy_drift\": null"), "{text}");
        let back = Summary::read_json(&path).expect("read");
        assert!(back.energy_drift.is_nan() && back.particle_steps_per_s.is_nan());
        assert_eq!(back.mass_drift, 0.0);
    }

    #[test]
    fn missing_key_is_an_error_naming_the_file() {
        let dir = test_dir("summary_bad");
        let path = dir.join("partial.json");
        std::fs::write(&path, r#"{"scene": "sod"}"#).expect("write");
        let msg = Summary::read_json(&path).expect_err("incomplete").to_string();
        assert!(msg.contains("partial.json") && msg.contains("missing field"), "{msg}");
    }
}
