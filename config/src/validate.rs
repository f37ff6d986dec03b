//! The second step of loading: rules that a parsed file must keep.

use std::fmt::Display;
use std::path::{Path, PathBuf};

use crate::ConfigError;

/// A validator for one file: every failure names the file, the key, the value and the rule.
#[derive(Debug)]
pub(crate) struct Check {
    file: PathBuf,
}

impl Check {
    pub(crate) fn new(file: &Path) -> Self {
        Self {
            file: file.to_path_buf(),
        }
    }

    /// A failure at `key` with `value` that breaks `rule`.
    pub(crate) fn fail(&self, key: &str, value: impl Display, rule: impl Display) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.clone(),
            key: key.to_string(),
            value: value.to_string(),
            rule: rule.to_string(),
        }
    }

    /// `value` must be finite.
    pub(crate) fn finite(&self, key: &str, value: f64) -> Result<(), ConfigError> {
        if value.is_finite() {
            Ok(())
        } else {
            Err(self.fail(key, value, "must be a finite number"))
        }
    }

    /// `value` must be finite and strictly positive.
    pub(crate) fn positive(&self, key: &str, value: f64) -> Result<(), ConfigError> {
        self.finite(key, value)?;
        if value > 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, value, "must be > 0"))
        }
    }

    /// `value` must be finite and not negative.
    pub(crate) fn non_negative(&self, key: &str, value: f64) -> Result<(), ConfigError> {
        self.finite(key, value)?;
        if value >= 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, value, "must be >= 0"))
        }
    }

    /// `value` must be finite and within `lo..=hi`.
    pub(crate) fn within(
        &self,
        key: &str,
        value: f64,
        lo: f64,
        hi: f64,
    ) -> Result<(), ConfigError> {
        self.finite(key, value)?;
        if (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(self.fail(key, value, format!("must be within {lo}..={hi}")))
        }
    }

    /// An integer `value` must be within `lo..=hi`.
    pub(crate) fn within_int(
        &self,
        key: &str,
        value: u64,
        lo: u64,
        hi: u64,
    ) -> Result<(), ConfigError> {
        if (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(self.fail(key, value, format!("must be within {lo}..={hi}")))
        }
    }

    /// `value` must be one of `allowed`.
    pub(crate) fn one_of(&self, key: &str, value: f64, allowed: &[f64]) -> Result<(), ConfigError> {
        self.finite(key, value)?;
        if allowed.contains(&value) {
            Ok(())
        } else {
            let list: Vec<String> = allowed.iter().map(|a| a.to_string()).collect();
            Err(self.fail(key, value, format!("must be one of {}", list.join(", "))))
        }
    }

    /// A `[lo, hi]` interval: both finite and `lo < hi`.
    pub(crate) fn interval(&self, key: &str, range: [f64; 2]) -> Result<(), ConfigError> {
        let [lo, hi] = range;
        self.finite(&format!("{key}[0]"), lo)?;
        self.finite(&format!("{key}[1]"), hi)?;
        if lo < hi {
            Ok(())
        } else {
            Err(self.fail(
                key,
                format!("[{lo}, {hi}]"),
                "the lower bound must be < the upper bound",
            ))
        }
    }
}

/// Read exactly `N` numbers (serde's fixed arrays would silently drop extra TOML elements); any
/// other count is refused with `expected` in the message.
pub(crate) fn fixed_numbers<'de, D: serde::Deserializer<'de>, const N: usize>(
    deserializer: D,
    expected: &'static str,
) -> Result<[f64; N], D::Error> {
    let values = <Vec<f64> as serde::Deserialize>::deserialize(deserializer)?;
    <[f64; N]>::try_from(values.as_slice())
        .map_err(|_| serde::de::Error::invalid_length(values.len(), &expected))
}
