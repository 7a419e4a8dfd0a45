//! The binary feature code that replaces the paper's binary CNN: every observation value is
//! one-hot coded over a fixed range, `bits_per_value` bits each (the code of the sample's
//! `position_as_input` grid world and of its `get_discrete_state`).

use serde::{Deserialize, Serialize};

use s2act_envs::ctf::CtfObservation;
use s2act_envs::{Env, EnvConfig};

/// The one-hot code of an observation vector.
///
/// Value `j` with range `[lo, hi]` sets bit `j · bits_per_value + b` with
/// `b = ⌊(v − lo) / (hi − lo) · bits_per_value⌋`, clamped to `0 ..= bits_per_value − 1`
/// (values outside the range take the nearest end bin), so exactly one bit per value is set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureCode {
    /// Always `"one-hot"` (the file is self-describing).
    pub kind: String,
    /// Bits per observation value.
    pub bits_per_value: usize,
    /// The observation values' names (the environment's `obs_layout`).
    pub names: Vec<String>,
    /// Per value, the range `[lo, hi]` its bins divide evenly.
    pub ranges: Vec<[f64; 2]>,
}

/// ENVS.md §2.3: the walls' inner faces are at |x| = 34.5 m and |y| = 20.5 m; the observation
/// scales positions by 1/100, so a vehicle's scaled x and y stay within these bounds.
const PARKING_X: f64 = 0.35;
const PARKING_Y: f64 = 0.21;

impl FeatureCode {
    /// The code for `env`'s observations with `bits_per_value` bits per value; the ranges come
    /// from ENVS.md: capture-the-flag "compact" values are in [0, 1] (§1.11) and "flattened"
    /// coordinates in `0 ..= max(width, height) − 1`; parking's scaled positions lie inside the
    /// walls (§2.3), velocities are coded over ±1 (±5 m/s, the mover's speed cap, §2.12;
    /// faster values take the end bins) and cos/sin over ±1.
    pub fn for_env(config: &EnvConfig, env: &Env, bits_per_value: usize) -> FeatureCode {
        let names = env.obs_layout().names;
        let ranges = names.iter().map(|name| range_of(config, env, name)).collect();
        FeatureCode { kind: "one-hot".into(), bits_per_value, names, ranges }
    }

    /// Number of input bits.
    pub fn n_bits(&self) -> usize {
        self.ranges.len() * self.bits_per_value
    }

    /// Writes the indices of the set bits of `obs` into `active` (one per value, ascending).
    /// A NaN takes bin 0; callers that can see one check first.
    pub fn encode(&self, obs: &[f32], active: &mut Vec<usize>) {
        active.clear();
        let bits = self.bits_per_value;
        for (j, (&v, &[lo, hi])) in obs.iter().zip(&self.ranges).enumerate() {
            let x = (f64::from(v) - lo) / (hi - lo) * bits as f64;
            // `as usize` saturates: negatives and NaN give 0.
            let b = (x.floor() as usize).min(bits - 1);
            active.push(j * bits + b);
        }
    }

    /// Checks the code itself (for a loaded file): `kind`, ranges and names.
    pub fn validate(&self) -> Result<(), String> {
        if self.kind != "one-hot" {
            return Err(format!("field `features.kind`: `{}` is not a known code (expected `one-hot`)", self.kind));
        }
        if self.bits_per_value == 0 {
            return Err("field `features.bits_per_value`: must be at least 1".into());
        }
        if self.names.len() != self.ranges.len() {
            return Err(format!("field `features.names`: {} names for {} ranges", self.names.len(), self.ranges.len()));
        }
        if let Some((j, r)) =
            self.ranges.iter().enumerate().find(|(_, r)| !(r[0].is_finite() && r[1] > r[0] && r[1].is_finite()))
        {
            return Err(format!("field `features.ranges[{j}]`: {r:?} is not a finite range with lo < hi"));
        }
        Ok(())
    }
}

/// The coded range of the observation value `name` (a name of the environment's layout).
fn range_of(config: &EnvConfig, env: &Env, name: &str) -> [f64; 2] {
    let field = name.rsplit('.').next().unwrap_or(name);
    match (config, env) {
        (EnvConfig::Ctf(c), Env::Ctf(e)) => {
            let coordinate = matches!(field, "x" | "y");
            if coordinate && c.observation == CtfObservation::Flattened {
                let side = e.map().width().max(e.map().height());
                [0.0, (side - 1).max(1) as f64]
            } else {
                // Compact coordinates, alive / defeated flags and the time fraction.
                [0.0, 1.0]
            }
        }
        _ => match field {
            "x" => [-PARKING_X, PARKING_X],
            "y" => [-PARKING_Y, PARKING_Y],
            // vx/5, vy/5, cos h, sin h.
            _ => [-1.0, 1.0],
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use s2act_envs::Scenario;

    fn code(scenario: Scenario, bits: usize) -> FeatureCode {
        let config = scenario.config();
        FeatureCode::for_env(&config, &config.build(0).unwrap(), bits)
    }

    #[test]
    fn ctf_compact_cells_get_one_bit_each() {
        let c = code(Scenario::Ctf1v1, 10);
        assert_eq!((c.n_bits(), c.ranges.len()), (60, 6));
        assert!(c.ranges.iter().all(|r| *r == [0.0, 1.0]));
        // Blue at (0, 9), red at (4, 5), both alive: cells k/9 land in bin k (k = 9 in the last).
        let obs = [0.0, 1.0, 4.0 / 9.0, 5.0 / 9.0, 1.0, 1.0].map(|v: f64| v as f32);
        let mut active = Vec::new();
        c.encode(&obs, &mut active);
        assert_eq!(active, vec![0, 19, 24, 35, 49, 59]);
        // Every one of the 10 cells of a coordinate has its own bit.
        let bins: Vec<usize> = (0..10)
            .map(|k| {
                c.encode(&[k as f32 / 9.0, 0.0, 0.0, 0.0, 0.0, 0.0], &mut active);
                active[0]
            })
            .collect();
        assert_eq!(bins, (0..10).collect::<Vec<_>>());
        // A defeated red agent sets the first bit of its alive value.
        c.encode(&[0.0, 0.0, 0.0, 0.0, 1.0, 0.0], &mut active);
        assert_eq!(active[5], 50);
    }

    #[test]
    fn parking_values_are_binned_over_the_lot_and_clamped() {
        let c = code(Scenario::Parking, 4);
        assert_eq!(c.n_bits(), 18 * 4);
        assert_eq!((c.ranges[0], c.ranges[1], c.ranges[2]), ([-0.35, 0.35], [-0.21, 0.21], [-1.0, 1.0]));
        let mut obs = [0.0f32; 18];
        // ego x = −0.2 → (0.15 / 0.7) · 4 = 0.857 → bin 0; y = 0.1 → (0.31 / 0.42) · 4 = 2.95 → 2;
        // vx = 3 (15 m/s, beyond the range) → the last bin; vy = −1 → bin 0; cos = 0.5 → 3.
        obs[..5].copy_from_slice(&[-0.2, 0.1, 3.0, -1.0, 0.5]);
        let mut active = Vec::new();
        c.encode(&obs, &mut active);
        assert_eq!(&active[..5], &[0, 4 + 2, 8 + 3, 12, 16 + 3]);
        // The goal's zero velocity (value 8) sits in the upper middle bin.
        assert_eq!(active[8], 8 * 4 + 2);
    }

    #[test]
    fn a_bad_code_is_refused_with_its_field() {
        let mut c = code(Scenario::Ctf1v1, 10);
        c.ranges[2] = [1.0, 1.0];
        assert!(c.validate().unwrap_err().starts_with("field `features.ranges[2]`"));
        c.kind = "thermometer".into();
        assert!(c.validate().unwrap_err().contains("not a known code"));
    }
}
