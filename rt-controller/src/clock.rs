//! The controller's clock: one trait, three sources. Control code takes time from the clock it
//! is given and never reads the wall clock itself.
//!
//! - [`MonotonicClock`]: real time, `CLOCK_MONOTONIC`, sleeping to absolute deadlines with
//!   `clock_nanosleep(TIMER_ABSTIME)`, so the loop never drifts.
//! - [`LockstepClock`]: time is the device time stamped on the newest sensor frame; waiting for
//!   that frame is how time advances, so sleeping is a no-op.
//! - `mock::MockClock` (feature `mock`): scripted time for tests.

/// Time in microseconds since the clock's origin.
pub type Micros = u64;

/// A source of time for the control loop.
pub trait Clock {
    /// Now, µs since the clock's origin.
    fn now_us(&mut self) -> Micros;
    /// Block until `deadline_us` (absolute). Returns at once if it has passed.
    fn sleep_until_us(&mut self, deadline_us: Micros);
    /// The device time of the newest sensor frame (lockstep clocks take their time from it).
    fn observe_device_time_us(&mut self, _t: Micros) {}
    /// A reading for measuring compute time: `now_us` unless time stands still between
    /// frames (lockstep), where it is the monotonic clock.
    fn stopwatch_us(&mut self) -> Micros {
        self.now_us()
    }
    /// Wait `us` while there is nothing to do (lockstep idles in wall time, since device time
    /// stands still).
    fn idle_us(&mut self, us: Micros) {
        let t = self.now_us() + us;
        self.sleep_until_us(t);
    }
}

/// Real time from `CLOCK_MONOTONIC`.
#[derive(Debug)]
pub struct MonotonicClock {
    origin: libc::timespec,
}

fn monotonic_now() -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always available on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts
}

fn timespec_us(ts: &libc::timespec) -> i128 {
    i128::from(ts.tv_sec) * 1_000_000 + i128::from(ts.tv_nsec) / 1000
}

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self {
            origin: monotonic_now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_us(&mut self) -> Micros {
        let d = timespec_us(&monotonic_now()) - timespec_us(&self.origin);
        d.max(0) as Micros
    }

    fn sleep_until_us(&mut self, deadline_us: Micros) {
        let total_ns = timespec_us(&self.origin) * 1000 + i128::from(deadline_us) * 1000;
        let target = libc::timespec {
            tv_sec: (total_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (total_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `target` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &target,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

/// Time read from the device's sensor-frame stamps (lockstep simulation).
#[derive(Debug, Default)]
pub struct LockstepClock {
    now_us: Micros,
    wall: MonotonicClock,
}

impl LockstepClock {
    /// A clock at device time 0.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Clock for LockstepClock {
    fn now_us(&mut self) -> Micros {
        self.now_us
    }

    fn sleep_until_us(&mut self, _deadline_us: Micros) {}

    fn observe_device_time_us(&mut self, t: Micros) {
        self.now_us = t;
    }

    fn stopwatch_us(&mut self) -> Micros {
        self.wall.now_us()
    }

    fn idle_us(&mut self, us: Micros) {
        let t = self.wall.now_us() + us;
        self.wall.sleep_until_us(t);
    }
}

/// Unwraps the device's 32-bit µs stamps into a 64-bit time line.
#[derive(Debug, Clone, Copy, Default)]
pub struct DeviceTimeUnwrapper {
    last: Option<u32>,
    high: u64,
}

impl DeviceTimeUnwrapper {
    /// The 64-bit time of a 32-bit stamp (stamps must not jump back by more than 2^31 µs).
    pub fn unwrap(&mut self, stamp: u32) -> Micros {
        if let Some(last) = self.last
            && stamp < last
            && last - stamp > u32::MAX / 2
        {
            self.high += 1 << 32;
        }
        self.last = Some(stamp);
        self.high + u64::from(stamp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_time_unwraps_across_the_32_bit_wrap() {
        let mut u = DeviceTimeUnwrapper::default();
        assert_eq!(u.unwrap(u32::MAX - 10), u64::from(u32::MAX - 10));
        assert_eq!(u.unwrap(5), (1u64 << 32) + 5);
        assert_eq!(u.unwrap(10), (1u64 << 32) + 10);
    }

    #[test]
    fn monotonic_clock_moves_forward() {
        let mut c = MonotonicClock::new();
        let a = c.now_us();
        c.sleep_until_us(a + 1000);
        assert!(c.now_us() >= a + 1000);
    }
}
