//! The HDF5 boundary of s2act: the two HDF5 formats that neuromorphic frameworks exchange
//! networks in, and nothing else.
//!
//! * [`nir`]: NIR graphs (the Neuromorphic Intermediate Representation, `nir.write` /
//!   `nir.read` of the Python `nir` package 1.0.8), read and written as a generic tree of
//!   typed nodes; what a node *means* is the compiler's business.
//! * [`netx`]: lava-dl netx networks (`lava.lib.dl.netx.hdf5.Network`), written.
//!
//! The HDF5 library itself (`hdf5-pure`, pure Rust; README.md says why) is used only here, so
//! it could be swapped without touching the compiler. Both formats are built in memory and
//! returned as bytes, so callers write them atomically (temporary file, then rename).

pub mod netx;
pub mod nir;

mod h5;

pub use h5::{Array, Data};

/// Why an HDF5 file could not be read or written. Paths are object paths inside the file
/// (`/node/nodes/fc1/weight`); the caller adds the file's name.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The bytes are not an HDF5 file, or the HDF5 library could not parse them.
    #[error("not a readable HDF5 file: {0}")]
    NotHdf5(String),
    /// An object is missing or has the wrong kind, type or shape.
    #[error("{path}: {what}")]
    Format {
        /// The object path inside the file.
        path: String,
        /// What is wrong, and what was expected.
        what: String,
    },
    /// What was to be written cannot be (a name the format cannot hold, a library error).
    #[error("cannot write HDF5: {0}")]
    Write(String),
}

impl Error {
    pub(crate) fn format(path: &str, what: impl Into<String>) -> Error {
        Error::Format { path: if path.is_empty() { "/".into() } else { path.into() }, what: what.into() }
    }
}
