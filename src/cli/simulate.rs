//! `swarmrig simulate clustering|crossroad|circle`: the dissertation's
//! experiments, with one JSON object (`--format json`) or a text table, and
//! per-step CSV series with `--out DIR`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::ValueEnum;
use rayon::prelude::*;
use serde::Serialize;

use super::{BadInput, Format};
use crate::control::apf::{Apf, ApfParams};
use crate::control::hierarchical::{HierParams, Hierarchical};
use crate::control::segclu::{Potential, SegCluParams};
use crate::control::swarm::{Sampled, SwarmController};
use crate::control::vo::VoParams;
use crate::sim::clustering::{self, ClusteringSetup};
use crate::sim::navigation::{self, NavSetup};
use crate::sim::{Aggregate, RunResult, Series};

/// Scenarios.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Segregated clustering under the differential potential (Fig. 3.2).
    Clustering(ClusteringArgs),
    /// Teams swapping places across a crossroad (Figs. 4.4–4.6).
    Crossroad(CrossroadArgs),
    /// RVO2's Circle benchmark.
    Circle(CircleArgs),
}

/// Output options shared by the scenarios.
#[derive(Debug, clap::Args)]
pub struct OutputArgs {
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
    /// Write per-step metric series as CSV into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `simulate clustering`.
#[derive(Debug, clap::Args)]
pub struct ClusteringArgs {
    /// Robots.
    #[arg(long, default_value_t = 150)]
    pub robots: usize,
    /// Robot types (must divide the robots evenly).
    #[arg(long, default_value_t = 5)]
    pub types: usize,
    /// Dimensions, 2 or 3.
    #[arg(long, default_value_t = 2)]
    pub dims: usize,
    /// Independent runs.
    #[arg(long, default_value_t = 1)]
    pub runs: usize,
    /// Steps per run.
    #[arg(long, default_value_t = 10_000)]
    pub steps: u64,
    /// Time step.
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    pub dt: f64,
    /// d_AA.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub d_aa: f64,
    /// d_AB.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    pub d_ab: f64,
    /// α.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub alpha: f64,
    /// Pair potential.
    #[arg(long, value_enum, default_value_t = PotentialArg::Ours)]
    pub potential: PotentialArg,
    /// Seed of the first run; run r uses seed + r.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// `--potential`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PotentialArg {
    /// Eq. 3.3.
    Ours,
    /// Eq. 3.16.
    Kumar,
}

/// `--controller`.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum ControllerArg {
    /// Virtual Group Velocity Obstacle.
    Vgvo,
    /// Reciprocal Velocity Obstacle.
    Rvo,
    /// Attractive/repulsive potential field.
    Apf,
    /// Hierarchical abstraction.
    Hierarchical,
}

/// `simulate crossroad`.
#[derive(Debug, clap::Args)]
pub struct CrossroadArgs {
    /// Robots, split equally into the groups.
    #[arg(long, default_value_t = 200)]
    pub robots: usize,
    /// Teams, 2 or 4.
    #[arg(long, default_value_t = 2)]
    pub groups: usize,
    /// Controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Vgvo)]
    pub controller: ControllerArg,
    /// VO samples per robot and step.
    #[arg(long, default_value_t = 150)]
    pub samples: usize,
    /// Independent runs.
    #[arg(long, default_value_t = 1)]
    pub runs: usize,
    /// Seed of the first run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Step limit.
    #[arg(long, default_value_t = 4000)]
    pub max_steps: u64,
    /// Output.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// `simulate circle`.
#[derive(Debug, clap::Args)]
pub struct CircleArgs {
    /// Agents.
    #[arg(long, default_value_t = 250)]
    pub agents: usize,
    /// Controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Rvo)]
    pub controller: ControllerArg,
    /// VO samples per agent and step.
    #[arg(long, default_value_t = 250)]
    pub samples: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Step limit.
    #[arg(long, default_value_t = 10_000)]
    pub max_steps: u64,
    /// Output.
    #[command(flatten)]
    pub output: OutputArgs,
}

#[derive(Serialize)]
struct Report<'a, P: Serialize> {
    scenario: &'static str,
    parameters: P,
    runs: &'a [RunResult],
    aggregate: Aggregate,
}

fn bar(len: u64, msg: String) -> indicatif::ProgressBar {
    let b = if std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(len)
    } else {
        indicatif::ProgressBar::hidden()
    };
    b.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    b.set_message(msg);
    b
}

fn write_series(dir: &Path, name: &str, s: &Series) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(name);
    let mut w =
        csv::Writer::from_path(&path).with_context(|| format!("writing {}", path.display()))?;
    let mut header = vec!["step".to_string()];
    header.extend(s.columns.iter().cloned());
    w.write_record(&header)?;
    for (step, vals) in &s.rows {
        let mut rec = vec![step.to_string()];
        rec.extend(vals.iter().map(|v| format!("{v:.6}")));
        w.write_record(&rec)?;
    }
    w.flush()?;
    Ok(())
}

fn print_report<P: Serialize>(
    format: Format,
    scenario: &'static str,
    parameters: P,
    runs: &[RunResult],
) -> Result<()> {
    let aggregate = Aggregate::of(runs);
    match format {
        Format::Json => println!(
            "{}",
            serde_json::to_string(&Report {
                scenario,
                parameters,
                runs,
                aggregate,
            })?
        ),
        Format::Text => {
            println!(
                "{scenario}: {} run(s), {:.0}% segregated",
                runs.len(),
                aggregate.fraction_segregated * 100.0
            );
            println!(
                "  {:>6} {:>7} {:>11} {:>10} {:>9} {:>10} {:>10} {:>9}",
                "seed",
                "steps",
                "segregated",
                "final_m",
                "collide",
                "min_sep",
                "complete",
                "at_goal"
            );
            for r in runs {
                let opt = |v: Option<u64>| v.map_or("-".to_string(), |s| s.to_string());
                println!(
                    "  {:>6} {:>7} {:>11} {:>10} {:>9} {:>10.3} {:>10} {:>9}",
                    r.seed,
                    r.steps,
                    r.segregated.map_or("-".into(), |b| b.to_string()),
                    r.final_m.map_or("-".into(), |m| format!("{m:.3}")),
                    r.collisions,
                    r.min_separation,
                    opt(r.completion_step),
                    opt(r.all_at_goal_step)
                );
            }
        }
    }
    Ok(())
}

/// Run.
pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Clustering(a) => {
            let setup = ClusteringSetup {
                robots: a.robots,
                types: a.types,
                dims: a.dims,
                steps: a.steps,
                dt: a.dt,
                params: SegCluParams {
                    alpha: a.alpha,
                    d_aa: a.d_aa,
                    d_ab: a.d_ab,
                    potential: match a.potential {
                        PotentialArg::Ours => Potential::Ours,
                        PotentialArg::Kumar => Potential::Kumar,
                    },
                },
                ..Default::default()
            };
            setup.check().map_err(BadInput)?;
            if a.runs == 0 {
                return Err(BadInput("--runs must be at least 1".into()).into());
            }
            let b = bar(
                a.runs as u64,
                format!("clustering {} robots, {} types", a.robots, a.types),
            );
            let results: Vec<(RunResult, Series)> = (0..a.runs)
                .into_par_iter()
                .map(|r| {
                    let out = clustering::run(&setup, a.seed + r as u64);
                    b.inc(1);
                    out
                })
                .collect();
            b.finish_and_clear();
            if let Some(dir) = &a.output.out {
                for (r, s) in &results {
                    write_series(dir, &format!("clustering-seed{}.csv", r.seed), s)?;
                }
            }
            let runs: Vec<RunResult> = results.into_iter().map(|(r, _)| r).collect();
            print_report(a.output.format, "clustering", setup, &runs)
        }
        Command::Crossroad(a) => {
            let b = bar(
                a.max_steps * a.runs as u64,
                format!("crossroad {:?}", a.controller),
            );
            let mut runs = Vec::new();
            for r in 0..a.runs {
                let seed = a.seed + r as u64;
                let mut setup =
                    navigation::crossroad(a.robots, a.groups, 20.0, 3.0, seed).map_err(BadInput)?;
                setup.max_steps = a.max_steps;
                let (res, series) = run_nav(&setup, a.controller, a.samples, seed, &|s| {
                    b.set_position(r as u64 * a.max_steps + s)
                })?;
                if let Some(dir) = &a.output.out {
                    write_series(
                        dir,
                        &format!("crossroad-{:?}-seed{seed}.csv", a.controller).to_lowercase(),
                        &series,
                    )?;
                }
                runs.push(res);
            }
            b.finish_and_clear();
            print_report(
                a.output.format,
                "crossroad",
                (a.robots, a.groups, format!("{:?}", a.controller)),
                &runs,
            )
        }
        Command::Circle(a) => {
            if a.controller == ControllerArg::Hierarchical {
                return Err(BadInput("circle runs vgvo, rvo or apf".into()).into());
            }
            let mut setup = navigation::circle(a.agents);
            setup.max_steps = a.max_steps;
            let b = bar(a.max_steps, format!("circle {:?}", a.controller));
            let (res, series) = run_nav(&setup, a.controller, a.samples, a.seed, &|s| {
                b.set_position(s)
            })?;
            b.finish_and_clear();
            if let Some(dir) = &a.output.out {
                write_series(
                    dir,
                    &format!("circle-{:?}-seed{}.csv", a.controller, a.seed).to_lowercase(),
                    &series,
                )?;
            }
            print_report(
                a.output.format,
                "circle",
                (a.agents, format!("{:?}", a.controller)),
                &[res],
            )
        }
    }
}

/// Build the controller for a navigation scenario; Circle uses RVO2's example values.
fn run_nav(
    setup: &NavSetup,
    c: ControllerArg,
    samples: usize,
    seed: u64,
    progress: &dyn Fn(u64),
) -> Result<(RunResult, Series)> {
    let circle = !setup.team_metrics;
    let vo = |base: VoParams| {
        let mut p = base;
        p.samples = samples;
        if circle {
            p.max_speed = 2.0;
            p.pref_speed = 1.0;
            p.max_accel = 1.0;
            p.sensing_radius = 15.0;
            p.max_neighbours = Some(10);
            p.omega = 7.5;
        }
        p
    };
    let mut controller: Box<dyn SwarmController> = match c {
        ControllerArg::Vgvo => Box::new(Sampled {
            params: vo(VoParams::vgvo()),
            seed,
        }),
        ControllerArg::Rvo => Box::new(Sampled {
            params: vo(VoParams::rvo()),
            seed,
        }),
        ControllerArg::Apf => Box::new(Apf {
            params: if circle {
                ApfParams {
                    max_speed: 2.0,
                    sensing_radius: 15.0,
                    influence: 3.0,
                    ..Default::default()
                }
            } else {
                ApfParams::default()
            },
        }),
        ControllerArg::Hierarchical => Box::new(Hierarchical::new(HierParams::default())),
    };
    if let ControllerArg::Vgvo | ControllerArg::Rvo = c {
        vo(VoParams::vgvo()).check().map_err(BadInput)?;
    }
    Ok(navigation::run(setup, controller.as_mut(), seed, progress))
}
