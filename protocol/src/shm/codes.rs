//! The enumerations that the payloads carry as `u32` codes: a trial's phase, a trial's end, the
//! controller's state, the cause of a stall and a plan's kind. Each lists its variants once, in
//! a [`code_enum!`] invocation that generates the enum and its code and name conversions.

#[cfg(doc)]
use super::{EpisodeSummary, Telemetry, TrialPlan};

/// An enumeration carried as a `u32` code, from one list of its variants.
///
/// The invocation is the enum's attributes and name, then `const ALL;` and `fn from_code;`
/// (optionally `fn name;`), each after its doc comment, then the variants with their doc
/// comments and attributes as `Variant = code,` (with `fn name;`: `Variant = code => "name",`).
/// It generates the `#[repr(u32)]` enum (`variant as u32` is its code), `ALL` (every variant, in
/// the order listed), `from_code(u32) -> Option<Self>` and, with `fn name;`, `name(self)`.
macro_rules! code_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $Enum:ident {
            $(#[$all_doc:meta])*
            const ALL;
            $(#[$from_doc:meta])*
            fn from_code;
            $(#[$name_doc:meta])*
            fn name;
            $( $(#[$variant_meta:meta])* $Variant:ident = $code:literal => $text:literal, )+
        }
    ) => {
        code_enum! {
            $(#[$meta])*
            $vis enum $Enum {
                $(#[$all_doc])*
                const ALL;
                $(#[$from_doc])*
                fn from_code;
                $( $(#[$variant_meta])* $Variant = $code, )+
            }
        }

        impl $Enum {
            $(#[$name_doc])*
            pub fn name(self) -> &'static str {
                match self {
                    $( $Enum::$Variant => $text, )+
                }
            }
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis enum $Enum:ident {
            $(#[$all_doc:meta])*
            const ALL;
            $(#[$from_doc:meta])*
            fn from_code;
            $( $(#[$variant_meta:meta])* $Variant:ident = $code:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[repr(u32)]
        $vis enum $Enum {
            $( $(#[$variant_meta])* $Variant = $code, )+
        }

        impl $Enum {
            $(#[$all_doc])*
            pub const ALL: [$Enum; [$(stringify!($Variant)),+].len()] = [$($Enum::$Variant),+];

            $(#[$from_doc])*
            pub fn from_code(code: u32) -> Option<Self> {
                Self::ALL.into_iter().find(|v| *v as u32 == code)
            }
        }
    };
}

code_enum! {
    /// Where the controller is in a trial, in [`Telemetry::trial_phase`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum TrialPhase {
        /// Every phase, in code order.
        const ALL;
        /// The phase of a code, if it is one.
        fn from_code;
        /// No trial: holding the standing pose and waiting for a plan.
        Idle = 0,
        /// Standing at the new support height before the trot.
        Settle = 1,
        /// Trotting in place; the fitness is measured over this phase.
        Trot = 2,
        /// Standing after the trot.
        Rest = 3,
        /// Safe stop: standing pose then servos disabled, until re-armed.
        SafeStop = 4,
    }
}

code_enum! {
    /// Why a trial ended, in [`EpisodeSummary::end_reason`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum TrialEnd {
        /// Every reason, in code order.
        const ALL;
        /// The reason of a code, if it is one.
        fn from_code;
        /// A short name for logs, CSV and JSON (`host-stall`, ...).
        fn name;
        /// It ran its full time: score it.
        Completed = 0 => "completed",
        /// The PC stalled (the loop woke more than a period late) and the answers went stale: the
        /// controller held the standing pose. Run the trial again.
        HostStall = 1 => "host-stall",
        /// Answers arrived, but late (their round trip beyond the stale limit): the transport (USB
        /// adapter, driver) is slow. Run it again.
        SlowTransport = 2 => "slow-transport",
        /// The device went silent while the controller was on time: the link is lost.
        LinkLoss = 3 => "link-loss",
        /// The device reset (its clock went backwards, or its servos went off by themselves).
        DeviceReset = 4 => "device-reset",
        /// The device's command watchdog tripped (its servos are limp).
        DeviceWatchdog = 5 => "device-watchdog",
        /// The device refused the plan's support height: the trial did not run at the planned
        /// support.
        SupportRefused = 6 => "support-refused",
        /// The controller was asked to stop during the trial (SIGINT/SIGTERM, or the operator's
        /// stand in `slimdog drive`).
        Terminated = 7 => "terminated",
        /// The serial port failed (unplugged, the simulator gone).
        LinkFailed = 8 => "link-failed",
        /// The gauge gave no new sample for `[checks] gauge_stale_s`, or fewer than
        /// `gauge_min_sample_share` of those expected in the trot (the HX711's DOUT/SCK wiring).
        GaugeSilent = 9 => "gauge-silent",
        /// The gauge's raw reading did not change for `gauge_stuck_samples` samples: a live load
        /// cell always shows a few counts of noise (an unplugged amplifier, an open or shorted
        /// input).
        GaugeStuck = 10 => "gauge-stuck",
        /// The gauge read near zero while the rope was known to be loaded (standing at a support
        /// that stretches it): a shorted or unplugged bridge, a load cell out of the rope.
        GaugeDead = 11 => "gauge-dead",
        /// The gauge's reading sat at the end of its ADC's range.
        GaugeSaturated = 12 => "gauge-saturated",
        /// The IMU gave no new sample for `[checks] imu_stale_s`, or the device flagged it failed
        /// (its I²C bus timed out).
        ImuSilent = 13 => "imu-silent",
        /// The robot fell: tilted past `[falls] tilt_deg` for `tilt_s`. Scored by the fall policy.
        FallTilted = 14 => "fall-tilted",
        /// The robot fell: turned upside down. Scored by the fall policy.
        FallInverted = 15 => "fall-inverted",
        /// The robot fell into its rope: the gauge held most of the weight where standing would
        /// not. Scored by the fall policy.
        FallOnRope = 16 => "fall-on-rope",
        /// The robot fell: its stance corrections stayed at their bound. Scored by the fall policy.
        FallSaturated = 17 => "fall-saturated",
    }
}

code_enum! {
    /// What the controller is doing, in [`Telemetry::control_state`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum ControlState {
        /// Every state, in code order.
        const ALL;
        /// The state of a code, if it is one.
        fn from_code;
        /// Running the trial's phases (or standing between trials).
        Running = 0,
        /// The answers went stale: the gait is frozen and the standing pose held through the rate
        /// limiter until enough fresh answers come in a row.
        Holding = 1,
        /// A stop: ramping to standing, holding it, then disabling the servos.
        Stopping = 2,
        /// Servos disabled.
        Limp = 3,
    }
}

code_enum! {
    /// What a run of stale ticks is attributed to, in [`Telemetry::stall_cause`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub enum StallCause {
        /// Every cause, in code order.
        const ALL;
        /// The cause of a code, if it is one.
        fn from_code;
        /// A short name (`host-stall`, ...).
        fn name;
        /// No stale ticks.
        #[default]
        None = 0 => "none",
        /// The controller itself woke more than a period late just before the answers went missing.
        HostStall = 1 => "host-stall",
        /// Answers came, late: their round trips exceeded a period.
        SlowTransport = 2 => "slow-transport",
        /// Silence while the controller was on time.
        LinkLoss = 3 => "link-loss",
    }
}

code_enum! {
    /// What a plan asks for, in [`TrialPlan::kind`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum PlanKind {
        /// Every kind, in code order.
        const ALL;
        /// The kind of a code, if it is one.
        fn from_code;
        /// A trial of the search: evaluate these parameters and report the fitness.
        Search = 0,
        /// The paper's P3: re-run the best parameters of the first trials at the final support.
        Replay = 1,
        /// The experiment is over: hold the standing pose, then stop.
        Done = 2,
        /// The operator's console (`slimdog drive`): trot these parameters. Sent again with the
        /// same trial and run id while that trial trots, it changes the parameters in place (the
        /// gait's phase goes on); with another trial index it waits for the running trial to end.
        Drive = 3,
        /// The operator's console: end the running drive trial (not scored) and stand.
        Stand = 4,
    }
}

impl TrialEnd {
    /// Whether the robot fell: the trial is scored (by the fall policy) and learnt from.
    pub fn fall(self) -> bool {
        matches!(
            self,
            TrialEnd::FallTilted
                | TrialEnd::FallInverted
                | TrialEnd::FallOnRope
                | TrialEnd::FallSaturated
        )
    }

    /// Whether the trial is scored: it ran its time, or the robot fell.
    pub fn scored(self) -> bool {
        self == TrialEnd::Completed || self.fall()
    }

    /// Whether a sensor failed: the trial says nothing about its parameters (it is not scored,
    /// not counted against them) and the run stops until the operator has fixed the sensor.
    pub fn sensor_fault(self) -> bool {
        matches!(
            self,
            TrialEnd::GaugeSilent
                | TrialEnd::GaugeStuck
                | TrialEnd::GaugeDead
                | TrialEnd::GaugeSaturated
                | TrialEnd::ImuSilent
        )
    }

    /// Whether the same plan may simply be run again: a hold that the controller came back
    /// from (a stall, slow answers, a link that went silent and came back before the device's
    /// watchdog). A refused support would be refused again; the others stop the controller.
    pub fn retryable(self) -> bool {
        matches!(
            self,
            TrialEnd::HostStall | TrialEnd::SlowTransport | TrialEnd::LinkLoss
        )
    }
}

impl StallCause {
    /// The trial end this cause gives an interrupted trial.
    pub fn trial_end(self) -> TrialEnd {
        match self {
            StallCause::None | StallCause::HostStall => TrialEnd::HostStall,
            StallCause::SlowTransport => TrialEnd::SlowTransport,
            StallCause::LinkLoss => TrialEnd::LinkLoss,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        for p in [TrialPhase::Idle, TrialPhase::Trot, TrialPhase::SafeStop] {
            assert_eq!(TrialPhase::from_code(p as u32), Some(p));
        }
        assert_eq!(TrialPhase::from_code(99), None);
        for k in [
            PlanKind::Search,
            PlanKind::Replay,
            PlanKind::Done,
            PlanKind::Drive,
            PlanKind::Stand,
        ] {
            assert_eq!(PlanKind::from_code(k as u32), Some(k));
        }
        assert_eq!(PlanKind::from_code(7), None);
    }

    /// What `code_enum!` generates: every variant in `ALL` once, in code order from 0, back from
    /// its code; every name its own.
    #[test]
    fn every_variant_is_listed_with_its_code_and_its_own_name() {
        fn check<T: Copy + PartialEq + std::fmt::Debug>(
            all: &[T],
            code: fn(T) -> u32,
            from_code: fn(u32) -> Option<T>,
        ) {
            for (i, v) in all.iter().enumerate() {
                assert_eq!(code(*v) as usize, i, "{v:?}");
                assert_eq!(from_code(code(*v)), Some(*v));
            }
            assert_eq!(from_code(all.len() as u32), None);
        }
        check(&TrialPhase::ALL, |v| v as u32, TrialPhase::from_code);
        check(&TrialEnd::ALL, |v| v as u32, TrialEnd::from_code);
        check(&ControlState::ALL, |v| v as u32, ControlState::from_code);
        check(&StallCause::ALL, |v| v as u32, StallCause::from_code);
        check(&PlanKind::ALL, |v| v as u32, PlanKind::from_code);
        for names in [
            TrialEnd::ALL.map(TrialEnd::name).to_vec(),
            StallCause::ALL.map(StallCause::name).to_vec(),
        ] {
            let mut unique = names.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(unique.len(), names.len(), "{names:?}");
        }
        assert_eq!(TrialEnd::FallOnRope.name(), "fall-on-rope");
        assert_eq!(StallCause::default(), StallCause::None);
    }
}
