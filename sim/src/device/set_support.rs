//! The rig's answer to a SetSupport request, one for both devices: the Rust device model
//! ([`Device`]) answers it and acknowledges it itself; around the emulated firmware
//! (`crate::firmware`) the rig does the same while the firmware only acknowledges it. Also the
//! re-stand both build a new world with.

use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::wire::{NO_SUPPORT_MM, SetSupport};
use slimdog_robot::ServoMap;

use super::{Device, DeviceError};
use crate::physics::Physics;

/// A device the rig's answer to SetSupport acts on: the Rust device model ([`Device`]) or the
/// rig around the emulated firmware (`crate::firmware`), each with its own world and its own
/// way of standing the robot up again.
pub(crate) trait SupportRig {
    /// Why standing the robot up again failed.
    type Error;
    /// The engine the rope hangs in.
    type World: Physics;
    /// The rig's platform height, m: a support height must be under it.
    fn platform_height_m(&self) -> f64;
    /// Whether the robot is stood up again at each trial's start.
    fn re_stands_each_trial(&self) -> bool;
    /// Stand the robot up again (a new world that goes on from the old one).
    fn stand_up_again(&mut self) -> Result<(), Self::Error>;
    /// The world the rope hangs in.
    fn rig_world(&mut self) -> &mut Self::World;
    /// A trial starts at this instant: what samples or refreshes in phase with it restarts.
    fn trial_starts(&mut self);
}

/// The rig's answer to a SetSupport request, the same for the Rust device model and for the
/// emulated firmware (whose firmware only acknowledges it): a support height under the
/// platform's, or no rope, is taken: the robot is stood up again first if it is to be, then the
/// rope is set to the height, the wear meter marks a new segment and the trial starts. Returns
/// whether it was taken (a refused one changes nothing).
pub(crate) fn answer_set_support<R: SupportRig>(
    rig: &mut R,
    s: &SetSupport,
) -> Result<bool, R::Error> {
    let height = (s.height_mm != NO_SUPPORT_MM).then(|| f64::from(s.height_mm) / 1000.0);
    let ok = height.is_none_or(|h| h < rig.platform_height_m());
    if ok {
        if rig.re_stands_each_trial() {
            rig.stand_up_again()?;
        }
        let world = rig.rig_world();
        world.set_support(height);
        world.mark_wear_segment();
        rig.trial_starts();
    }
    Ok(ok)
}

impl<P: Physics> SupportRig for Device<P> {
    type Error = std::convert::Infallible;
    type World = P;

    fn platform_height_m(&self) -> f64 {
        self.platform_height_m
    }

    fn re_stands_each_trial(&self) -> bool {
        self.re_stand_each_trial
    }

    fn stand_up_again(&mut self) -> Result<(), Self::Error> {
        // A failure here is a bug (the same world was built at start); keep
        // the old world rather than stop answering.
        if let Err(e) = self.re_stand() {
            tracing::error!("{e}");
        }
        Ok(())
    }

    fn rig_world(&mut self) -> &mut P {
        &mut self.world
    }

    fn trial_starts(&mut self) {
        self.align_to_trial_start();
    }
}

/// The robot of `robot` built again, standing at joint angles `standing_q` with the hips
/// `stance_height_m` up, at rest at the rig's centre, going on from `old` (its clock, its wear
/// counters, the operator's hands).
pub(crate) fn stand_again<P: Physics>(
    robot: &RobotConfig,
    servo_map: &ServoMap,
    standing_q: &[f64; SERVO_COUNT],
    stance_height_m: f64,
    old: &P,
) -> Result<P, DeviceError> {
    let mut world = P::build(robot, servo_map.clone(), standing_q, stance_height_m)
        .map_err(|e| DeviceError::Physics(Box::new(e)))?;
    world.continue_from(old);
    Ok(world)
}
