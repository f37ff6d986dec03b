//! The embedded shipped `config/slimdog.toml`'s tables, for descriptions written before a table
//! existed: one place every section's defaults read from.

/// A table of the embedded shipped `config/slimdog.toml` (`None` only in a broken build, whose
/// NaNs the validation then refuses).
pub(crate) fn shipped_table<T: serde::de::DeserializeOwned>(name: &str) -> Option<T> {
    let table: toml::Table = toml::from_str(crate::DEFAULT_ROBOT_TOML).ok()?;
    table.get(name)?.clone().try_into().ok()
}
