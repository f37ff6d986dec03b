//! The wear ledger's ground-truth part: [`TruthLedger`] cuts the simulator's stream of
//! [`GroundTruth`] samples into trials at each support command and sums each trial's wear
//! from the cumulative [`WearCounters`] into a [`TruthWear`]; the simulator writes one a line
//! to `wear_truth.jsonl` and `slimdog run` joins them to the journal's trials in `wear.csv`.
//! The real-robot part is [`crate::shm::ProxyWear`], in each episode summary.

use serde::{Deserialize, Serialize};

use crate::shm::{GroundTruth, WearCounters};
use crate::wire::SERVO_COUNT;

/// The name of the simulator's ledger file in a run directory.
pub const TRUTH_FILE: &str = "wear_truth.jsonl";

/// The name of the file in which `slimdog run` notes, at each invocation's start, its session
/// number and the journal's trial records before it (one JSON line an invocation).
pub const SESSIONS_FILE: &str = "wear_sessions.jsonl";

/// One line of [`SESSIONS_FILE`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Session {
    /// The invocation (1, 2, ...), as the simulator stamps its segments.
    pub session: u32,
    /// Trial records in the journal when it started: the records after them are its trials.
    pub records_before: usize,
}

/// The ground truth's wear over one segment of the stream: from one support command (a trial's
/// start) to the next, or to the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TruthWear {
    /// The simulator's session: `slimdog run`'s invocation on the run directory that started it
    /// (1, then 2, 3, ... for each resumption), so trials are matched with their own session's
    /// segments (device time starts again with each simulator).
    #[serde(default)]
    pub session: u32,
    /// The segment's number in its session: boundaries before it (support commands and the
    /// servos going off; 0 before the first).
    pub segment: u32,
    /// Device time of the segment's first and last sample, µs.
    pub device_time_us: [u64; 2],
    /// Falls: entries into the fallen state (the body's up axis below the configured angle,
    /// or any part but the feet on the ground) from a recovered one (not fallen for the
    /// configured recovery time: a robot rocking on its side is one fall, not one a touch). A
    /// fall that goes on through a segment boundary is counted in the segment it began in;
    /// a segment that starts upright ends it.
    pub falls: u32,
    /// Device time of the first sample fallen, µs.
    pub first_fall_device_time_us: Option<u64>,
    /// Time spent fallen (tilted past the angle or a part on the ground), s.
    pub fallen_s: f64,
    /// Foot impacts completed.
    pub foot_impacts: u32,
    /// Their summed impulse, N·s.
    pub foot_impact_sum_n_s: f64,
    /// The largest, N·s.
    pub foot_impact_peak_n_s: f64,
    /// Contacts of any other part with the ground.
    pub link_impacts: u32,
    /// Their summed impulse, N·s.
    pub link_impact_sum_n_s: f64,
    /// The largest, N·s.
    pub link_impact_peak_n_s: f64,
    /// Each servo's time at its torque limit, s.
    pub servo_saturated_s: [f64; SERVO_COUNT],
    /// The servos' mechanical work, J.
    pub servo_work_j: f64,
    /// Each servo's thermal load (∫ τ² dt), N²·m²·s.
    pub servo_thermal_n2m2_s: [f64; SERVO_COUNT],
    /// Joint-limit hits.
    pub joint_limit_hits: u32,
    /// The rope's impulse, N·s.
    pub rope_impulse_n_s: f64,
    /// The largest rope force, N.
    pub rope_force_peak_n: f64,
    /// How deep any rope line's path ran inside a part of the robot it wraps, at the deepest,
    /// mm (0: the lines cleared the robot; absent in older files).
    #[serde(default)]
    pub line_penetration_peak_mm: f64,
}

impl TruthWear {
    /// Add `other` (a later segment) into this one: sums add, peaks take the larger, the first
    /// fall is the earlier; the time span covers both.
    pub fn absorb(&mut self, other: &TruthWear) {
        self.device_time_us[1] = self.device_time_us[1].max(other.device_time_us[1]);
        self.falls += other.falls;
        self.first_fall_device_time_us = self
            .first_fall_device_time_us
            .or(other.first_fall_device_time_us);
        self.fallen_s += other.fallen_s;
        self.foot_impacts += other.foot_impacts;
        self.foot_impact_sum_n_s += other.foot_impact_sum_n_s;
        self.foot_impact_peak_n_s = self.foot_impact_peak_n_s.max(other.foot_impact_peak_n_s);
        self.link_impacts += other.link_impacts;
        self.link_impact_sum_n_s += other.link_impact_sum_n_s;
        self.link_impact_peak_n_s = self.link_impact_peak_n_s.max(other.link_impact_peak_n_s);
        for (a, b) in self
            .servo_saturated_s
            .iter_mut()
            .zip(other.servo_saturated_s)
        {
            *a += b;
        }
        self.servo_work_j += other.servo_work_j;
        for (a, b) in self
            .servo_thermal_n2m2_s
            .iter_mut()
            .zip(other.servo_thermal_n2m2_s)
        {
            *a += b;
        }
        self.joint_limit_hits += other.joint_limit_hits;
        self.rope_impulse_n_s += other.rope_impulse_n_s;
        self.rope_force_peak_n = self.rope_force_peak_n.max(other.rope_force_peak_n);
        self.line_penetration_peak_mm = self
            .line_penetration_peak_mm
            .max(other.line_penetration_peak_mm);
    }

    /// Whether the segment holds the span `[t0, t1]` (device time, µs).
    pub fn holds(&self, t0: u64, t1: u64) -> bool {
        self.device_time_us[0] <= t0 && t1 <= self.device_time_us[1]
    }
}

/// The world z of the body's up axis, from its orientation quaternion (x, y, z, w).
pub fn up_z(q: [f64; 4]) -> f64 {
    let [x, y, _, _] = q;
    1.0 - 2.0 * (x * x + y * y)
}

/// Falls with a recovery time: a fall begins when the robot becomes fallen out of a recovered
/// state, and is over once it has not been fallen for the recovery time (a robot rocking on its
/// side is one fall). Shared by the ground truth's ledger and the controller's attitude proxy.
#[derive(Debug, Clone)]
pub struct FallDetector {
    recovery_us: u64,
    in_fall: bool,
    /// Since when the robot has not been fallen while in a fall, µs.
    upright_since_us: Option<u64>,
}

impl FallDetector {
    /// A detector whose falls are over after `recovery_s` not fallen.
    pub fn new(recovery_s: f64) -> Self {
        Self {
            recovery_us: (recovery_s.max(0.0) * 1e6).round() as u64,
            in_fall: false,
            upright_since_us: None,
        }
    }

    /// Whether the robot is fallen at device time `t_us`; true when this begins a fall.
    pub fn update(&mut self, fallen: bool, t_us: u64) -> bool {
        if fallen {
            self.upright_since_us = None;
            let new = !self.in_fall;
            self.in_fall = true;
            new
        } else {
            if self.in_fall {
                let since = *self.upright_since_us.get_or_insert(t_us);
                if t_us.saturating_sub(since) >= self.recovery_us {
                    self.in_fall = false;
                    self.upright_since_us = None;
                }
            }
            false
        }
    }

    /// The robot was stood up: any fall is over.
    pub fn reset(&mut self) {
        self.in_fall = false;
        self.upright_since_us = None;
    }
}

/// The open segment.
#[derive(Debug, Clone)]
struct Open {
    marker: u32,
    /// The counters just before the segment (the last sample of the one before; zero at the
    /// start of the stream), so that the segments partition the sums exactly.
    base: WearCounters,
    last: WearCounters,
    start_us: u64,
    last_us: u64,
    falls: u32,
    first_fall_us: Option<u64>,
    fallen_s: f64,
    line_penetration_peak_m: f64,
}

/// Cuts a ground-truth stream into segments at each support command and sums their wear.
#[derive(Debug, Clone)]
pub struct TruthLedger {
    fall_up_z: f64,
    total_falls: u64,
    /// The falls: kept across segments, so a robot lying through a support command (no
    /// re-stand) is one fall.
    falls: FallDetector,
    open: Option<Open>,
    /// The counters of the last sample taken (the next segment's base).
    last: WearCounters,
}

impl TruthLedger {
    /// A ledger that calls the robot fallen when its up axis' world z is below `fall_up_z`
    /// (cos of the fall angle) or any part but the feet touches the ground, and a fall over
    /// once it has not been fallen for `recovery_s`.
    pub fn new(fall_up_z: f64, recovery_s: f64) -> Self {
        Self {
            fall_up_z,
            total_falls: 0,
            falls: FallDetector::new(recovery_s),
            open: None,
            last: WearCounters::default(),
        }
    }

    /// Take one sample; the segment it closes, if it starts a new one.
    pub fn push(&mut self, g: &GroundTruth) -> Option<TruthWear> {
        let w = g.wear;
        let closed = match &self.open {
            Some(o) if o.marker != w.segments => self.finish(),
            _ => None,
        };
        let fallen = up_z(g.body_orientation_xyzw) < self.fall_up_z || w.link_on_ground != 0;
        let t = g.device_time_us;
        let starting = self.open.is_none();
        // A segment that starts upright (a robot stood up again) ends any fall before it.
        if starting && !fallen {
            self.falls.reset();
        }
        let o = self.open.get_or_insert(Open {
            marker: w.segments,
            base: self.last,
            last: self.last,
            start_us: t,
            last_us: t,
            falls: 0,
            first_fall_us: None,
            fallen_s: 0.0,
            line_penetration_peak_m: 0.0,
        });
        o.line_penetration_peak_m = o.line_penetration_peak_m.max(g.rope_line_penetration_m);
        if self.falls.update(fallen, t) {
            o.falls += 1;
            self.total_falls += 1;
        }
        if fallen {
            if o.first_fall_us.is_none() {
                o.first_fall_us = Some(t);
            }
            if !starting {
                o.fallen_s += t.saturating_sub(o.last_us) as f64 / 1e6;
            }
        }
        o.last_us = t;
        o.last = w;
        self.last = w;
        closed
    }

    /// Falls counted since the ledger started, over all segments.
    pub fn total_falls(&self) -> u64 {
        self.total_falls
    }

    /// The wear of the open segment so far (None before the first sample).
    pub fn current(&self) -> Option<TruthWear> {
        let o = self.open.as_ref()?;
        let (b, l) = (&o.base, &o.last);
        let each = |a: [f64; SERVO_COUNT], b: [f64; SERVO_COUNT]| -> [f64; SERVO_COUNT] {
            std::array::from_fn(|i| (a[i] - b[i]).max(0.0))
        };
        Some(TruthWear {
            session: 0,
            segment: o.marker,
            device_time_us: [o.start_us, o.last_us],
            falls: o.falls,
            first_fall_device_time_us: o.first_fall_us,
            fallen_s: o.fallen_s,
            foot_impacts: l.foot_impacts.saturating_sub(b.foot_impacts),
            foot_impact_sum_n_s: (l.foot_impact_n_s - b.foot_impact_n_s).max(0.0),
            foot_impact_peak_n_s: l.foot_impact_peak_n_s,
            link_impacts: l.link_impacts.saturating_sub(b.link_impacts),
            link_impact_sum_n_s: (l.link_impact_n_s - b.link_impact_n_s).max(0.0),
            link_impact_peak_n_s: l.link_impact_peak_n_s,
            servo_saturated_s: each(l.servo_saturated_s, b.servo_saturated_s),
            servo_work_j: (l.servo_work_j - b.servo_work_j).max(0.0),
            servo_thermal_n2m2_s: each(l.servo_thermal_n2m2_s, b.servo_thermal_n2m2_s),
            joint_limit_hits: l.joint_limit_hits.saturating_sub(b.joint_limit_hits),
            rope_impulse_n_s: (l.rope_impulse_n_s - b.rope_impulse_n_s).max(0.0),
            rope_force_peak_n: l.rope_force_peak_n,
            line_penetration_peak_mm: o.line_penetration_peak_m * 1000.0,
        })
    }

    /// Close the open segment (at the end of the stream): its wear.
    pub fn finish(&mut self) -> Option<TruthWear> {
        let w = self.current();
        self.open = None;
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sample at `t_ms` with counters `w` and the body tilted to up_z = cos(tilt).
    fn sample(t_ms: u64, w: WearCounters, tilt_rad: f64) -> GroundTruth {
        let h = tilt_rad / 2.0;
        GroundTruth {
            device_time_us: t_ms * 1000,
            body_orientation_xyzw: [h.sin(), 0.0, 0.0, h.cos()],
            wear: w,
            ..GroundTruth::default()
        }
    }

    #[test]
    fn segments_partition_the_sums_and_count_falls() {
        let mut l = TruthLedger::new(0.5, 0.004);
        let mut w = WearCounters::default();
        // Segment 0: 0..10 ms, 1 J of work.
        assert_eq!(l.push(&sample(0, w, 0.0)), None);
        w.servo_work_j = 1.0;
        assert_eq!(l.push(&sample(5, w, 0.0)), None);
        // The support command: segment 1 starts; 0.5 J more arrives with its first sample.
        w.segments = 1;
        w.servo_work_j = 1.5;
        w.foot_impacts = 2;
        w.foot_impact_n_s = 0.8;
        w.foot_impact_peak_n_s = 0.5;
        let s0 = l.push(&sample(10, w, 0.0)).expect("segment 0 closes");
        assert_eq!(s0.segment, 0);
        assert_eq!(s0.device_time_us, [0, 5000]);
        assert_eq!(s0.servo_work_j, 1.0);
        assert_eq!(s0.falls, 0);
        // Tilted past 60° at 15 and 20 ms, upright at 25 and 30 (recovered after 4 ms),
        // tilted again at 35, and a link on the ground at 40 (upright): two falls.
        for (t, tilt) in [(15, 1.2), (20, 1.3), (25, 0.1), (30, 0.1), (35, 1.1)] {
            assert_eq!(l.push(&sample(t, w, tilt)), None);
        }
        w.link_on_ground = 1;
        l.push(&sample(40, w, 0.0));
        assert_eq!(l.total_falls(), 2);
        let s1 = l.finish().expect("segment 1");
        assert_eq!(s1.segment, 1);
        assert_eq!(
            s1.servo_work_j, 0.5,
            "the work between the segments' samples"
        );
        assert_eq!(s1.foot_impacts, 2);
        assert_eq!(s1.foot_impact_sum_n_s, 0.8);
        assert_eq!(s1.foot_impact_peak_n_s, 0.5);
        assert_eq!(s1.falls, 2, "a fall that lasts is one fall");
        assert_eq!(s1.first_fall_device_time_us, Some(15_000));
        // Each fallen sample counts the period before it: 15, 20, 35 and 40 ms.
        assert!((s1.fallen_s - 0.020).abs() < 1e-12, "{}", s1.fallen_s);
        assert_eq!(l.finish(), None);
        let mut all = s0.clone();
        all.absorb(&s1);
        assert_eq!(all.servo_work_j, 1.5);
        assert_eq!(all.device_time_us, [0, 40_000]);
        assert!(all.holds(10_000, 30_000));
        assert!(!s0.holds(0, 10_000));
    }

    #[test]
    fn a_robot_rocking_on_its_side_falls_once() {
        let mut l = TruthLedger::new(0.5, 1.0);
        let w = WearCounters::default();
        // Tipped past 60° and back to 50° every other period for 2 s, then upright for 1.5 s,
        // then tipped again: two falls, not a fall a period.
        for k in 0..400u64 {
            let tilt = if k % 2 == 0 { 1.2 } else { 0.9 };
            l.push(&sample(k * 5, w, tilt));
        }
        for k in 400..700u64 {
            l.push(&sample(k * 5, w, 0.0));
        }
        l.push(&sample(3500, w, 1.5));
        let s = l.finish().unwrap();
        assert_eq!(s.falls, 2, "{s:?}");
        // 199 tipped periods after the first sample, and the last one: 200 x 5 ms.
        assert!((s.fallen_s - 1.0).abs() < 1e-9, "{s:?}");
    }

    #[test]
    fn a_robot_lying_through_a_support_command_is_one_fall_and_one_stood_up_falls_again() {
        let mut l = TruthLedger::new(0.5, 1.0);
        let mut w = WearCounters::default();
        l.push(&sample(0, w, 1.5));
        w.segments = 1;
        let first = l.push(&sample(5, w, 1.5)).unwrap();
        assert_eq!(first.falls, 1);
        assert_eq!(l.finish().unwrap().falls, 0, "still the same fall");
        // Stood up at the next segment, then tipped at once: a new fall.
        w.segments = 2;
        l.push(&sample(10, w, 0.0));
        l.push(&sample(15, w, 1.5));
        assert_eq!(l.finish().unwrap().falls, 1);
        assert_eq!(l.total_falls(), 2);
    }

    #[test]
    fn a_still_robot_accumulates_nothing() {
        let mut l = TruthLedger::new(0.5, 1.0);
        for t in 0..100 {
            l.push(&sample(t * 5, WearCounters::default(), 0.0));
        }
        let w = l.finish().expect("a segment");
        assert_eq!(
            w,
            TruthWear {
                device_time_us: [0, 495_000],
                ..TruthWear::default()
            }
        );
    }
}
