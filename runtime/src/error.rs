//! Why the simulator refused a program or an input.

use s2act_ir::ProgramError;

/// An error of the simulator. Every variant is bad input; none is an internal bug.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// Bad input: the program fails validation (every problem is listed).
    #[error(transparent)]
    Program(#[from] ProgramError),
    /// Bad input: the observation has the wrong number of values.
    #[error("the observation has {found} values but the program's inputs expect {expected}")]
    ObservationLength {
        /// Values the program's input ports take together.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// Bad input: an observation value is NaN or infinite.
    #[error("observation value {index} is {value}, not a finite number")]
    NonFiniteObservation {
        /// Position in the observation.
        index: usize,
        /// The value.
        value: f32,
    },
    /// Bad input: the host-side encoding produced a NaN or infinite bias (the program's
    /// input weights or scale are not finite, or overflowed).
    #[error("input `{port}`: the bias for target {target} is {value}, not a finite number")]
    NonFiniteBias {
        /// The input port.
        port: String,
        /// The target's position in the port.
        target: usize,
        /// The bias before rounding.
        value: f64,
    },
    /// Bad input: a compartment or axon reference names something the program does not have.
    #[error("{what} {index} of core {core} does not exist (the core has {count})")]
    NoSuchTarget {
        /// `compartment` or `input axon`.
        what: &'static str,
        /// The core id.
        core: u32,
        /// The index asked for.
        index: usize,
        /// How many the core has.
        count: usize,
    },
    /// Bad input: a core id the program does not use.
    #[error("core {0} is not used by the program")]
    NoSuchCore(u32),
    /// Bad input: a layer name the program does not have.
    #[error("the program has no layer `{name}` (layers: {known})")]
    NoSuchLayer {
        /// The name asked for.
        name: String,
        /// The program's layer names, comma-separated.
        known: String,
    },
    /// Bad input: observation `index` of a batch was rejected.
    #[error("observation {index} of the batch: {source}")]
    InBatch {
        /// Position in the batch.
        index: usize,
        /// Why it was rejected.
        source: Box<SimError>,
    },
    /// Bad input: spike trains were given for a program without a host spike input port.
    #[error("the program has no host spike input port (compile with --input-encoding spike)")]
    NoSpikeInput,
    /// Bad input: the spike trains do not cover exactly the program's time steps.
    #[error("the spike trains cover {found} steps but the program runs {expected} per inference")]
    SpikeTrainLength {
        /// The program's time steps.
        expected: usize,
        /// Steps given.
        found: usize,
    },
    /// Bad input: a spike names a channel the program's spike ports do not have.
    #[error("step {step}: spike channel {channel} does not exist (the program has {count} channels)")]
    NoSuchChannel {
        /// The step.
        step: usize,
        /// The channel asked for.
        channel: u32,
        /// How many channels the spike ports have together.
        count: usize,
    },
    /// Bad input: a simulator option is out of range.
    #[error("invalid option: {0}")]
    Option(String),
}
