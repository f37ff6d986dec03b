//! Slimdog as math. Filled by the controller issue.
