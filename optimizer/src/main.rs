//! `optimizer`: the Bayesian optimiser as a daemon, a JSON-lines ask/tell filter, or a benchmark.
//!
//! ```text
//! optimizer --experiment config/experiments/reducing-support.toml --instance NAME --run-dir DIR
//!           [--robot PATH] [--seed N] [--trials N] [--trot-seconds S]
//! optimizer ask-tell            # JSON lines on stdin/stdout
//! optimizer bench-quality       # the quality suite: 11 functions, 20 seeds, beside random search
//! ```

use std::io::{BufRead, Write};
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use slimdog_config::{Acquisition, ExperimentConfig, OutputWarping};
use slimdog_optimizer::bench::{RunResult, SUITE, Setting, bo_run, quantile, random_run};
use slimdog_optimizer::daemon::{Fixed, Outcome, RunSpec, run, run_gated};

/// Gaussian-process Bayesian optimisation with UCB for Slimdog's gait parameters.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The experiment (schedule, bounds, optimiser settings).
    #[arg(long)]
    experiment: Option<PathBuf>,
    /// The run's instance name (iceoryx2 services slimdog/<instance>/...).
    #[arg(long)]
    instance: Option<String>,
    /// The run directory (journal.jsonl, best.toml). Reusing one resumes it.
    #[arg(long)]
    run_dir: Option<PathBuf>,
    #[command(flatten)]
    robot: slimdog_config::cli::RobotArg,
    /// Override the experiment's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Run only this many search trials (the schedule is compressed to fit).
    #[arg(long)]
    trials: Option<u32>,
    /// Override the trot time, s.
    #[arg(long)]
    trot_seconds: Option<f64>,
    /// Run this one parameter set once instead of searching: h_mm,kp1,kv1,kp2,kv2.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    fixed: Option<Vec<f64>>,
    /// The support of the fixed run, cm, or "none" (default: the experiment's final support).
    #[arg(long, requires = "fixed")]
    support: Option<String>,
    /// Before each new support height, print `{"support_request": {...}}` on stdout and wait
    /// for a line on stdin: "ok" goes on, anything else (or end of input) stops the run. For a
    /// real robot, whose rope an operator sets by hand.
    #[arg(long)]
    confirm_support: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// JSON lines: {"bounds": ...} then {"ask": true} / {"tell": {...}} / {"best": true}.
    AskTell,
    /// Final simple regret on the quality suite (eleven standard functions, 2-10 dimensions,
    /// some multimodal, heavy-tailed or noisy), per seed, beside random search: a table on
    /// stdout and, with --out, one JSON line per run (the peers' script reads them).
    BenchQuality {
        /// Evaluations per run.
        #[arg(long, default_value_t = 60)]
        budget: u32,
        /// Seeds per function (0, 1, ...).
        #[arg(long, default_value_t = 20)]
        seeds: u64,
        /// Only these functions (comma-separated names; default all).
        #[arg(long, value_delimiter = ',')]
        functions: Option<Vec<String>>,
        /// Settings to run: acquisition[+yj], comma-separated (ucb, log-ei, budget; +yj warps
        /// the outputs).
        #[arg(long, value_delimiter = ',', default_value = "budget")]
        settings: Vec<String>,
        /// Write one JSON line per run here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Candidates per acquisition (default: the library's).
        #[arg(long)]
        candidates: Option<u32>,
    },
}

fn main() -> anyhow::Result<()> {
    slimdog_config::logging::init();
    let cli = Cli::parse();
    match cli.command {
        Some(Command::AskTell) => ask_tell(),
        Some(Command::BenchQuality {
            budget,
            seeds,
            functions,
            settings,
            out,
            candidates,
        }) => bench_quality(budget, seeds, functions, &settings, out, candidates),
        None => daemon(cli),
    }
}

/// `optimizer ask-tell`: one JSON answer on stdout for each JSON line on stdin.
fn ask_tell() -> anyhow::Result<()> {
    let mut session = slimdog_optimizer::asktell::Session::new();
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line.context("reading stdin")?;
        let answer = session.handle(&line);
        writeln!(out, "{answer}")?;
        out.flush()?;
    }
    Ok(())
}

/// Print `e` and exit with "do not retry": a config that does not load, or a run directory
/// that is not this run's, will not change by starting again; this tells `slimdog run` so.
fn refuse(e: &dyn std::fmt::Display) -> ! {
    eprintln!("{e:#}");
    std::process::exit(slimdog_protocol::exit::DO_NOT_RETRY)
}

/// The daemon (no subcommand): load the experiment and robot, run the search (or the
/// `--fixed` set) and say how it ended.
fn daemon(cli: Cli) -> anyhow::Result<()> {
    let (Some(exp), Some(instance), Some(run_dir)) = (cli.experiment, cli.instance, cli.run_dir)
    else {
        bail!(
            "optimizer: the daemon needs --experiment, --instance and --run-dir (or use `optimizer ask-tell`)"
        );
    };
    let robot = cli.robot.load().unwrap_or_else(|e| refuse(&e));
    let mut experiment = ExperimentConfig::load(&exp, &robot).unwrap_or_else(|e| refuse(&e));
    if let Some(seed) = cli.seed {
        experiment.seed = seed;
    }
    let experiment_text = std::fs::read_to_string(&exp)
        .with_context(|| format!("optimizer: reading {}", exp.display()))?;
    let robot_text = match cli.robot.path() {
        Some(p) => std::fs::read_to_string(p)
            .with_context(|| format!("optimizer: reading {}", p.display()))?,
        None => slimdog_config::DEFAULT_ROBOT_TOML.to_string(),
    };
    let mut spec = RunSpec::new(experiment, &robot, instance, run_dir)
        .with_files(&experiment_text, &robot_text);
    spec.trials = cli.trials;
    spec.trot_s = cli.trot_seconds;
    if let Some(x) = cli.fixed {
        spec.fixed = Some(fixed_run(x, cli.support.as_deref(), &spec)?);
    }
    let outcome = if cli.confirm_support {
        run_gated(&spec, &mut ask_operator)
    } else {
        run(&spec)
    };
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) if e.is_permanent() => refuse(&e),
        Err(e) => return Err(e.into()),
    };
    match outcome {
        Outcome::Done(best) => {
            // The result is best.toml in the run directory (BestFile); this line is
            // for people.
            eprintln!(
                "optimizer: done: P1 {:.2}% (trial {}); {} written",
                best.p1.fitness_pct,
                best.p1.trial + 1,
                slimdog_rundir::RunDir::new(&spec.run_dir).best().display()
            );
            Ok(())
        }
        Outcome::Interrupted => {
            eprintln!("optimizer: interrupted; resume with the same --run-dir");
            std::process::exit(130);
        }
    }
}

/// The `--fixed` run of parameter set `x` at `--support` (cm or "none"; default the
/// experiment's final support), or why it cannot be run.
fn fixed_run(x: Vec<f64>, support: Option<&str>, spec: &RunSpec) -> anyhow::Result<Fixed> {
    let x: [f64; slimdog_protocol::PARAM_COUNT] = x
        .try_into()
        .map_err(|_| anyhow::anyhow!("optimizer: --fixed takes five numbers"))?;
    if let Some(bad) = x.iter().find(|v| !v.is_finite()) {
        bail!("optimizer: --fixed has a value that is not a finite number: {bad}");
    }
    let support_m = match support {
        None => spec
            .experiment
            .final_support()
            .and_then(slimdog_config::Support::height_m),
        Some(text) => text
            .parse::<slimdog_config::Support>()
            .map_err(|e| anyhow::anyhow!("optimizer: --support {e}"))?
            .height_m(),
    };
    if let Some(m) = support_m
        && m > spec.max_support_m
    {
        bail!(
            "optimizer: --support {:.1} cm is above the robot's extended height ({:.1} cm)",
            m * 100.0,
            spec.max_support_m * 100.0
        );
    }
    Ok(Fixed { x, support_m })
}

/// `optimizer bench-quality`: the suite's functions (or those named), each run with every
/// setting and with random search over the seeds; a table on stdout, with `out` a JSON line
/// per run.
fn bench_quality(
    budget: u32,
    seeds: u64,
    functions: Option<Vec<String>>,
    settings: &[String],
    out: Option<PathBuf>,
    candidates: Option<u32>,
) -> anyhow::Result<()> {
    let settings = parse_settings(settings, candidates)?;
    let suite: Vec<_> = SUITE
        .iter()
        .filter(|tf| {
            functions
                .as_ref()
                .is_none_or(|f| f.iter().any(|n| n.eq_ignore_ascii_case(tf.name)))
        })
        .collect();
    if suite.is_empty() {
        bail!("optimizer: no function of the suite matches {functions:?}");
    }
    let mut file = match &out {
        Some(p) => {
            Some(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)
        }
        None => None,
    };
    println!(
        "budget {budget}, seeds 0..{seeds}; regret on the noiseless function: median [q25, q75]"
    );
    println!();
    println!(
        "| function | peer | median | q25 | q75 | ms per suggestion (wall) | ms (CPU) | likelihood evaluations per fit |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for tf in suite {
        let mut rows: Vec<Vec<RunResult>> = Vec::new();
        for setting in &settings {
            rows.push(
                (0..seeds)
                    .map(|s| bo_run(tf, budget, s, *setting))
                    .collect(),
            );
        }
        rows.push((0..seeds).map(|s| random_run(tf, budget, s)).collect());
        for runs in rows {
            bench_row(tf.name, &runs, file.as_mut())?;
        }
    }
    Ok(())
}

/// The `--settings` of bench-quality (acquisition, optionally `+yj`), with `candidates` per
/// acquisition.
fn parse_settings(settings: &[String], candidates: Option<u32>) -> anyhow::Result<Vec<Setting>> {
    settings
        .iter()
        .map(|s| {
            let (a, w) = match s.strip_suffix("+yj") {
                Some(a) => (a, OutputWarping::YeoJohnson),
                None => (s.as_str(), OutputWarping::None),
            };
            let acquisition = match a {
                "ucb" => Acquisition::Ucb,
                "log-ei" => Acquisition::LogEi,
                "budget" => Acquisition::Budget,
                other => bail!("optimizer: unknown setting {other:?} (ucb, log-ei, budget, each optionally +yj)"),
            };
            Ok(Setting {
                acquisition,
                warping: w,
                candidates,
            })
        })
        .collect::<anyhow::Result<_>>()
}

/// One peer's runs of function `name`: their JSON lines to `file`, if any, and the table's
/// row (regret quantiles, time per suggestion, likelihood evaluations per fit).
fn bench_row(
    name: &str,
    runs: &[RunResult],
    file: Option<&mut std::fs::File>,
) -> anyhow::Result<()> {
    if let Some(f) = file {
        for r in runs {
            writeln!(f, "{}", serde_json::to_string(r)?)?;
        }
    }
    let mut regrets: Vec<f64> = runs.iter().map(|r| r.regret).collect();
    let ms =
        1e3 * runs.iter().map(|r| r.seconds_per_suggestion).sum::<f64>() / runs.len().max(1) as f64;
    let cpu_ms = 1e3
        * runs
            .iter()
            .map(|r| r.cpu_seconds_per_suggestion)
            .sum::<f64>()
        / runs.len().max(1) as f64;
    let evals = runs.iter().map(|r| r.evaluations_per_fit).sum::<f64>() / runs.len().max(1) as f64;
    println!(
        "| {} | {} | {:.4} | {:.4} | {:.4} | {ms:.2} | {cpu_ms:.2} | {evals:.1} |",
        name,
        runs.first().map_or("", |r| r.peer.as_str()),
        quantile(&mut regrets, 0.5),
        quantile(&mut regrets, 0.25),
        quantile(&mut regrets, 0.75),
    );
    Ok(())
}

/// The support gate over stdin/stdout (see `--confirm-support`).
fn ask_operator(trial: u32, support_m: Option<f64>) -> bool {
    let request = slimdog_rundir::support::SupportRequest::new(trial, support_m).to_line();
    let mut out = std::io::stdout().lock();
    if writeln!(out, "{request}")
        .and_then(|()| out.flush())
        .is_err()
    {
        return false;
    }
    let mut line = String::new();
    match std::io::stdin().lock().read_line(&mut line) {
        Ok(n) if n > 0 => line.trim() == "ok",
        _ => false,
    }
}
