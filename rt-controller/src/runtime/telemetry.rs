//! One tick's telemetry sample: the controller's, completed with what only the runtime knows
//! (the deadline, the lateness, the last tick's compute time, the link's counts).

use slimdog_protocol::shm::Telemetry;

use super::{Bus, Runtime};
use crate::clock::{Clock, Micros};
use crate::controller::sat_u32;
use crate::device::Device;

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Publish the tick of `deadline`, woken `lateness` late.
    pub(super) fn publish_telemetry(
        &mut self,
        mut sample: Telemetry,
        deadline: Micros,
        lateness: Micros,
    ) {
        sample.deadline_us = deadline;
        sample.lateness_us = sat_u32(lateness);
        sample.compute_us = sat_u32(self.last_compute_us);
        sample.link_errors_total = sat_u32(self.device.decoder_stats().errors());
        sample.round_trip_us = sat_u32(self.last_round_trip_us);
        self.bus.publish_telemetry(&sample);
    }
}
