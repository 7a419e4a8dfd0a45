//! How far a graph has been lowered, and the order of the phases.

use std::fmt;

use serde::{Deserialize, Serialize};

/// The lowering phase of a graph. Phases only move forward; each has invariants that
/// [`verify`](crate::verify) checks (see the crate documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// As imported: any op, including unsupported ones.
    #[default]
    Imported,
    /// Simplified to canonical layer ops (`dense`, `relu`, `soft_rellif`).
    Optimized,
    /// Layers converted to chip populations with integer parameters.
    Quantized,
    /// Populations split into per-core parts.
    Partitioned,
    /// Every part assigned to a core.
    Placed,
}

impl Phase {
    /// Every phase, in order.
    pub const ALL: [Phase; 5] =
        [Phase::Imported, Phase::Optimized, Phase::Quantized, Phase::Partitioned, Phase::Placed];

    /// The name used in the text format and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Imported => "imported",
            Phase::Optimized => "optimized",
            Phase::Quantized => "quantized",
            Phase::Partitioned => "partitioned",
            Phase::Placed => "placed",
        }
    }

    /// Parses a phase name.
    pub fn from_name(s: &str) -> Option<Phase> {
        Phase::ALL.into_iter().find(|p| p.name() == s)
    }
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
