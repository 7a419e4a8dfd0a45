//! Value parsers shared by the commands' options, so a scenario, a profile, a board or a
//! period is spelled, checked and explained the same way everywhere.

use s2act_envs::Scenario;
use s2act_ir::program::BOARD_NAMES;
use s2act_runtime::Profile;

/// `ctf-1v1`, `ctf-2v2` or `parking`.
pub fn parse_scenario(s: &str) -> Result<Scenario, String> {
    s.parse().map_err(|e: s2act_envs::EnvError| e.to_string())
}

/// An energy and latency profile by name (`davies2018`, `sana-fe`).
pub fn parse_profile(s: &str) -> Result<Profile, String> {
    Profile::parse(s).ok_or_else(|| format!("unknown profile `{s}` (expected davies2018 or sana-fe)"))
}

/// A board preset by name.
pub fn board_name(s: &str) -> Result<String, String> {
    if BOARD_NAMES.contains(&s) {
        Ok(s.to_string())
    } else {
        Err(format!("unknown board `{s}` (expected one of {})", BOARD_NAMES.join(", ")))
    }
}

/// A positive, finite number of seconds.
pub fn parse_period(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(p) if p.is_finite() && p > 0.0 => Ok(p),
        _ => Err(format!("`{s}` is not a positive number of seconds")),
    }
}

/// Parses `--method`.
pub fn parse_method(s: &str) -> Result<s2act_trainer::config::Method, String> {
    s2act_trainer::config::Method::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = s2act_trainer::config::Method::ALL.iter().map(|m| m.name()).collect();
        format!("unknown method `{s}`; expected one of {}", names.join(", "))
    })
}
