//! The time series of the recording, one table per payload: each row names the entity it is an
//! instance of, the payload field it reads, its name in the viewer's legend and how to read it.
//! Rows of one entity form one multi-instance `Scalars` entity (one pair of time columns for all
//! of them); the legend's names are logged once, statically, from the same rows. A payload field
//! that is not a series is either a timeline or listed, with the reason, as not recorded, so
//! that every field of [`Telemetry`] is accounted for (tested against [`Telemetry::FIELDS`]).

use slimdog_config::{Joint, Leg, RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::{GroundTruth, Telemetry};

/// How a series is read from a sample.
type Read<T> = Box<dyn Fn(&T) -> f64 + Send + Sync>;

/// One scalar series.
pub struct Series<T> {
    /// The payload field it reads.
    pub field: &'static str,
    /// Its name in the legend.
    pub name: String,
    read: Read<T>,
}

impl<T> std::fmt::Debug for Series<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Series")
            .field("field", &self.field)
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl<T> Series<T> {
    /// Its value in `sample`.
    pub fn value(&self, sample: &T) -> f64 {
        (self.read)(sample)
    }
}

/// How often a group is recorded by default (`--full-rate` records every sample of each).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rate {
    /// Every sample it takes (the gauge's own 80 Hz).
    Every,
    /// At the bridge's series rate (50 Hz by default: the servos take a new command at 50 Hz,
    /// and a 0.5 s trot cycle is drawn with 25 points).
    Series,
    /// At the bridge's status rate (10 Hz by default: counters and states that change rarely).
    Status,
}

/// The series of one entity.
#[derive(Debug)]
pub struct Group<T> {
    /// The entity path.
    pub entity: &'static str,
    /// Logged only for the samples this accepts (the gauge: only when its sample is new);
    /// `None`: every sample.
    pub when: Option<fn(&T) -> bool>,
    /// How often it is recorded.
    pub rate: Rate,
    /// The instances, in order.
    pub series: Vec<Series<T>>,
}

impl<T> Group<T> {
    fn add(
        &mut self,
        field: &'static str,
        name: impl Into<String>,
        read: impl Fn(&T) -> f64 + Send + Sync + 'static,
    ) -> &mut Self {
        self.series.push(Series {
            field,
            name: name.into(),
            read: Box::new(read),
        });
        self
    }

    /// Whether `sample` goes into this entity.
    pub fn takes(&self, sample: &T) -> bool {
        self.when.is_none_or(|w| w(sample))
    }
}

/// The series of one payload.
#[derive(Debug)]
pub struct Table<T> {
    /// The entities, in the order they are sent.
    pub groups: Vec<Group<T>>,
    /// Fields that become timelines, with the timeline's name.
    pub timelines: &'static [(&'static str, &'static str)],
    /// Fields deliberately not recorded, with the reason.
    pub not_recorded: &'static [(&'static str, &'static str)],
}

impl<T> Table<T> {
    fn group(
        &mut self,
        entity: &'static str,
        rate: Rate,
        when: Option<fn(&T) -> bool>,
    ) -> &mut Group<T> {
        self.groups.push(Group {
            entity,
            when,
            rate,
            series: Vec::new(),
        });
        let last = self.groups.len() - 1;
        &mut self.groups[last]
    }

    /// Every payload field the table accounts for (as a series, a timeline or not recorded).
    pub fn fields(&self) -> impl Iterator<Item = &str> + '_ {
        self.groups
            .iter()
            .flat_map(|g| g.series.iter().map(|s| s.field))
            .chain(self.timelines.iter().map(|(f, _)| *f))
            .chain(self.not_recorded.iter().map(|(f, _)| *f))
    }
}

/// `FL hip pitch`, ... for joint index `j` (3 * leg + joint).
pub fn joint_name(j: usize) -> String {
    let leg = Leg::ALL[j / 3];
    let joint = match Joint::ALL[j % 3] {
        Joint::HipRoll => "hip roll",
        Joint::HipPitch => "hip pitch",
        Joint::Knee => "knee",
    };
    format!("{leg:?} {joint}")
}

/// The telemetry series: every control tick on the `tick` and `device_time` timelines.
pub fn telemetry() -> Table<Telemetry> {
    let mut t: Table<Telemetry> = Table {
        groups: Vec::new(),
        timelines: &[("tick", "tick"), ("device_time_us", "device_time")],
        not_recorded: &[
            (
                "deadline_us",
                "the controller's own clock; lateness_us is what it tells",
            ),
            (
                "accel_m_s2",
                "the raw IMU at 200 Hz; the attitude and rates estimated from it are recorded",
            ),
            (
                "gyro_rad_s",
                "the raw IMU at 200 Hz; the attitude and rates estimated from it are recorded",
            ),
            (
                "pulse_us",
                "joint_cmd_rad through the servo calibration of the robot description",
            ),
            (
                "gauge_new",
                "decides which ticks carry telemetry/gauge_force_n",
            ),
        ],
    };
    telemetry_motion(&mut t);
    telemetry_status(&mut t);
    t
}

/// The telemetry's attitude, rope force and joint commands: what the robot does.
fn telemetry_motion(t: &mut Table<Telemetry>) {
    t.group("telemetry/attitude", Rate::Series, None)
        .add("roll_rad", "roll_rad", |s| f64::from(s.roll_rad))
        .add("pitch_rad", "pitch_rad", |s| f64::from(s.pitch_rad))
        .add("roll_rate_rad_s", "roll_rate_rad_s", |s| {
            f64::from(s.roll_rate_rad_s)
        })
        .add("pitch_rate_rad_s", "pitch_rate_rad_s", |s| {
            f64::from(s.pitch_rate_rad_s)
        });
    t.group(
        "telemetry/gauge_force_n",
        Rate::Every,
        Some(|s| s.gauge_new == 1),
    )
    .add("gauge_force_n", "gauge_force_n", |s| {
        f64::from(s.gauge_force_n)
    });
    let joints = t.group("telemetry/joints_cmd_rad", Rate::Series, None);
    for j in 0..SERVO_COUNT {
        joints.add(
            "joint_cmd_rad",
            format!("{} cmd", joint_name(j)),
            move |s| f64::from(s.joint_cmd_rad[j]),
        );
    }
}

/// The telemetry's loop health and controller state, at the status rate.
fn telemetry_status(t: &mut Table<Telemetry>) {
    // Each entity costs its own time and row-id columns on every tick: what is read together
    // (the loop's health; what the controller is doing) shares one.
    t.group("telemetry/health", Rate::Status, None)
        .add("lateness_us", "lateness_us", |s| f64::from(s.lateness_us))
        .add("compute_us", "compute_us", |s| f64::from(s.compute_us))
        .add("round_trip_us", "round_trip_us", |s| {
            f64::from(s.round_trip_us)
        })
        .add("stale_total", "stale_total", |s| f64::from(s.stale_total))
        .add("overruns_total", "overruns_total", |s| {
            f64::from(s.overruns_total)
        })
        .add("holds_total", "holds_total", |s| f64::from(s.holds_total))
        .add("rejected_samples_total", "rejected_samples_total", |s| {
            f64::from(s.rejected_samples_total)
        })
        .add("link_errors_total", "link_errors_total", |s| {
            f64::from(s.link_errors_total)
        })
        .add("device_rx_errors", "device_rx_errors", |s| {
            f64::from(s.device_rx_errors)
        })
        .add("device_clamps_total", "device_clamps_total", |s| {
            f64::from(s.device_clamps_total)
        });
    t.group("telemetry/state", Rate::Status, None)
        .add("gait_phase", "gait_phase", |s| f64::from(s.gait_phase))
        .add("trial", "trial", |s| f64::from(s.trial))
        .add("trial_phase", "trial_phase", |s| f64::from(s.trial_phase))
        .add("control_state", "control_state", |s| {
            f64::from(s.control_state)
        })
        .add("stall_cause", "stall_cause", |s| f64::from(s.stall_cause))
        .add("servos_enabled", "servos_enabled", |s| {
            f64::from(s.servos_enabled)
        })
        .add("stance_mask", "stance_mask", |s| f64::from(s.stance_mask))
        .add("stale", "stale", |s| f64::from(s.stale));
}

/// The ground-truth series: every sample on the `device_time` timeline only (the simulator's
/// own time; a controller tick would be another process's, and stale).
pub fn truth(robot: &RobotConfig) -> Table<GroundTruth> {
    let mut t: Table<GroundTruth> = Table {
        groups: Vec::new(),
        timelines: &[("device_time_us", "device_time")],
        not_recorded: &[
            ("step", "counts lost samples"),
            ("body_position_m", "the body's Transform3D in the 3-D scene"),
            (
                "body_orientation_xyzw",
                "the body's Transform3D in the 3-D scene",
            ),
            ("body_velocity_m_s", "not recorded"),
            ("body_angular_velocity_rad_s", "not recorded"),
            ("foot_contact", "the feet's colours in the 3-D scene"),
            ("support_height_m", "rig/support_height in the 3-D scene"),
            (
                "has_support",
                "rig/support_height and rig/rope in the 3-D scene",
            ),
            (
                "servos_enabled",
                "telemetry/state has the controller's view",
            ),
            ("rope_line_count", "the rig of the robot description"),
            ("reserved", "reserved"),
        ],
    };
    t.group("truth/cog_height_m", Rate::Series, None)
        .add("cog_height_m", "cog_height_m", |g| g.cog_height_m);
    // The force the gauge feels, then each line's tension: one entity, one time column.
    let lines = t.group("truth/rope_force_n", Rate::Series, None).add(
        "rope_force_n",
        "rope_force_n",
        |g| g.rope_force_n,
    );
    let names =
        robot.rig.ropes.iter().flat_map(|rope| {
            (0..rope.lines.len()).map(move |k| format!("{} {k} tension", rope.name))
        });
    for (k, name) in names.enumerate().take(slimdog_protocol::MAX_ROPE_LINES) {
        lines.add("rope_line_tension_n", name, move |g| {
            f64::from(g.rope_line_tension_n[k])
        });
    }
    let joints = t.group("truth/joints_rad", Rate::Series, None);
    for j in 0..SERVO_COUNT {
        joints.add("joint_angles_rad", joint_name(j), move |g| {
            f64::from(g.joint_angles_rad[j])
        });
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// Chosen over a destructuring `let Telemetry { .. }` in the bridge: a field list from the
    /// protocol crate (itself tested against the struct there) lets this test say which field
    /// is missing, and a field may be accounted for as not recorded, with its reason, without
    /// code that pretends to use it.
    #[test]
    fn the_telemetry_table_covers_every_field_of_telemetry() {
        let table = telemetry();
        let covered: BTreeSet<&str> = table.fields().collect();
        let missing: Vec<&&str> = Telemetry::FIELDS
            .iter()
            .filter(|f| !covered.contains(**f))
            .collect();
        assert!(
            missing.is_empty(),
            "Telemetry fields neither recorded, a timeline nor listed as not recorded by the bridge: {missing:?}"
        );
        let unknown: Vec<&&str> = covered
            .iter()
            .filter(|f| !Telemetry::FIELDS.contains(f))
            .collect();
        assert!(unknown.is_empty(), "no such Telemetry field: {unknown:?}");
    }

    #[test]
    fn series_read_the_field_they_name() {
        // Each series reads a distinct marker placed in the field it names.
        let s = Telemetry {
            roll_rad: 0.5,
            gauge_force_n: 7.25,
            joint_cmd_rad: std::array::from_fn(|j| j as f32 * 0.125),
            stale_total: 3,
            ..Default::default()
        };
        let t = telemetry();
        let find = |name: &str| {
            t.groups
                .iter()
                .flat_map(|g| &g.series)
                .find(|x| x.name == name)
                .map(|x| x.value(&s))
        };
        assert_eq!(find("roll_rad"), Some(0.5));
        assert_eq!(find("gauge_force_n"), Some(7.25));
        assert_eq!(find("FL knee cmd"), Some(0.25));
        assert_eq!(find("RR knee cmd"), Some(11.0 * 0.125));
        assert_eq!(find("stale_total"), Some(3.0));
        let names: BTreeSet<&str> = t
            .groups
            .iter()
            .flat_map(|g| g.series.iter().map(|x| x.name.as_str()))
            .collect();
        let count: usize = t.groups.iter().map(|g| g.series.len()).sum();
        assert_eq!(names.len(), count, "series names are unique");
    }
}
