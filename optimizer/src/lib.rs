//! The Bayesian optimiser. Filled by the optimizer issue.
