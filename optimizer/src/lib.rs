//! Bayesian optimisation with a Gaussian process and the upper confidence bound, for the five
//! controller parameters of the paper (and any box): [`gp`] is the surrogate, [`bo`] the ask/tell
//! optimiser, [`journal`] the run's record on disk, [`daemon`] the process that talks to the
//! controller over iceoryx2, [`asktell`] the JSON-lines mode.

pub mod acq;
pub mod asktell;
pub mod bench;
pub mod bo;
pub mod daemon;
pub mod gp;
mod lbfgs;
pub use slimdog_rundir::identity;
pub use slimdog_rundir::journal;
pub mod warp;
