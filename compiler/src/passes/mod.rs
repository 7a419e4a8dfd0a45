//! The graph passes, one file per pass, and the framework that runs them ([`framework`]).
//!
//! The list of passes and their order live in `crate::pipeline`, nowhere else.

mod canonicalize_dense;
mod dead_code;
mod fold_constants;
mod fold_into_dense;
pub mod framework;
mod fuse_dense;
mod require_canonical;
mod simplify;

pub use canonicalize_dense::CanonicalizeDense;
pub use dead_code::{DeadCode, remove_dead};
pub use fold_constants::FoldConstants;
pub use fold_into_dense::FoldIntoDense;
pub use framework::{Changed, Pass, PassContext, PassDetail, PassError, PassManager, PassReport};
pub use fuse_dense::FuseDense;
pub use require_canonical::RequireCanonical;
pub use simplify::Simplify;
