//! One module per subcommand.

pub mod ir;
