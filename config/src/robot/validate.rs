//! The second loading step of a robot description: every rule it must keep, section by section,
//! in the order the errors are reported.

use crate::ConfigError;
use crate::validate::Check;

use super::{HX711_MAX_COUNTS, MAX_ROPE_LINES, RobotConfig, SERVO_COUNT};

impl RobotConfig {
    /// Second loading step: every rule a robot file must keep. The sections are checked in this
    /// order and the first broken rule is the error.
    pub(crate) fn validate(&self, check: &Check) -> Result<(), ConfigError> {
        self.validate_body(check)?;
        self.validate_servo_model(check)?;
        self.validate_servos(check)?;
        self.validate_imu(check)?;
        self.bench.validate(check)?;
        self.falls.validate(check)?;
        self.validate_gauge(check)?;
        self.validate_wear(check)?;
        self.validate_checks(check)?;
        self.validate_rig(check)?;
        self.validate_serial(check)?;
        self.validate_controller_gait(check)?;
        self.validate_controller_safety(check)?;
        self.validate_sim(check)
    }

    /// `[robot]` and `[geometry]`: positive sizes and masses, the parts adding up to the total.
    fn validate_body(&self, check: &Check) -> Result<(), ConfigError> {
        let r = &self.robot;
        check.positive("robot.total_mass_kg", r.total_mass_kg)?;
        check.positive("robot.body_mass_kg", r.body_mass_kg)?;
        check.positive("robot.body_length_m", r.body_length_m)?;
        check.positive("robot.body_width_m", r.body_width_m)?;
        check.positive("robot.body_thickness_m", r.body_thickness_m)?;
        check.positive("robot.extended_height_m", r.extended_height_m)?;

        let g = &self.geometry;
        check.positive("geometry.hip_x_m", g.hip_x_m)?;
        check.positive("geometry.hip_y_m", g.hip_y_m)?;
        check.non_negative("geometry.hip_offset_m", g.hip_offset_m)?;
        check.positive("geometry.upper_leg_m", g.upper_leg_m)?;
        check.positive("geometry.lower_leg_m", g.lower_leg_m)?;
        check.positive("geometry.foot_radius_m", g.foot_radius_m)?;
        check.within("geometry.link_radius_m", g.link_radius_m, 0.001, 0.2)?;
        check.within("geometry.shank_radius_m", g.shank_radius_m, 0.001, 0.2)?;
        check.within(
            "geometry.upper_leg_com_ratio",
            g.upper_leg_com_ratio,
            0.0,
            1.0,
        )?;
        check.within(
            "geometry.lower_leg_com_ratio",
            g.lower_leg_com_ratio,
            0.0,
            1.0,
        )?;
        check.positive("geometry.hip_mass_kg", g.hip_mass_kg)?;
        check.positive("geometry.upper_leg_mass_kg", g.upper_leg_mass_kg)?;
        check.positive("geometry.lower_leg_mass_kg", g.lower_leg_mass_kg)?;
        if g.hip_x_m > r.body_length_m / 2.0 {
            return Err(check.fail(
                "geometry.hip_x_m",
                g.hip_x_m,
                format!(
                    "must be <= half the body length ({})",
                    r.body_length_m / 2.0
                ),
            ));
        }
        let parts =
            r.body_mass_kg + 4.0 * (g.hip_mass_kg + g.upper_leg_mass_kg + g.lower_leg_mass_kg);
        if (parts - r.total_mass_kg).abs() > 0.01 * r.total_mass_kg {
            return Err(check.fail(
                "robot.total_mass_kg",
                r.total_mass_kg,
                format!(
                    "must equal the body and the four legs within 1% (they add up to {parts:.4} kg)"
                ),
            ));
        }
        let extended = r.body_thickness_m / 2.0 + g.upper_leg_m + g.lower_leg_m + g.foot_radius_m;
        if (extended - r.extended_height_m).abs() > 0.02 {
            return Err(check.fail(
                "robot.extended_height_m",
                r.extended_height_m,
                format!(
                    "must match half the body thickness plus the legs and the foot within 2 cm (they give {extended:.4} m)"
                ),
            ));
        }

        Ok(())
    }

    /// `[servo_model]`.
    fn validate_servo_model(&self, check: &Check) -> Result<(), ConfigError> {
        let s = &self.servo_model;
        check.positive("servo_model.stall_torque_nm", s.stall_torque_nm)?;
        check.positive("servo_model.no_load_speed_rad_s", s.no_load_speed_rad_s)?;
        check.within("servo_model.pulse_min_us", s.pulse_min_us, 400.0, 2600.0)?;
        check.within("servo_model.pulse_max_us", s.pulse_max_us, 400.0, 2600.0)?;
        if s.pulse_min_us >= s.pulse_max_us {
            return Err(check.fail(
                "servo_model.pulse_min_us",
                s.pulse_min_us,
                format!("must be < servo_model.pulse_max_us ({})", s.pulse_max_us),
            ));
        }
        check.non_negative("servo_model.deadband_us", s.deadband_us)?;
        check.positive(
            "servo_model.position_gain_nm_per_rad",
            s.position_gain_nm_per_rad,
        )?;
        check.non_negative("servo_model.armature_kg_m2", s.armature_kg_m2)?;
        check.non_negative("servo_model.friction_nm", s.friction_nm)?;
        if s.friction_nm >= s.stall_torque_nm {
            return Err(check.fail(
                "servo_model.friction_nm",
                s.friction_nm,
                format!(
                    "must be below the stall torque ({} N·m), or the servo cannot move",
                    s.stall_torque_nm
                ),
            ));
        }
        check.non_negative(
            "servo_model.limp_damping_nm_s_per_rad",
            s.limp_damping_nm_s_per_rad,
        )?;
        check.within("servo_model.refresh_hz", s.refresh_hz, 1.0, 1000.0)?;
        Ok(())
    }

    /// `[imu]`: the MPU6050's rates and ranges, its noise and its measured offsets.
    fn validate_imu(&self, check: &Check) -> Result<(), ConfigError> {
        let i = &self.imu;
        check.within("imu.sample_rate_hz", i.sample_rate_hz, 1.0, 1000.0)?;
        check.one_of("imu.accel_range_g", i.accel_range_g, &[2.0, 4.0, 8.0, 16.0])?;
        check.one_of(
            "imu.gyro_range_dps",
            i.gyro_range_dps,
            &[250.0, 500.0, 1000.0, 2000.0],
        )?;
        check.one_of(
            "imu.dlpf_hz",
            i.dlpf_hz,
            &[260.0, 184.0, 94.0, 44.0, 21.0, 10.0, 5.0],
        )?;
        check.non_negative("imu.accel_noise_m_s2", i.accel_noise_m_s2)?;
        check.non_negative("imu.gyro_noise_rad_s", i.gyro_noise_rad_s)?;
        check.non_negative("imu.accel_bias_m_s2", i.accel_bias_m_s2)?;
        check.non_negative("imu.gyro_bias_rad_s", i.gyro_bias_rad_s)?;
        for (k, v) in i.gyro_offset_rad_s.iter().enumerate() {
            check.within(&format!("imu.gyro_offset_rad_s[{k}]"), *v, -0.5, 0.5)?;
        }
        for (k, v) in i.level_rad.iter().enumerate() {
            check.within(&format!("imu.level_rad[{k}]"), *v, -0.5, 0.5)?;
        }
        Ok(())
    }

    /// `[gauge]`: an HX711 rate, and a fall's force within its range.
    fn validate_gauge(&self, check: &Check) -> Result<(), ConfigError> {
        let ga = &self.gauge;
        check.one_of("gauge.sample_rate_hz", ga.sample_rate_hz, &[10.0, 80.0])?;
        check.positive("gauge.counts_per_newton", ga.counts_per_newton)?;
        check.within(
            "gauge.offset_counts",
            ga.offset_counts,
            -8_388_608.0,
            8_388_607.0,
        )?;
        check.non_negative("gauge.noise_counts", ga.noise_counts)?;
        check.positive("gauge.rated_capacity_n", ga.rated_capacity_n)?;
        if ga.offset_counts.abs() + 2.0 * ga.rated_capacity_n * ga.counts_per_newton
            > HX711_MAX_COUNTS
        {
            return Err(check.fail(
                "gauge.counts_per_newton",
                ga.counts_per_newton,
                "offset plus twice the rated capacity (a fall) must fit the HX711's 24-bit signed range",
            ));
        }

        Ok(())
    }

    /// `[wear]`.
    fn validate_wear(&self, check: &Check) -> Result<(), ConfigError> {
        let w = &self.wear;
        check.within("wear.fall_tilt_deg", w.fall_tilt_deg, 1.0, 179.0)?;
        check.within("wear.fall_recovery_s", w.fall_recovery_s, 0.0, 60.0)?;
        check.positive("wear.impact_threshold_n", w.impact_threshold_n)?;
        check.within(
            "wear.joint_limit_band_rad",
            w.joint_limit_band_rad,
            1e-4,
            0.5,
        )?;
        Ok(())
    }

    /// `[checks]`.
    fn validate_checks(&self, check: &Check) -> Result<(), ConfigError> {
        let k = &self.checks;
        check.within("checks.imu_stale_s", k.imu_stale_s, 0.002, 10.0)?;
        check.within("checks.gauge_stale_s", k.gauge_stale_s, 0.002, 10.0)?;
        if k.gauge_stale_s * self.gauge.sample_rate_hz < 2.0 {
            return Err(check.fail(
                "checks.gauge_stale_s",
                k.gauge_stale_s,
                "must span at least two gauge sample periods (gauge.sample_rate_hz)",
            ));
        }
        check.within(
            "checks.gauge_min_sample_share",
            k.gauge_min_sample_share,
            0.0,
            1.0,
        )?;
        check.within(
            "checks.gauge_stuck_samples",
            f64::from(k.gauge_stuck_samples),
            2.0,
            100_000.0,
        )?;
        check.within(
            "checks.gauge_saturated_samples",
            f64::from(k.gauge_saturated_samples),
            1.0,
            100_000.0,
        )?;
        check.positive("checks.gauge_dead_min_load_n", k.gauge_dead_min_load_n)?;
        check.within("checks.gauge_dead_share", k.gauge_dead_share, 0.0, 1.0)?;
        Ok(())
    }

    /// `[serial]`.
    fn validate_serial(&self, check: &Check) -> Result<(), ConfigError> {
        check.within_int("serial.baud", u64::from(self.serial.baud), 300, 4_000_000)?;
        check.within_int(
            "serial.open_settle_ms",
            self.serial.open_settle_ms,
            0,
            10_000,
        )?;
        check.within_int(
            "serial.mega_usb_settle_ms",
            self.serial.mega_usb_settle_ms,
            0,
            10_000,
        )?;
        check.within_int(
            "serial.mega_usb_answer_lag_periods",
            u64::from(self.serial.mega_usb_answer_lag_periods),
            0,
            2,
        )?;
        Ok(())
    }

    /// `[controller]`, first part: the loop rate, the gait, the poses, the soft start and the
    /// attitude filter.
    fn validate_controller_gait(&self, check: &Check) -> Result<(), ConfigError> {
        let g = &self.geometry;
        let c = &self.controller;
        check.within("controller.rate_hz", c.rate_hz, 1.0, 2000.0)?;
        check.positive("controller.gait_period_s", c.gait_period_s)?;
        if c.gait_period_s < 4.0 / c.rate_hz {
            return Err(check.fail(
                "controller.gait_period_s",
                c.gait_period_s,
                "must last at least four control periods",
            ));
        }
        check.within("controller.duty_factor", c.duty_factor, 0.05, 0.95)?;
        let leg_len = g.upper_leg_m + g.lower_leg_m + g.foot_radius_m;
        check.within(
            "controller.stance_height_m",
            c.stance_height_m,
            0.3 * leg_len,
            leg_len,
        )?;
        check.positive("controller.max_joint_speed_rad_s", c.max_joint_speed_rad_s)?;
        // The crouch must be lower than standing and no deeper than the standing pose's own
        // lower bound (beyond it the knee runs into its stop).
        check.within(
            "controller.rest_height_m",
            c.rest_height_m,
            0.3 * leg_len,
            c.stance_height_m,
        )?;
        check.within(
            "controller.soft_start_hold_s",
            c.soft_start_hold_s,
            0.0,
            10.0,
        )?;
        check.within(
            "controller.soft_start_ramp_s",
            c.soft_start_ramp_s,
            0.1,
            30.0,
        )?;
        check.within("controller.gyro_bias_tau_s", c.gyro_bias_tau_s, 1.0, 3600.0)?;
        check.within("controller.accel_lowpass_s", c.accel_lowpass_s, 0.0, 1.0)?;
        check.within(
            "controller.soft_start_leg_interval_s",
            c.soft_start_leg_interval_s,
            0.0,
            5.0,
        )?;
        check.positive("controller.attitude_filter_tau_s", c.attitude_filter_tau_s)?;
        check.within_int("controller.rt_priority", u64::from(c.rt_priority), 1, 99)?;
        Ok(())
    }

    /// `[controller]`, second part: stale answers, lockstep, stops, the link and its timing
    /// margins, and the bounds of the filter and the stance law.
    fn validate_controller_safety(&self, check: &Check) -> Result<(), ConfigError> {
        let c = &self.controller;
        check.within_int(
            "controller.stale_limit_ticks",
            u64::from(c.stale_limit_ticks),
            1,
            1000,
        )?;
        check.positive("controller.lockstep_timeout_s", c.lockstep_timeout_s)?;
        check.positive("controller.lockstep_patience_s", c.lockstep_patience_s)?;
        check.within("controller.stop_ramp_s", c.stop_ramp_s, 0.0, 10.0)?;
        check.within("controller.stop_hold_s", c.stop_hold_s, 0.0, 10.0)?;
        check.within_int(
            "controller.resume_after_fresh",
            u64::from(c.resume_after_fresh),
            1,
            100_000,
        )?;
        check.within(
            "controller.link_loss_s",
            c.link_loss_s,
            f64::from(c.stale_limit_ticks) * c.period_s(),
            self.sim.watchdog_ms / 1000.0,
        )?;
        check.within_int(
            "controller.probe_round_trips",
            u64::from(c.probe_round_trips),
            0,
            100_000,
        )?;
        check.within("controller.probe_max_share", c.probe_max_share, 0.01, 10.0)?;
        check.within_int("controller.hello_tries", u64::from(c.hello_tries), 1, 1000)?;
        check.within("controller.hello_wait_s", c.hello_wait_s, 0.001, 60.0)?;
        check.within("controller.plan_max_s", c.plan_max_s, 0.01, 86_400.0)?;
        check.within("controller.link_share", c.link_share, 0.01, 1.0)?;
        check.within(
            "controller.write_timeout_share",
            c.write_timeout_share,
            0.01,
            1.0,
        )?;
        check.within(
            "controller.overrun_margin_share",
            c.overrun_margin_share,
            0.0,
            1.0,
        )?;
        check.within(
            "controller.max_filter_dt_s",
            c.max_filter_dt_s,
            c.period_s(),
            10.0,
        )?;
        check.within(
            "controller.max_attitude_correction_rad",
            c.max_attitude_correction_rad,
            0.0,
            std::f64::consts::FRAC_PI_2,
        )?;
        Ok(())
    }

    /// `[sim]`: a physics step that divides the control period.
    fn validate_sim(&self, check: &Check) -> Result<(), ConfigError> {
        let c = &self.controller;
        let sim = &self.sim;
        check.within("sim.physics_dt_s", sim.physics_dt_s, 1e-5, 0.01)?;
        let steps = c.period_s() / sim.physics_dt_s;
        if (steps - steps.round()).abs() > 1e-6 {
            return Err(check.fail(
                "sim.physics_dt_s",
                sim.physics_dt_s,
                format!(
                    "must divide the control period ({} s) into whole steps",
                    c.period_s()
                ),
            ));
        }
        check.within_int(
            "sim.solver_iterations",
            u64::from(sim.solver_iterations),
            1,
            64,
        )?;
        check.within_int(
            "sim.internal_pgs_iterations",
            u64::from(sim.internal_pgs_iterations),
            1,
            64,
        )?;
        check.within("sim.ground_friction", sim.ground_friction, 0.0, 5.0)?;
        check.within("sim.link_friction", sim.link_friction, 0.0, 5.0)?;
        check.within("sim.restitution", sim.restitution, 0.0, 1.0)?;
        check.within(
            "sim.mujoco_contact_time_s",
            sim.mujoco_contact_time_s,
            2.0 * sim.physics_dt_s,
            1.0,
        )?;
        check.positive("sim.watchdog_ms", sim.watchdog_ms)?;
        Ok(())
    }

    /// `[rig]`: a platform above the robot, and one to [`MAX_ROPE_LINES`] lines, each attached
    /// on the body and anchored above it.
    fn validate_rig(&self, check: &Check) -> Result<(), ConfigError> {
        let rig = &self.rig;
        let r = &self.robot;
        check.positive("rig.platform_height_m", rig.platform_height_m)?;
        if rig.platform_height_m <= r.extended_height_m {
            return Err(check.fail(
                "rig.platform_height_m",
                rig.platform_height_m,
                format!(
                    "must be above the robot's extended height ({} m)",
                    r.extended_height_m
                ),
            ));
        }
        if rig.line_count() == 0 {
            return Err(check.fail(
                "rig.ropes",
                "no lines",
                "must hold at least one rope with at least one line",
            ));
        }
        if rig.line_count() > MAX_ROPE_LINES {
            return Err(check.fail(
                "rig.ropes",
                format!("{} lines", rig.line_count()),
                format!("must hold at most {MAX_ROPE_LINES} lines in all"),
            ));
        }
        for (i, rope) in rig.ropes.iter().enumerate() {
            let key = |k: &str| format!("rig.ropes[{i}].{k}");
            check.positive(&key("stiffness_n_per_m"), rope.stiffness_n_per_m)?;
            check.non_negative(&key("damping_n_s_per_m"), rope.damping_n_s_per_m)?;
            if rope.lines.is_empty() {
                return Err(check.fail(&key("lines"), "[]", "must hold at least one line"));
            }
            for (j, line) in rope.lines.iter().enumerate() {
                let lkey = |k: &str| format!("rig.ropes[{i}].lines[{j}].{k}");
                for (k, v) in line.attach_m.iter().enumerate() {
                    check.finite(&format!("{}[{k}]", lkey("attach_m")), *v)?;
                }
                for (k, v) in line.anchor_m.iter().enumerate() {
                    check.finite(&format!("{}[{k}]", lkey("anchor_m")), *v)?;
                }
                let [x, y, z] = line.attach_m;
                if x.abs() > r.body_length_m || y.abs() > r.body_width_m || z.abs() > 0.5 {
                    return Err(check.fail(
                        &lkey("attach_m"),
                        format!("[{x}, {y}, {z}]"),
                        "must lie on or near the body (within its length, width and 0.5 m)",
                    ));
                }
                let anchor_z = rig.platform_height_m + line.anchor_m[2];
                if anchor_z <= r.extended_height_m {
                    return Err(check.fail(
                        &lkey("anchor_m"),
                        format!("{:?}", line.anchor_m),
                        format!(
                            "puts the anchor {anchor_z} m up, not above the robot's extended height ({} m)",
                            r.extended_height_m
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// `[[servos]]`: one per leg and joint on its own channel, each range within the servo's
    /// pulses.
    fn validate_servos(&self, check: &Check) -> Result<(), ConfigError> {
        if self.servos.len() != SERVO_COUNT {
            return Err(check.fail(
                "servos",
                format!("{} entries", self.servos.len()),
                format!("must have exactly {SERVO_COUNT} entries, one per leg and joint"),
            ));
        }
        let model = &self.servo_model;
        for (i, s) in self.servos.iter().enumerate() {
            let key = |k: &str| format!("servos[{i}].{k}");
            if usize::from(s.channel) >= SERVO_COUNT {
                return Err(check.fail(&key("channel"), s.channel, "must be within 0..=11"));
            }
            if let Some(j) = self.servos[..i].iter().position(|o| o.channel == s.channel) {
                return Err(check.fail(
                    &key("channel"),
                    s.channel,
                    format!("is already used by servos[{j}]"),
                ));
            }
            if let Some(j) = self.servos[..i]
                .iter()
                .position(|o| o.leg == s.leg && o.joint == s.joint)
            {
                return Err(check.fail(
                    &key("joint"),
                    format!("{:?}/{:?}", s.leg, s.joint),
                    format!("is already calibrated by servos[{j}]"),
                ));
            }
            if s.direction != 1 && s.direction != -1 {
                return Err(check.fail(&key("direction"), s.direction, "must be 1 or -1"));
            }
            check.within(
                &key("neutral_us"),
                s.neutral_us,
                model.pulse_min_us,
                model.pulse_max_us,
            )?;
            check.finite(&key("neutral_rad"), s.neutral_rad)?;
            check.positive(&key("us_per_rad"), s.us_per_rad)?;
            check.within(
                &key("min_rad"),
                s.min_rad,
                -std::f64::consts::PI,
                std::f64::consts::PI,
            )?;
            check.within(
                &key("max_rad"),
                s.max_rad,
                -std::f64::consts::PI,
                std::f64::consts::PI,
            )?;
            if s.min_rad >= s.max_rad {
                return Err(check.fail(
                    &key("min_rad"),
                    s.min_rad,
                    format!("must be < max_rad ({})", s.max_rad),
                ));
            }
            for (k, angle) in [("min_rad", s.min_rad), ("max_rad", s.max_rad)] {
                let pulse =
                    s.neutral_us + f64::from(s.direction) * s.us_per_rad * (angle - s.neutral_rad);
                if pulse < model.pulse_min_us - 1e-9 || pulse > model.pulse_max_us + 1e-9 {
                    return Err(check.fail(
                        &key(k),
                        angle,
                        format!(
                            "maps to a pulse of {pulse:.1} µs, outside the servo's {}..={} µs",
                            model.pulse_min_us, model.pulse_max_us
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
