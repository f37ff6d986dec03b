//! The stall watch: whether the loop is holding, and why. A pure state machine fed once a tick
//! with what the tick saw (its lateness, the clock time, whether its answer was fresh); no
//! clock, port or bus of its own. The runtime acts on what it returns (the trial cut short, the
//! hold's events) and on [`Stalls::holding`] (the gait frozen, no plans taken).
//!
//! When the loop has had no on-time fresh answer for `stale_limit` periods it holds; the stall
//! is put down to the host when the loop itself woke (or ran) more than a period late since its
//! last good tick, to a slow transport when answers did come but after their tick, and
//! otherwise to a silent link. After `resume_after_fresh` good ticks in a row the hold ends.

use slimdog_protocol::shm::StallCause;

use crate::clock::Micros;

/// The watch's limits (from `controller.*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StallLimits {
    /// The control period, µs.
    pub period_us: Micros,
    /// Periods without a good tick before a hold.
    pub stale_limit: u32,
    /// Good ticks in a row that end a hold.
    pub resume_after_fresh: u32,
}

/// What one tick changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StallChange {
    /// Nothing.
    None,
    /// A hold began: `gap_us` since the last good tick, put down to `cause`.
    HoldStarted {
        /// Why.
        cause: StallCause,
        /// Clock time since the last good tick, µs.
        gap_us: Micros,
    },
    /// The hold ended after `held_ticks`.
    HoldEnded {
        /// Ticks it lasted.
        held_ticks: u64,
    },
}

/// What one tick's reading was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Observed {
    /// A command had been sent and no fresh answer to it came (a stale tick).
    pub stale: bool,
    /// The tick was spent holding (the hold was on when it began).
    pub held: bool,
    /// What changed.
    pub change: StallChange,
}

/// A hold in progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Hold {
    cause: StallCause,
    since_tick: u64,
    fresh_in_row: u32,
}

/// The stall watch.
#[derive(Debug, Clone)]
pub struct Stalls {
    limits: StallLimits,
    /// Clock time of the last tick that ran on time with a fresh answer, µs.
    last_good_us: Micros,
    /// A tick since then woke more than a period late (or overran).
    late_wake: bool,
    /// An answer since then arrived after its tick.
    late_answer: bool,
    /// The cause of the current or last run of stale ticks.
    cause: StallCause,
    /// Stale ticks in a row.
    stale_run: u32,
    hold: Option<Hold>,
}

impl Stalls {
    /// A watch with `limits`, its last good tick at clock time 0.
    pub fn new(limits: StallLimits) -> Self {
        Self {
            limits,
            last_good_us: 0,
            late_wake: false,
            late_answer: false,
            cause: StallCause::default(),
            stale_run: 0,
            hold: None,
        }
    }

    /// Begin watching at clock time `now_us` (the loop's start: nothing is late yet).
    pub fn start(&mut self, now_us: Micros) {
        self.last_good_us = now_us;
        self.late_wake = false;
        self.late_answer = false;
        self.cause = StallCause::default();
    }

    /// An answer arrived after its tick.
    pub fn answer_was_late(&mut self) {
        self.late_answer = true;
    }

    /// The loop skipped deadlines (a tick overran or woke too late).
    pub fn woke_late(&mut self) {
        self.late_wake = true;
    }

    /// Whether the loop is holding.
    pub fn holding(&self) -> bool {
        self.hold.is_some()
    }

    /// The current hold's cause, if holding.
    pub fn hold_cause(&self) -> Option<StallCause> {
        self.hold.map(|h| h.cause)
    }

    /// The cause of the current or last run of stale ticks.
    pub fn cause(&self) -> StallCause {
        self.cause
    }

    /// Stale ticks in a row.
    pub fn stale_run(&self) -> u32 {
        self.stale_run
    }

    /// Tick `tick`'s reading: it woke `lateness_us` late at clock time `now_us`; `fresh` its
    /// answer was the last command's; `sent_command` whether any command has gone out yet.
    pub fn observe(
        &mut self,
        tick: u64,
        now_us: Micros,
        lateness_us: Micros,
        fresh: bool,
        sent_command: bool,
    ) -> Observed {
        let p = self.limits.period_us;
        if lateness_us > p {
            self.late_wake = true;
        }
        let mut stale = false;
        if sent_command {
            if fresh {
                self.stale_run = 0;
            } else {
                self.stale_run += 1;
                stale = true;
            }
        }
        let good = (fresh || !sent_command) && lateness_us <= p;
        let gap_us = now_us.saturating_sub(self.last_good_us);
        let held = self.hold.is_some();
        let mut change = StallChange::None;
        match &mut self.hold {
            Some(h) => {
                h.fresh_in_row = if good { h.fresh_in_row + 1 } else { 0 };
                if h.fresh_in_row >= self.limits.resume_after_fresh {
                    let held_ticks = tick - h.since_tick;
                    self.hold = None;
                    change = StallChange::HoldEnded { held_ticks };
                }
            }
            None if !good && gap_us >= u64::from(self.limits.stale_limit) * p => {
                let cause = if self.late_wake {
                    StallCause::HostStall
                } else if self.late_answer {
                    StallCause::SlowTransport
                } else {
                    StallCause::LinkLoss
                };
                self.cause = cause;
                self.hold = Some(Hold {
                    cause,
                    since_tick: tick,
                    fresh_in_row: 0,
                });
                change = StallChange::HoldStarted { cause, gap_us };
            }
            None => {}
        }
        if good {
            self.last_good_us = now_us;
            self.late_wake = false;
            self.late_answer = false;
        }
        Observed {
            stale,
            held,
            change,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Micros = 5000;

    fn watch() -> Stalls {
        let mut s = Stalls::new(StallLimits {
            period_us: P,
            stale_limit: 4,
            resume_after_fresh: 3,
        });
        s.start(0);
        s
    }

    /// Ticks `from..to` on time at `tick * P`, fresh or not; the changes.
    fn ticks(s: &mut Stalls, from: u64, to: u64, fresh: bool) -> Vec<StallChange> {
        (from..to)
            .map(|k| s.observe(k, k * P, 0, fresh, true).change)
            .filter(|c| *c != StallChange::None)
            .collect()
    }

    #[test]
    fn silence_for_the_stale_limit_holds_as_link_loss_and_fresh_ticks_end_it() {
        let mut s = watch();
        assert!(ticks(&mut s, 1, 4, false).is_empty());
        assert_eq!(s.stale_run(), 3);
        let start = s.observe(4, 4 * P, 0, false, true);
        assert_eq!(
            start,
            Observed {
                stale: true,
                held: false,
                change: StallChange::HoldStarted {
                    cause: StallCause::LinkLoss,
                    gap_us: 4 * P
                }
            }
        );
        assert!(s.holding());
        assert_eq!(s.hold_cause(), Some(StallCause::LinkLoss));
        // Two good ticks, a stale one (the count starts over), then three good ones.
        assert!(ticks(&mut s, 5, 7, true).is_empty());
        assert!(ticks(&mut s, 7, 8, false).is_empty());
        assert_eq!(
            ticks(&mut s, 8, 11, true),
            vec![StallChange::HoldEnded { held_ticks: 6 }]
        );
        assert!(!s.holding());
        assert_eq!(s.cause(), StallCause::LinkLoss);
        assert_eq!(s.stale_run(), 0);
    }

    #[test]
    fn a_late_wake_is_the_hosts_stall_and_a_late_answer_the_transports() {
        let mut s = watch();
        // The loop woke two periods late, then no fresh answer for the limit.
        assert_eq!(
            s.observe(1, 3 * P, 2 * P, false, true).change,
            StallChange::None
        );
        let c = s.observe(2, 4 * P, 0, false, true).change;
        assert_eq!(
            c,
            StallChange::HoldStarted {
                cause: StallCause::HostStall,
                gap_us: 4 * P
            }
        );

        let mut s = watch();
        s.answer_was_late();
        assert!(ticks(&mut s, 1, 4, false).is_empty());
        assert_eq!(
            ticks(&mut s, 4, 5, false),
            vec![StallChange::HoldStarted {
                cause: StallCause::SlowTransport,
                gap_us: 4 * P
            }]
        );

        // A good tick forgets what was late before it.
        let mut s = watch();
        s.woke_late();
        s.answer_was_late();
        assert!(ticks(&mut s, 1, 2, true).is_empty());
        assert!(ticks(&mut s, 2, 5, false).is_empty());
        assert_eq!(
            ticks(&mut s, 5, 6, false),
            vec![StallChange::HoldStarted {
                cause: StallCause::LinkLoss,
                gap_us: 4 * P
            }]
        );
    }

    #[test]
    fn before_the_first_command_nothing_is_stale() {
        let mut s = watch();
        for k in 1..20 {
            let o = s.observe(k, k * P, 0, false, false);
            assert_eq!(
                (o.stale, o.held, o.change),
                (false, false, StallChange::None)
            );
        }
        assert_eq!(s.stale_run(), 0);
    }
}
