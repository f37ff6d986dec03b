//! The one log set-up of every slimdog process: readable lines on stderr (which `slimdog run`
//! keeps as `logs/<name>.log`), filtered by `RUST_LOG`, `info` when it is unset or unreadable.

/// Install the process's log subscriber. Call once, first thing in `main`.
pub fn init() {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
}
