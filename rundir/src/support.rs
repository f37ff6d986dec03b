//! The optimizer's request for a new support height on a real robot: before each trial whose
//! support differs from the one before, `optimizer --confirm-support` prints one line
//! `{"support_request": {"trial": N, "support_cm": C}}` on its stdout and waits for `ok` or
//! `stop` on its stdin; `slimdog run` shows it to the operator. Every other stdout line is the
//! optimizer's log.

use serde::{Deserialize, Serialize};

/// One request.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SupportRequest {
    /// The trial that will run at it.
    pub trial: u32,
    /// The support height, cm (None: no rope).
    pub support_cm: Option<f64>,
}

/// The line's one key.
#[derive(Serialize, Deserialize)]
struct Line {
    support_request: SupportRequest,
}

impl SupportRequest {
    /// The request of `trial` at `support_m` (m; None: no rope).
    pub fn new(trial: u32, support_m: Option<f64>) -> Self {
        Self {
            trial,
            support_cm: support_m.map(|m| m * 100.0),
        }
    }

    /// The support height, m.
    pub fn support_m(&self) -> Option<f64> {
        self.support_cm.map(|cm| cm / 100.0)
    }

    /// The stdout line (no line end).
    pub fn to_line(&self) -> String {
        serde_json::to_string(&Line {
            support_request: *self,
        })
        .unwrap_or_default()
    }

    /// The request a stdout line holds, if it holds one.
    pub fn parse_line(line: &str) -> Option<Self> {
        serde_json::from_str::<Line>(line)
            .ok()
            .map(|l| l.support_request)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_reads_back_and_a_log_line_is_none() {
        let r = SupportRequest::new(3, Some(0.325));
        let line = r.to_line();
        assert_eq!(line, r#"{"support_request":{"trial":3,"support_cm":32.5}}"#);
        assert_eq!(SupportRequest::parse_line(&line), Some(r));
        assert_eq!(SupportRequest::parse_line("optimizer: trial 3"), None);
        let none = SupportRequest::new(4, None);
        assert_eq!(SupportRequest::parse_line(&none.to_line()), Some(none));
    }
}
