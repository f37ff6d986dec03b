//! The dotted keys of a variant (`rig.ropes[0].stiffness_n_per_m`, `[*]` for every element):
//! parsed, resolved to the concrete keys they name in a TOML table, and written back.

use std::collections::BTreeMap;

/// A segment of a key path: a table key, optionally indexed.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Index {
    None,
    At(usize),
    All,
}

/// The segments of a dotted key (`a.b[0].c`, `[*]`: every element), or `None` when it is not of
/// that form.
pub(super) fn parse_key(key: &str) -> Option<Vec<(String, Index)>> {
    key.split('.')
        .map(|seg| {
            if let Some((name, rest)) = seg.split_once('[') {
                let inner = rest.strip_suffix(']')?;
                let idx = if inner == "*" {
                    Index::All
                } else {
                    Index::At(inner.parse().ok()?)
                };
                (!name.is_empty()).then(|| (name.to_string(), idx))
            } else {
                (!seg.is_empty()).then(|| (seg.to_string(), Index::None))
            }
        })
        .collect()
}

/// A TOML table of overrides, nested tables flattened to dotted keys (so `robot.total_mass_kg =
/// 2.52` and `"robot.total_mass_kg" = 2.52` are the same).
pub(super) fn flatten(prefix: &str, table: &toml::Table, out: &mut BTreeMap<String, toml::Value>) {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(&key, t, out),
            other => {
                out.insert(key, other.clone());
            }
        }
    }
}

/// The concrete keys (indices expanded) that `path` names in `root`, with their current values;
/// an error text when a segment does not exist.
pub(super) fn resolve(
    root: &toml::Table,
    path: &[(String, Index)],
) -> Result<Vec<(String, toml::Value)>, String> {
    fn walk(
        value: &toml::Value,
        at: String,
        path: &[(String, Index)],
        out: &mut Vec<(String, toml::Value)>,
    ) -> Result<(), String> {
        let Some(((name, index), rest)) = path.split_first() else {
            out.push((at, value.clone()));
            return Ok(());
        };
        let table = value
            .as_table()
            .ok_or_else(|| format!("{at} is not a table of the robot description"))?;
        let key = if at.is_empty() {
            name.clone()
        } else {
            format!("{at}.{name}")
        };
        let child = table
            .get(name)
            .ok_or_else(|| format!("the robot description has no key {key}"))?;
        match index {
            Index::None => walk(child, key, rest, out),
            Index::At(i) => {
                let array = child
                    .as_array()
                    .ok_or_else(|| format!("{key} is not an array"))?;
                let item = array
                    .get(*i)
                    .ok_or_else(|| format!("{key} has {} elements, no [{i}]", array.len()))?;
                walk(item, format!("{key}[{i}]"), rest, out)
            }
            Index::All => {
                let array = child
                    .as_array()
                    .ok_or_else(|| format!("{key} is not an array"))?;
                for (i, item) in array.iter().enumerate() {
                    walk(item, format!("{key}[{i}]"), rest, out)?;
                }
                Ok(())
            }
        }
    }
    let mut out = Vec::new();
    walk(
        &toml::Value::Table(root.clone()),
        String::new(),
        path,
        &mut out,
    )?;
    Ok(out)
}

/// Replace the value at the concrete key `key` (as produced by [`resolve`]).
pub(super) fn store(root: &mut toml::Table, key: &str, new: toml::Value) {
    let Some(path) = parse_key(key) else { return };
    let mut table = root;
    let last = path.len() - 1;
    for (n, (name, index)) in path.into_iter().enumerate() {
        let Some(child) = table.get_mut(&name) else {
            return;
        };
        let child = match (index, child) {
            (Index::At(i), toml::Value::Array(a)) => match a.get_mut(i) {
                Some(c) => c,
                None => return,
            },
            (Index::None, c) => c,
            _ => return,
        };
        if n == last {
            *child = new;
            return;
        }
        match child {
            toml::Value::Table(t) => table = t,
            _ => return,
        }
    }
}

/// `new` in the type of `old`: an integer is accepted for a float; anything else must match.
pub(super) fn same_type(old: &toml::Value, new: &toml::Value) -> Option<toml::Value> {
    match (old, new) {
        (toml::Value::Float(_), toml::Value::Integer(i)) => Some(toml::Value::Float(*i as f64)),
        (a, b) if std::mem::discriminant(a) == std::mem::discriminant(b) => Some(b.clone()),
        _ => None,
    }
}

/// A TOML number (float or integer) as an `f64`.
pub(super) fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}
