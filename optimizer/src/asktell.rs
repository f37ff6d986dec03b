//! The JSON-lines ask/tell mode: one JSON object per line in, one per line out, so any language
//! (and any benchmark harness) can drive the optimiser.
//!
//! ```text
//! {"bounds": [[lo, hi], ...], "seed": S, "budget": B, "maximize": true}   -> {"ok": true}
//! {"ask": true}                                                           -> {"x": [...]}
//! {"tell": {"x": [...], "y": 1.23}}                                       -> {"ok": true}
//! {"best": true}                                                          -> {"x": [...], "y": 1.23}
//! ```
//!
//! Anything malformed answers `{"error": "..."}` on that line and changes nothing.

use serde::Deserialize;
use serde_json::{Value, json};
use slimdog_config::{InitialDesign, KappaSchedule, Kernel};

use crate::bo::{BoConfig, Optimizer};

/// The first line.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Init {
    bounds: Vec<[f64; 2]>,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    budget: Option<u64>,
    #[serde(default = "yes")]
    maximize: bool,
    #[serde(default)]
    kernel: Option<Kernel>,
    #[serde(default)]
    kappa: Option<f64>,
    #[serde(default)]
    kappa_schedule: Option<KappaSchedule>,
    #[serde(default)]
    initial_design: Option<InitialDesign>,
    #[serde(default)]
    initial_points: Option<u32>,
    #[serde(default)]
    hyper_restarts: Option<u32>,
    #[serde(default)]
    candidates: Option<u32>,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Tell {
    x: Vec<f64>,
    y: f64,
}

/// The session: nothing until the init line.
#[derive(Debug, Default)]
pub struct Session {
    optimizer: Option<Optimizer>,
    /// The budget the init line announced.
    pub budget: Option<u64>,
}

fn error(msg: impl std::fmt::Display) -> Value {
    json!({ "error": msg.to_string() })
}

impl Session {
    /// A session waiting for its init line.
    pub fn new() -> Self {
        Self::default()
    }

    /// Answer one line.
    pub fn handle(&mut self, line: &str) -> Value {
        let value: Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(e) => return error(format!("not JSON: {e}")),
        };
        let Some(obj) = value.as_object() else {
            return error("expected a JSON object");
        };
        if obj.contains_key("bounds") {
            if self.optimizer.is_some() {
                return error("already initialised");
            }
            let init: Init = match serde_json::from_value(value) {
                Ok(i) => i,
                Err(e) => return error(format!("bad init line: {e}")),
            };
            let mut cfg = BoConfig::new(init.bounds, init.seed);
            cfg.maximize = init.maximize;
            if let Some(k) = init.kernel {
                cfg.kernel = k;
            }
            if let Some(k) = init.kappa {
                cfg.kappa = k;
            }
            if let Some(k) = init.kappa_schedule {
                cfg.kappa_schedule = k;
            }
            if let Some(d) = init.initial_design {
                cfg.initial_design = d;
            }
            if let Some(n) = init.initial_points {
                cfg.initial_points = n;
            }
            if let Some(n) = init.hyper_restarts {
                cfg.hyper_restarts = n;
            }
            if let Some(n) = init.candidates {
                cfg.candidates = n;
            }
            return match Optimizer::new(cfg) {
                Ok(o) => {
                    self.optimizer = Some(o);
                    self.budget = init.budget;
                    json!({ "ok": true })
                }
                Err(e) => error(e),
            };
        }
        let Some(opt) = self.optimizer.as_mut() else {
            return error("not initialised: the first line must give the bounds");
        };
        if obj.len() != 1 {
            return error("expected one of {\"ask\": true}, {\"tell\": {...}}, {\"best\": true}");
        }
        if obj.get("ask") == Some(&Value::Bool(true)) {
            return match opt.ask(None) {
                Ok(s) => json!({ "x": s.x }),
                Err(e) => error(e),
            };
        }
        if obj.get("best") == Some(&Value::Bool(true)) {
            return match opt.best() {
                Some((x, y)) => json!({ "x": x, "y": y }),
                None => error("nothing told yet"),
            };
        }
        if let Some(t) = obj.get("tell") {
            let tell: Tell = match serde_json::from_value(t.clone()) {
                Ok(t) => t,
                Err(e) => return error(format!("bad tell: {e}")),
            };
            return match opt.tell(&tell.x, None, tell.y) {
                Ok(()) => json!({ "ok": true }),
                Err(e) => error(e),
            };
        }
        error("expected one of {\"ask\": true}, {\"tell\": {...}}, {\"best\": true}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_and_its_errors() {
        let mut s = Session::new();
        assert!(
            s.handle(r#"{"ask": true}"#)["error"]
                .as_str()
                .unwrap()
                .contains("not initialised")
        );
        assert!(s.handle("{nope").get("error").is_some());
        assert!(
            s.handle(r#"{"tell": {"x": [1], "y": 1}}"#)
                .get("error")
                .is_some(),
            "tell before init"
        );
        assert_eq!(
            s.handle(r#"{"bounds": [[0, 1], [-2, 2]], "seed": 3, "budget": 10, "maximize": true}"#),
            json!({"ok": true})
        );
        assert!(
            s.handle(r#"{"bounds": [[0, 1]]}"#)["error"]
                .as_str()
                .unwrap()
                .contains("already")
        );
        let x = s.handle(r#"{"ask": true}"#)["x"].clone();
        assert_eq!(x.as_array().unwrap().len(), 2);
        assert!(
            s.handle(r#"{"tell": {"x": [0.5], "y": 1}}"#)["error"]
                .as_str()
                .unwrap()
                .contains("expected 2")
        );
        assert!(
            s.handle(r#"{"tell": {"x": [0.5, 3.0], "y": 1}}"#)["error"]
                .as_str()
                .unwrap()
                .contains("outside")
        );
        assert!(
            s.handle(r#"{"tell": {"x": [0.5, 1.0], "y": "a"}}"#)
                .get("error")
                .is_some()
        );
        assert!(
            s.handle(r#"{"best": true}"#)["error"]
                .as_str()
                .unwrap()
                .contains("nothing told")
        );
        assert_eq!(
            s.handle(&format!(r#"{{"tell": {{"x": {x}, "y": 2.5}}}}"#)),
            json!({"ok": true})
        );
        assert_eq!(s.handle(r#"{"best": true}"#), json!({"x": x, "y": 2.5}));
        assert!(s.handle(r#"{"frobnicate": 1}"#).get("error").is_some());
    }
}
