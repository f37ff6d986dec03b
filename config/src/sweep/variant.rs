//! A sweep's robot variants: the base robot description with each variant's `set` and `scale`
//! overrides, its masses kept consistent, written out and validated.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::keys::{flatten, number, parse_key, resolve, same_type, store};
use super::{OverrideOp, RobotOverride, RobotVariant, name_ok};
use crate::validate::Check;
use crate::{ConfigError, RobotConfig};

/// The body's and the legs' masses, which must sum to the total (`RobotConfig::validate`).
const MASS_PARTS: [&str; 4] = [
    "robot.body_mass_kg",
    "geometry.hip_mass_kg",
    "geometry.upper_leg_mass_kg",
    "geometry.lower_leg_mass_kg",
];
/// The robot's total mass, kg.
const MASS_TOTAL: &str = "robot.total_mass_kg";

/// A `[[variants]]` entry as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct VariantFile {
    name: String,
    #[serde(default)]
    description: String,
    /// key -> new value.
    #[serde(default)]
    set: toml::Table,
    /// key -> factor.
    #[serde(default)]
    scale: toml::Table,
    /// The engine that moves this variant's simulated robot (default rapier).
    #[serde(default)]
    physics: crate::Physics,
}

/// The variants of a sweep, in file order, from its `[[variants]]` (none: the base robot alone,
/// as variant `base`); `base` is the base robot description's table.
pub(super) fn variants(
    file: &Path,
    check: &Check,
    written: &[VariantFile],
    base: &toml::Table,
) -> Result<Vec<RobotVariant>, ConfigError> {
    let variants_raw = if written.is_empty() {
        vec![VariantFile {
            name: "base".into(),
            description: "the robot as described".into(),
            set: toml::Table::new(),
            scale: toml::Table::new(),
            physics: crate::Physics::default(),
        }]
    } else {
        written.to_vec()
    };
    let mut names = BTreeSet::new();
    let mut variants = Vec::new();
    for (i, v) in variants_raw.iter().enumerate() {
        if !name_ok(&v.name) {
            return Err(check.fail(
                &format!("variants[{i}].name"),
                format!("{:?}", v.name),
                "must be letters, digits, '-', '_' or '.' (it names run directories)",
            ));
        }
        if !names.insert(v.name.clone()) {
            return Err(check.fail(
                &format!("variants[{i}].name"),
                format!("{:?}", v.name),
                "is the name of an earlier variant",
            ));
        }
        variants.push(apply_variant(file, check, i, v, base)?);
    }
    Ok(variants)
}

/// The base robot with variant `i`'s overrides, validated.
fn apply_variant(
    file: &Path,
    check: &Check,
    i: usize,
    v: &VariantFile,
    base: &toml::Table,
) -> Result<RobotVariant, ConfigError> {
    let mut set = BTreeMap::new();
    flatten("", &v.set, &mut set);
    let mut scale = BTreeMap::new();
    flatten("", &v.scale, &mut scale);
    let mut changed = Changed {
        robot: base.clone(),
        touched: BTreeMap::new(),
    };
    let mut overrides = Vec::new();
    for (op, map) in [("set", &set), ("scale", &scale)] {
        for (key, value) in map {
            let at = format!("variants[{i}].{op}.\"{key}\"");
            if op == "scale" && set.contains_key(key) {
                return Err(check.fail(&at, value, "the key is also in set: give one of the two"));
            }
            changed.apply(check, &at, op, key, value)?;
            overrides.push(RobotOverride {
                key: key.clone(),
                op: if op == "set" {
                    OverrideOp::Set(value.clone())
                } else {
                    OverrideOp::Scale(number(value).unwrap_or(f64::NAN))
                },
            });
        }
    }
    changed.keep_masses(check, &format!("variants[{i}] ({})", v.name))?;
    let robot_toml = toml::to_string(&changed.robot).map_err(|e| {
        check.fail(
            &format!("variants[{i}]"),
            &v.name,
            format!("the robot description cannot be written: {e}"),
        )
    })?;
    let label = PathBuf::from(format!("{} variants[{i}] ({})", file.display(), v.name));
    let parsed = RobotConfig::from_toml_str(&label, &robot_toml)?;
    Ok(RobotVariant {
        name: v.name.clone(),
        description: v.description.clone(),
        overrides,
        robot_toml,
        robot: parsed,
        physics: v.physics,
    })
}

/// A robot description under a variant's overrides: its table, and the concrete keys changed
/// so far with their values before.
struct Changed {
    robot: toml::Table,
    touched: BTreeMap<String, toml::Value>,
}

impl Changed {
    /// Apply `op` (`set` or `scale`) with `value` to every concrete key that `key` names; `at`
    /// names the override in errors.
    fn apply(
        &mut self,
        check: &Check,
        at: &str,
        op: &str,
        key: &str,
        value: &toml::Value,
    ) -> Result<(), ConfigError> {
        let path = parse_key(key).ok_or_else(|| {
            check.fail(
                at,
                value,
                "is not a key of the form a.b[0].c (indices as [N] or [*])",
            )
        })?;
        let targets = resolve(&self.robot, &path).map_err(|why| check.fail(at, value, why))?;
        for (concrete, old) in targets {
            let new = match op {
                "set" => same_type(&old, value).ok_or_else(|| {
                    check.fail(
                        at,
                        value,
                        format!(
                            "{concrete} is a {}, not a {}",
                            old.type_str(),
                            value.type_str()
                        ),
                    )
                })?,
                _ => scaled(check, at, &concrete, &old, value)?,
            };
            store(&mut self.robot, &concrete, new);
            self.touched.insert(concrete, old);
        }
        Ok(())
    }

    /// Masses: the parts must sum to the total. A changed total scales every part by its factor;
    /// a changed part without the total is refused. `variant` names the variant in errors.
    fn keep_masses(&mut self, check: &Check, variant: &str) -> Result<(), ConfigError> {
        let part_touched = MASS_PARTS.iter().find(|k| self.touched.contains_key(**k));
        match (self.touched.get(MASS_TOTAL), part_touched) {
            (Some(old_total), None) => {
                let old = number(old_total).unwrap_or(f64::NAN);
                let new = resolve(&self.robot, &parse_key(MASS_TOTAL).unwrap_or_default())
                    .ok()
                    .and_then(|t| t.first().and_then(|(_, v)| number(v)))
                    .unwrap_or(f64::NAN);
                let factor = new / old;
                if !(factor.is_finite() && factor > 0.0) {
                    return Err(check.fail(variant, new, "robot.total_mass_kg must stay > 0"));
                }
                for part in MASS_PARTS {
                    let path = parse_key(part).unwrap_or_default();
                    if let Ok(found) = resolve(&self.robot, &path) {
                        for (concrete, value) in found {
                            if let Some(x) = number(&value) {
                                store(&mut self.robot, &concrete, toml::Value::Float(x * factor));
                            }
                        }
                    }
                }
            }
            (None, Some(part)) => {
                return Err(check.fail(
                    variant,
                    part,
                    "changes a part's mass but not robot.total_mass_kg: change the total (the parts then scale with it) or give both, summing to it",
                ));
            }
            _ => {}
        }
        Ok(())
    }
}

/// `old` (at the concrete key `concrete`) times the factor `value`: only a float can be scaled,
/// by a number > 0.
fn scaled(
    check: &Check,
    at: &str,
    concrete: &str,
    old: &toml::Value,
    value: &toml::Value,
) -> Result<toml::Value, ConfigError> {
    let factor = number(value)
        .filter(|f| f.is_finite() && *f > 0.0)
        .ok_or_else(|| check.fail(at, value, "a factor must be a number > 0"))?;
    let toml::Value::Float(x) = old else {
        return Err(check.fail(
            at,
            value,
            format!(
                "{concrete} is a {}: only a float can be scaled",
                old.type_str()
            ),
        ));
    };
    Ok(toml::Value::Float(x * factor))
}
