//! The 200 Hz controller. Filled by the controller issue.
