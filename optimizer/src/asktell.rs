//! The JSON-lines ask/tell mode: one JSON object per line in, one per line out, so any language
//! (and any benchmark harness) can drive the optimiser.
//!
//! ```text
//! {"bounds": [[lo, hi], ...], "seed": S, "budget": B, "maximize": true}
//!     -> {"ok": true, "maximize": true, "acquisition": "budget", "output_warping": "yeo-johnson", "budget": B}
//! {"ask": true}                      -> {"x": [...], "policy": "log-ei", "model": {...}}
//! {"tell": {"x": [...], "y": 1.23}}  -> {"ok": true}
//! {"best": true}                     -> {"x": [...], "y": 1.23, "best_mean": {"x": [...], "y": ..., "mean": ...}}
//! ```
//!
//! - The direction: `"maximize": false` or `"minimize": true`; with neither the session
//!   maximises, and the reply to the init line says so (`"maximize": true`).
//! - Optional settings: `kernel`, `acquisition` ("budget", the default, or "log-ei", "ucb"),
//!   `kappa`, `kappa_schedule`, `initial_design`, `initial_points` (at least 1),
//!   `hyper_restarts`, `hp_period`, `candidates`, `output_warping` ("yeo-johnson", the default, or "none").
//!   The budget-aware default needs `budget` to end on the best posterior mean; without it, it
//!   is log-EI throughout.
//! - `ask` replies with the point, the step's policy and, past the initial design, the fitted
//!   model (lengthscales, signal and noise variances, likelihood evaluations of the fit).
//!   Asking again without a tell asks the same point: `ask` is a function of the told
//!   observations, not a queue of pending points.
//! - `best` is the best observed point (raw y) and, as `best_mean`, the tried point with the
//!   best posterior mean (the recommendation under noise).
//!
//! Anything malformed (a blank line too) answers `{"error": "..."}` on that line and changes
//! nothing.

use serde::Deserialize;
use serde_json::{Value, json};
use slimdog_config::{Acquisition, InitialDesign, KappaSchedule, Kernel, OutputWarping};

use crate::bo::{BoConfig, Optimizer};

/// The first line.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Init {
    bounds: Vec<[f64; 2]>,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    budget: Option<u32>,
    #[serde(default)]
    maximize: Option<bool>,
    #[serde(default)]
    minimize: Option<bool>,
    #[serde(default)]
    kernel: Option<Kernel>,
    #[serde(default)]
    acquisition: Option<Acquisition>,
    #[serde(default)]
    output_warping: Option<OutputWarping>,
    #[serde(default)]
    hp_period: Option<u32>,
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
    pub budget: Option<u32>,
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
        if line.trim().is_empty() {
            return error("blank line: expected a JSON object");
        }
        let value: Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(e) => return error(format!("not JSON: {e}")),
        };
        let Some(obj) = value.as_object() else {
            return error("expected a JSON object");
        };
        if obj.contains_key("bounds") {
            return self.init(value);
        }
        let Some(opt) = self.optimizer.as_mut() else {
            return error("not initialised: the first line must give the bounds");
        };
        if obj.len() != 1 {
            return error("expected one of {\"ask\": true}, {\"tell\": {...}}, {\"best\": true}");
        }
        if obj.get("ask") == Some(&Value::Bool(true)) {
            return ask(opt);
        }
        if obj.get("best") == Some(&Value::Bool(true)) {
            return best(opt);
        }
        if let Some(t) = obj.get("tell") {
            return tell(opt, t);
        }
        error("expected one of {\"ask\": true}, {\"tell\": {...}}, {\"best\": true}")
    }

    /// Answer the init line `value` (the one with the bounds): start the optimiser, or say why
    /// not (a second init line, a malformed one, contradicting directions, refused settings).
    fn init(&mut self, value: Value) -> Value {
        if self.optimizer.is_some() {
            return error("already initialised");
        }
        let init: Init = match serde_json::from_value(value) {
            Ok(i) => i,
            Err(e) => return error(format!("bad init line: {e}")),
        };
        let maximize = match (init.maximize, init.minimize) {
            (Some(a), Some(b)) if a == b => {
                return error(format!(
                    "\"maximize\": {a} and \"minimize\": {b} contradict each other"
                ));
            }
            (Some(a), _) => a,
            (None, Some(b)) => !b,
            (None, None) => true,
        };
        let budget = init.budget;
        let cfg = init.config(maximize);
        let acquisition = serde_json::to_value(cfg.acquisition).unwrap_or(Value::Null);
        let warping = serde_json::to_value(cfg.output_warping).unwrap_or(Value::Null);
        match Optimizer::new(cfg) {
            Ok(o) => {
                self.optimizer = Some(o);
                self.budget = budget;
                json!({
                    "ok": true,
                    "maximize": maximize,
                    "acquisition": acquisition,
                    "output_warping": warping,
                    "budget": budget,
                })
            }
            Err(e) => error(e),
        }
    }
}

impl Init {
    /// The optimiser's configuration: the bounds, seed and budget, the direction `maximize`,
    /// and each optional setting the line gives over the default.
    fn config(self, maximize: bool) -> BoConfig {
        let mut cfg = BoConfig::new(self.bounds, self.seed);
        cfg.maximize = maximize;
        cfg.budget = self.budget;
        if let Some(a) = self.acquisition {
            cfg.acquisition = a;
        }
        if let Some(w) = self.output_warping {
            cfg.output_warping = w;
        }
        if let Some(p) = self.hp_period {
            cfg.hp_period = p;
        }
        if let Some(k) = self.kernel {
            cfg.kernel = k;
        }
        if let Some(k) = self.kappa {
            cfg.kappa = k;
        }
        if let Some(k) = self.kappa_schedule {
            cfg.kappa_schedule = k;
        }
        if let Some(d) = self.initial_design {
            cfg.initial_design = d;
        }
        if let Some(n) = self.initial_points {
            cfg.initial_points = n;
        }
        if let Some(n) = self.hyper_restarts {
            cfg.hyper_restarts = n;
        }
        if let Some(n) = self.candidates {
            cfg.candidates = n;
        }
        cfg
    }
}

/// Answer `{"ask": true}`: the next point, its policy and, past the initial design, the
/// fitted model (with UCB's kappa, and `repeat` when it is a point already asked).
fn ask(opt: &mut Optimizer) -> Value {
    match opt.ask(None) {
        Ok(s) => {
            let mut reply = json!({ "x": s.x, "policy": s.policy });
            if let Some(m) = &s.model {
                reply["model"] = serde_json::to_value(m).unwrap_or(Value::Null);
            }
            if s.policy == "ucb" {
                reply["kappa"] = json!(s.kappa);
            }
            if s.repeat {
                reply["repeat"] = json!(true);
            }
            reply
        }
        Err(e) => error(e),
    }
}

/// Answer `{"best": true}`: the best observed point and the tried point with the best
/// posterior mean.
fn best(opt: &mut Optimizer) -> Value {
    match opt.best() {
        Some((x, y)) => {
            let mut reply = json!({ "x": x, "y": y });
            match opt.best_mean(opt.len()) {
                Ok(Some(r)) => {
                    reply["best_mean"] = json!({ "x": r.x, "y": r.y, "mean": r.mean });
                }
                Ok(None) => {}
                Err(e) => reply["best_mean_error"] = json!(e.to_string()),
            }
            reply
        }
        None => error("nothing told yet"),
    }
}

/// Answer `{"tell": t}`: record the observation, or say why it is refused.
fn tell(opt: &mut Optimizer, t: &Value) -> Value {
    let tell: Tell = match serde_json::from_value(t.clone()) {
        Ok(t) => t,
        Err(e) => return error(format!("bad tell: {e}")),
    };
    match opt.tell(&tell.x, None, tell.y) {
        Ok(()) => json!({ "ok": true }),
        Err(e) => error(e),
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
        assert!(
            s.handle("   ")["error"]
                .as_str()
                .unwrap()
                .contains("blank line")
        );
        assert!(
            s.handle(r#"{"bounds": [[0, 1]], "initial_points": 0}"#)["error"]
                .as_str()
                .unwrap()
                .contains("initial_points"),
            "no initial point: refused at init, not at every ask"
        );
        assert!(
            s.handle(r#"{"bounds": [[0, 1]], "maximize": true, "minimize": true}"#)["error"]
                .as_str()
                .unwrap()
                .contains("contradict")
        );
        assert_eq!(
            s.handle(r#"{"bounds": [[0, 1], [-2, 2]], "seed": 3, "budget": 10, "maximize": true}"#),
            json!({"ok": true, "maximize": true, "acquisition": "budget", "output_warping": "yeo-johnson", "budget": 10})
        );
        assert!(
            s.handle(r#"{"bounds": [[0, 1]]}"#)["error"]
                .as_str()
                .unwrap()
                .contains("already")
        );
        let x = s.handle(r#"{"ask": true}"#)["x"].clone();
        assert_eq!(x.as_array().unwrap().len(), 2);
        assert_eq!(s.handle(r#"{"ask": true}"#)["x"], x, "two asks, one point");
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
        let best = s.handle(r#"{"best": true}"#);
        assert_eq!((&best["x"], &best["y"]), (&x, &json!(2.5)));
        assert_eq!(best["best_mean"]["x"], x);
        assert!(s.handle(r#"{"frobnicate": 1}"#).get("error").is_some());
        // Past the initial design the reply carries the model.
        for i in 0..6 {
            let x = s.handle(r#"{"ask": true}"#)["x"].clone();
            let y = f64::from(i);
            s.handle(&format!(r#"{{"tell": {{"x": {x}, "y": {y}}}}}"#));
        }
        let a = s.handle(r#"{"ask": true}"#);
        assert_eq!(a["policy"], "log-ei");
        assert_eq!(a["model"]["lengthscales"].as_array().unwrap().len(), 2);
        assert!(a["model"]["evaluations"].as_u64().unwrap() > 0);
    }

    #[test]
    fn a_minimize_harness_is_understood_and_the_default_said() {
        let mut s = Session::new();
        assert_eq!(
            s.handle(r#"{"bounds": [[0, 1]], "minimize": true}"#)["maximize"],
            false
        );
        let mut s = Session::new();
        assert_eq!(s.handle(r#"{"bounds": [[0, 1]]}"#)["maximize"], true);
    }
}
