//! Whatever the parameters (within the bounds) and the sensor values (NaN and infinities
//! included), no pulse leaves its servo's calibrated range.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use proptest::prelude::*;
use rt_controller::estimator::{Attitude, Estimator, ImuSample};
use rt_controller::law::{Params, RateLimiter, TrotLaw};
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_robot::ServoMap;

fn any_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -10.0f64..10.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-1e300),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn pulses_stay_in_the_calibrated_range(
        h in 60.0f64..=120.0,
        gains in prop::array::uniform4(-1.0f64..=1.0),
        accel in prop::array::uniform3(any_value()),
        gyro in prop::array::uniform3(any_value()),
        attitude in prop::array::uniform4(any_value()),
        t in prop_oneof![0.0f64..100.0, Just(f64::NAN), Just(f64::INFINITY)],
        steps in 1usize..20,
    ) {
        let robot = RobotConfig::embedded_default().unwrap();
        let law = TrotLaw::new(&robot);
        let map = ServoMap::new(&robot).unwrap();
        let params = Params::from_plan(&[h, gains[0], gains[1], gains[2], gains[3]]);
        let mut est = Estimator::new(0.5);
        est.update(&ImuSample { accel_m_s2: [0.0, 0.0, 9.81], gyro_rad_s: [0.0; 3] }, false, 0.005);
        est.update(&ImuSample { accel_m_s2: accel, gyro_rad_s: gyro }, false, 0.005);
        let mut limiter = RateLimiter::new(law.standing(), 6.98, 0.005);
        let atts = [
            est.attitude(),
            Attitude { roll_rad: attitude[0], pitch_rad: attitude[1], roll_rate_rad_s: attitude[2], pitch_rate_rad_s: attitude[3] },
        ];
        for a in atts {
            for k in 0..steps {
                let out = law.step(t + k as f64 * 0.005, &params, &a);
                let q = limiter.apply(&out.joints_rad);
                let pulses = map.pulses_for(&q);
                for j in 0..SERVO_COUNT {
                    let cal = &map.joints[j];
                    let lo = map.pulse_us(j, cal.min_rad).min(map.pulse_us(j, cal.max_rad));
                    let hi = map.pulse_us(j, cal.min_rad).max(map.pulse_us(j, cal.max_rad));
                    let p = f64::from(pulses[map.channel(j)]);
                    prop_assert!(p >= lo.floor() && p <= hi.ceil(), "joint {j}: {p} outside {lo}..{hi}");
                    prop_assert!(q[j].is_finite());
                }
            }
        }
    }
}
