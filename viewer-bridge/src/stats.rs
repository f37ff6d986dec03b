//! The counts of a bridge run: what it received, what it lost, what it sent.

/// Counts of a bridge run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Telemetry samples received.
    pub telemetry: u64,
    /// Telemetry samples lost (gaps in the tick sequence).
    pub telemetry_dropped: u64,
    /// Ground-truth samples received.
    pub truth: u64,
    /// Ground-truth samples lost (gaps in the step sequence, in control periods).
    pub truth_dropped: u64,
    /// Plans received.
    pub plans: u64,
    /// Summaries received.
    pub summaries: u64,
    /// Column batches sent.
    pub batches: u64,
}
