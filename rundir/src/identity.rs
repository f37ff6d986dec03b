//! The run's identity: what decides a run's plans, in one canonical, versioned text, hashed.
//!
//! A run directory is resumed only by the run that began it: the journal's header keeps the
//! run id, and a resume with another experiment, seed, robot or trial count is refused. The id
//! must therefore stay the same for the same run across versions of this code:
//!
//! - it hashes a canonical serialisation (JSON with sorted keys, numbers as serde_json prints
//!   them), not a `{:?}` dump, whose shape changes with every field and every Rust release;
//! - the parsed experiment and robot are pruned to the keys their TOML files actually wrote:
//!   a field added to the config later, with a default, is absent from every older file and so
//!   absent from the id (a run that never set it ran on its default). A file that does set it
//!   gets an id of its own, as it should;
//! - the text begins with [`RUN_ID_FORMAT`]; a change of this scheme changes the format, and a
//!   journal of the previous scheme is still recognised through [`legacy`] ids.
//!
//! Parsed values, not the raw text, are hashed: comments, key order and number spelling
//! (`1` or `1.0`) do not matter.

use serde_json::Value;

/// The identity scheme's version, the first thing hashed.
pub const RUN_ID_FORMAT: &str = "slimdog-run-id/2";

/// `parsed` (a config struct as JSON) kept to the keys that `written` (its TOML file as JSON)
/// has, recursively; arrays of the same length are pruned element by element.
pub fn pruned(parsed: &Value, written: &Value) -> Value {
    match (parsed, written) {
        (Value::Object(p), Value::Object(w)) => Value::Object(
            p.iter()
                .filter_map(|(k, v)| w.get(k).map(|wv| (k.clone(), pruned(v, wv))))
                .collect(),
        ),
        (Value::Array(p), Value::Array(w)) if p.len() == w.len() => {
            Value::Array(p.iter().zip(w).map(|(pv, wv)| pruned(pv, wv)).collect())
        }
        _ => parsed.clone(),
    }
}

/// `v` as canonical JSON: object keys sorted (whatever map type serde_json was built with), no
/// whitespace.
pub fn canonical(v: &Value) -> String {
    let mut out = String::new();
    write_canonical(v, &mut out);
    out
}

fn write_canonical(v: &Value, out: &mut String) {
    match v {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String((*k).clone()).to_string());
                out.push(':');
                if let Some(inner) = map.get(*k) {
                    write_canonical(inner, out);
                }
            }
            out.push('}');
        }
        Value::Array(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(item, out);
            }
            out.push(']');
        }
        other => out.push_str(&other.to_string()),
    }
}

/// FNV-1a, 64 bit, as 16 hex digits.
pub fn fnv1a_hex(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The id of an identity document: the format, a newline, the canonical document, hashed.
pub fn id_of(document: &Value) -> String {
    fnv1a_hex(&format!("{RUN_ID_FORMAT}\n{}", canonical(document)))
}

/// A TOML text as JSON (for [`pruned`]); `None` when it does not parse (the config loader has
/// refused such a file before this is asked).
pub fn toml_as_json(text: &str) -> Option<Value> {
    let table: toml::Table = toml::from_str(text).ok()?;
    serde_json::to_value(table).ok()
}

/// Ids of the earlier scheme, still accepted on a resume.
pub mod legacy {
    /// Scheme 1 (until this module): FNV-1a over a `|`-joined text of `{:?}` dumps.
    pub fn id_of(text: &str) -> String {
        super::fnv1a_hex(text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_field_the_file_never_wrote_is_not_part_of_the_identity() {
        // The experiment file as written (an old one), and the config parsed by code that has
        // since gained `timing.new_knob` with a default.
        let written = json!({"name": "e", "timing": {"trot_s": 15.0}, "schedule": [{"trials": 3}]});
        let old_code =
            json!({"name": "e", "timing": {"trot_s": 15.0}, "schedule": [{"trials": 3}]});
        let new_code = json!({"name": "e", "timing": {"trot_s": 15.0, "new_knob": true},
                              "schedule": [{"trials": 3, "extra": 0}]});
        assert_eq!(
            id_of(&pruned(&old_code, &written)),
            id_of(&pruned(&new_code, &written))
        );
        // A file that sets the new field is another run.
        let written_new = json!({"name": "e", "timing": {"trot_s": 15.0, "new_knob": true},
                                 "schedule": [{"trials": 3}]});
        assert_ne!(
            id_of(&pruned(&new_code, &written)),
            id_of(&pruned(&new_code, &written_new))
        );
    }

    #[test]
    fn the_canonical_text_sorts_keys_and_ignores_spelling() {
        let a = json!({"b": 1.0, "a": [1, {"y": 2, "x": "s"}]});
        assert_eq!(canonical(&a), r#"{"a":[1,{"x":"s","y":2}],"b":1.0}"#);
        // Parsed TOML: comments, order and spacing do not matter; a changed value does.
        let t1 = toml_as_json("a = 1.5 # c\n[t]\nx = 2\n").unwrap();
        let t2 = toml_as_json("[t]\nx   = 2\n").unwrap();
        let t2 = {
            let mut m = t2.as_object().unwrap().clone();
            m.insert("a".into(), json!(1.5));
            Value::Object(m)
        };
        assert_eq!(id_of(&t1), id_of(&t2));
        let t3 = toml_as_json("a = 1.25\n[t]\nx = 2\n").unwrap();
        assert_ne!(id_of(&t1), id_of(&t3));
    }

    #[test]
    fn the_format_is_hashed_with_the_document() {
        let d = json!({"seed": 1});
        assert_eq!(
            id_of(&d),
            fnv1a_hex(&format!("{RUN_ID_FORMAT}\n{{\"seed\":1}}"))
        );
        assert_ne!(id_of(&d), fnv1a_hex("{\"seed\":1}"));
    }
}
