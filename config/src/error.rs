//! Errors of loading a configuration file.

use std::path::PathBuf;

/// Why a configuration file could not be loaded. Every message names the file; parse and
/// validation errors also name the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read from disk.
    #[error("{file}: cannot read the file: {source}")]
    Read {
        /// The file that was asked for.
        file: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML, or does not fit the schema (wrong type, missing key,
    /// unknown key).
    #[error("{file}:{line}:{column}: {key}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// 1-based line of the offending text (0 when unknown).
        line: usize,
        /// 1-based column of the offending text (0 when unknown).
        column: usize,
        /// The dotted path of the key, e.g. `schedule[2].support_cm` (`.` for the top level).
        key: String,
        /// What the parser said.
        message: String,
    },
    /// The file parsed but a value breaks a rule.
    #[error("{file}: {key} = {value}: {rule}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted path of the key.
        key: String,
        /// The value as written (or as understood).
        value: String,
        /// The rule it breaks.
        rule: String,
    },
}
