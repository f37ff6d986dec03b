//! Exit codes with a meaning beyond success or failure, read by the process that started the
//! one exiting (`slimdog run` reads its children's).

/// `viewer-bridge`: the recording could not be written (a full disk, the file sink's writer
/// gone); the bridge said so on stderr and stopped. The run goes on without a recording.
pub const RECORDING_LOST: i32 = 3;
