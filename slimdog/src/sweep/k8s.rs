//! `slimdog sweep --emit k8s`: a Kubernetes Indexed Job (one completion an entry), the
//! ConfigMap with the sweep file, and the report Job to run after it.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde_json::{Value, json};
use slimdog_config::{SchedulerSettings, Sweep};

use super::{Layout, scheduler, time_limit_s};
use crate::run;

/// A Kubernetes object name (RFC 1123 label) from `s`.
pub(super) fn k8s_name(s: &str) -> String {
    let mut out: String = s
        .to_ascii_lowercase()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    out.truncate(50);
    out.trim_matches('-').to_string()
}

/// The Kubernetes Job (and its ConfigMap) of a sweep, as JSON documents.
pub fn k8s_documents(sweep: &Sweep, sweep_text: &str) -> anyhow::Result<[Value; 3]> {
    let s = scheduler(sweep)?;
    let image = s.image.as_deref().with_context(|| {
        format!(
            "slimdog sweep --emit k8s: {} has no scheduler.image (the image with the slimdog binaries)",
            sweep.file.display()
        )
    })?;
    let claim = s.results_claim.as_deref().with_context(|| {
        format!(
            "slimdog sweep --emit k8s: {} has no scheduler.results_claim (the volume claim the results go to)",
            sweep.file.display()
        )
    })?;
    let n = sweep.entries().len();
    let name = k8s_name(&format!("slimdog-sweep-{}", sweep.name));
    let out = format!("/results/{}", sweep.name);
    let labels =
        json!({ "app.kubernetes.io/name": "slimdog", "slimdog/sweep": k8s_name(&sweep.name) });
    let config_map = json!({
        "apiVersion": "v1",
        "kind": "ConfigMap",
        "metadata": { "name": name, "labels": labels },
        "data": { "sweep.toml": sweep_text },
    });
    let volumes = json!([
        { "name": "sweep", "configMap": { "name": name } },
        { "name": "results", "persistentVolumeClaim": { "claimName": claim } },
    ]);
    let mounts = json!([
        { "name": "sweep", "mountPath": "/sweep", "readOnly": true },
        { "name": "results", "mountPath": "/results" },
    ]);
    let resources = json!({
        "requests": { "cpu": s.cpus_per_task.to_string(), "memory": format!("{}Mi", s.memory_mb) },
        "limits": { "memory": format!("{}Mi", s.memory_mb) },
    });
    let job = json!({
        "apiVersion": "batch/v1",
        "kind": "Job",
        "metadata": { "name": name, "labels": labels },
        "spec": {
            "completionMode": "Indexed",
            "completions": n,
            "parallelism": s.parallelism.map_or(n, |p| (p as usize).min(n)),
            // A failed index is retried on its own; the retry resumes the entry's run.
            "backoffLimitPerIndex": 2,
            "maxFailedIndexes": n,
            "template": {
                "metadata": { "labels": labels },
                "spec": {
                    "restartPolicy": "Never",
                    "activeDeadlineSeconds": time_limit_s(sweep)?,
                    "containers": [{
                        "name": "entry",
                        "image": image,
                        "command": ["slimdog"],
                        "args": ["sweep", "/sweep/sweep.toml", "--entry", "$(JOB_COMPLETION_INDEX)", "--out", out],
                        "env": [{
                            "name": "JOB_COMPLETION_INDEX",
                            "valueFrom": { "fieldRef": { "fieldPath": "metadata.annotations['batch.kubernetes.io/job-completion-index']" } },
                        }],
                        "resources": resources,
                        "volumeMounts": mounts,
                    }],
                    "volumes": volumes,
                },
            },
        },
    });
    let report = report_job(&name, &labels, image, &out, s, &mounts, &volumes);
    Ok([config_map, job, report])
}

/// The report Job: `slimdog sweep --report-only` over the results volume.
fn report_job(
    name: &str,
    labels: &Value,
    image: &str,
    out: &str,
    s: &SchedulerSettings,
    mounts: &Value,
    volumes: &Value,
) -> Value {
    json!({
        "apiVersion": "batch/v1",
        "kind": "Job",
        "metadata": { "name": format!("{name}-report"), "labels": labels },
        "spec": {
            "completions": 1,
            "backoffLimit": 1,
            "template": {
                "metadata": { "labels": labels },
                "spec": {
                    "restartPolicy": "Never",
                    "containers": [{
                        "name": "report",
                        "image": image,
                        "command": ["slimdog"],
                        "args": ["sweep", "/sweep/sweep.toml", "--out", out, "--report-only"],
                        "resources": { "requests": { "cpu": "1", "memory": format!("{}Mi", s.memory_mb) }, "limits": { "memory": format!("{}Mi", s.memory_mb) } },
                        "volumeMounts": mounts,
                    }],
                    "volumes": volumes,
                },
            },
        },
    })
}

/// Write the Job with its ConfigMap, and the report Job; what was written, each with what it is.
pub(super) fn emit_k8s(
    sweep: &Sweep,
    file: &Path,
    layout: &Layout,
) -> anyhow::Result<Vec<(PathBuf, String)>> {
    // A pod sees only the sweep file (in the ConfigMap): it must not refer to other files.
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let raw: toml::Table = text
        .parse()
        .with_context(|| format!("parsing {}", file.display()))?;
    refuse_file_references(file, &raw)?;
    let docs = k8s_documents(sweep, &text)?;
    std::fs::create_dir_all(&layout.out)
        .with_context(|| format!("creating {}", layout.out.display()))?;
    let mut sweep_yaml = String::new();
    for d in &docs[..2] {
        sweep_yaml.push_str("---\n");
        sweep_yaml.push_str(&serde_json::to_string_pretty(d)?);
        sweep_yaml.push('\n');
    }
    let a = layout.out.join("sweep-k8s.yaml");
    run::write_atomic(&a, sweep_yaml.as_bytes())?;
    let b = layout.out.join("sweep-k8s-report.yaml");
    run::write_atomic(
        &b,
        format!("---\n{}\n", serde_json::to_string_pretty(&docs[2])?).as_bytes(),
    )?;
    let job = docs[1]["metadata"]["name"].as_str().unwrap_or_default();
    Ok(vec![
        (
            a.clone(),
            format!(
                "the ConfigMap and the Indexed Job ({} completions); kubectl apply -f {}",
                sweep.entries().len(),
                a.display()
            ),
        ),
        (
            b.clone(),
            format!(
                "the report, after it: kubectl wait --for=condition=complete --timeout=-1s job/{job} && kubectl apply -f {}",
                b.display()
            ),
        ),
    ])
}

/// A sweep file that refers to other files (a robot, experiments not shipped) is refused: a pod
/// sees only the sweep file.
fn refuse_file_references(file: &Path, raw: &toml::Table) -> anyhow::Result<()> {
    let header = raw.get("sweep").and_then(toml::Value::as_table);
    let mut files: Vec<String> = Vec::new();
    if let Some(r) = header
        .and_then(|h| h.get("robot"))
        .and_then(toml::Value::as_str)
    {
        files.push(r.to_string());
    }
    for e in header
        .and_then(|h| h.get("experiments"))
        .and_then(toml::Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(toml::Value::as_str)
    {
        if slimdog_config::embedded_experiment_text(e).is_none() {
            files.push(e.to_string());
        }
    }
    if !files.is_empty() {
        bail!(
            "slimdog sweep --emit k8s: {} refers to files ({}) that a pod does not see (it gets the sweep file alone, in a ConfigMap): use the shipped experiments and robot, or build the files into the image and refer to them by absolute path",
            file.display(),
            files.join(", ")
        );
    }
    Ok(())
}
