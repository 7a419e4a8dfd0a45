//! The extraction cost model: what a subgraph costs on the chip.
//!
//! A rate activation the chip implements natively (`relu`, `soft-rellif`) costs one LIF
//! population and no extra synapses; any other element-wise operator has no spiking
//! equivalent and would force the layer off the chip, so it is expensive. The named
//! recognition stages are never extracted. Leaves cost nothing.

use egg::{CostFunction, Id, Language};

use super::lang::Act;

/// Cost of an element-wise operator the chip cannot run.
pub const HOST_OP: f64 = 100.0;

/// Cost of a natively mapped rate activation (one population).
pub const CHIP_ACTIVATION: f64 = 1.0;

/// The chip cost model.
pub struct ChipCost;

impl CostFunction<Act> for ChipCost {
    type Cost = f64;

    fn cost<C>(&mut self, enode: &Act, mut costs: C) -> f64
    where
        C: FnMut(Id) -> f64,
    {
        let own = match enode {
            Act::Num(_) | Act::Var(_) => 0.0,
            Act::Relu(_) | Act::SoftRellif(_) => CHIP_ACTIVATION,
            n if n.is_named_stage() => return f64::INFINITY,
            _ => HOST_OP,
        };
        enode.fold(own, |sum, id| sum + costs(id))
    }
}

/// Whether an extracted expression contains a chip activation.
pub fn has_chip_activation(expr: &egg::RecExpr<Act>) -> bool {
    expr.as_ref().iter().any(|n| matches!(n, Act::Relu(_) | Act::SoftRellif(_)))
}
