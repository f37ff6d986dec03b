//! The simulated robot. Filled by the simulator issue.
