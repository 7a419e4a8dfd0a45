//! One module per subcommand.

pub mod compile;
pub mod env;
pub mod ir;
pub mod program;
pub mod run;
