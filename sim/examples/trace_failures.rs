//! Prints a trace of the failure self-tests' scripts (issue 23, item 4): time, roll, up axis,
//! body height, rope force, line penetration, the deepest contact, whether any part but the
//! feet is on the ground.
//! `cargo run --release -p slimdog-sim --example trace_failures [nose-dive|roll|turned-over]`;
//! with `--features mujoco`, `... -- roll mujoco` traces the MuJoCo robot.

use slimdog_config::RobotConfig;
use slimdog_sim::physics::Probes;
use slimdog_sim::selftest::failures::{Script, roll_rad, run_script_on};
use slimdog_sim::selftest::up_z;

fn trace<P: Probes>(
    robot: &RobotConfig,
    wanted: Option<&str>,
) -> Result<(), Box<dyn std::error::Error>> {
    for script in Script::ALL {
        if wanted.is_some_and(|w| w != script.name()) {
            continue;
        }
        println!("# {}", script.name());
        println!(
            "t_s roll_deg up_z body_z_m rope_n line_pen_mm contact_pen_mm on_ground held contacts"
        );
        let mut k = 0u64;
        run_script_on::<P>(robot, 1, script, &mut |p| {
            k += 1;
            if k % 20 == 1 {
                let w = p.world;
                let rope = w.rope();
                let contacts: u8 = rope.line_contact_count.iter().sum();
                println!(
                    "{:.2} {:.1} {:.3} {:.3} {:.2} {:.3} {:.2} {} {} {}",
                    p.t_s,
                    roll_rad(w).to_degrees(),
                    up_z(w),
                    w.body_state().position[2],
                    rope.tension_n,
                    w.rope_line_penetration_m() * 1000.0,
                    w.max_penetration_m() * 1000.0,
                    u8::from(w.body_or_link_on_ground()),
                    u8::from(p.held),
                    contacts
                );
            }
        })?;
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let robot = RobotConfig::embedded_default()?;
    let wanted = std::env::args().nth(1).filter(|w| w != "all");
    match std::env::args().nth(2).as_deref() {
        None | Some("rapier") => trace::<slimdog_sim::model::World>(&robot, wanted.as_deref()),
        #[cfg(feature = "mujoco")]
        Some("mujoco") => trace::<slimdog_sim::mujoco::MjWorld>(&robot, wanted.as_deref()),
        Some(other) => Err(format!(
            "no engine {other:?} in this build (rapier; mujoco with --features mujoco)"
        )
        .into()),
    }
}
