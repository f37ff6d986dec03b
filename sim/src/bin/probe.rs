fn main() {
    let mut robot = slimdog_config::RobotConfig::embedded_default().unwrap();
    for (dt, it) in [(0.001, 4), (0.001, 2), (0.0025, 4), (0.0025, 2), (0.0025, 1), (0.005, 4), (0.005, 2)] {
        robot.sim.physics_dt_s = dt;
        robot.sim.solver_iterations = it;
        let r = slimdog_sim::selftest::run(&robot, 1).unwrap();
        println!("dt {dt} it {it}: limp {:.3} stand {:.4} high {:.3} pen {:.2} mm h {:.4} factor {:.1} median {:.1} us", r.limp_rope_share, r.stand_robot_share, r.high_support_rope_share, r.max_foot_penetration_mm, r.stand_body_height_m, r.lockstep_realtime_factor, r.period_median_us);
    }
}
