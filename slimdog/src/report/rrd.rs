//! `report.rrd`: the report's replays in a Rerun recording, laid over each other.

use std::path::Path;

use anyhow::Context;

use super::{RunData, short};

/// `report.rrd`: one replay of each run's P1, P2 and P3 (the first that stayed upright, else
/// the first) on the `trial_time` timeline, laid over each other in the viewer.
pub(super) fn write_report_rrd(path: &Path, data: &[RunData]) -> anyhow::Result<()> {
    let mut traces = Vec::new();
    for (k, r) in data.iter().enumerate() {
        for (which, set) in [
            ("P1", Some(&r.p1)),
            ("P2", Some(&r.p2)),
            ("P3", r.p3.as_ref()),
        ] {
            let Some(set) = set else { continue };
            let Some(rep) = set.replays.iter().find(|x| !x.fell).or(set.replays.first()) else {
                continue;
            };
            traces.push(viewer_bridge::compare::Trace {
                entity: format!("run{k}/{}", which.to_lowercase()),
                label: format!(
                    "{} {which} (seed {}, {:.1} %{})",
                    short(&r.name),
                    rep.seed,
                    rep.fitness_pct,
                    if rep.fell { ", fell" } else { "" }
                ),
                t_s: rep.t_s.clone(),
                hip_rad: rep.hip_deg.iter().map(|d| d.to_radians()).collect(),
                knee_rad: rep.knee_deg.iter().map(|d| d.to_radians()).collect(),
                cog_m: rep.cog_m.clone(),
            });
        }
    }
    viewer_bridge::compare::write(path, &traces)
        .with_context(|| format!("slimdog report: writing {}", path.display()))
}
