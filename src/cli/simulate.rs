//! `swarmrig simulate clustering|crossroad|circle`: the dissertation's
//! experiments, with one JSON object (`--format json`) or a text table, and
//! per-step CSV series with `--out DIR`.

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
use crate::control::vo::{Sampling, VoParams};
use crate::control::ControllerKind;
use crate::sim::clustering::{self, ClusteringSetup};
use crate::sim::navigation::{self, NavSetup};
use crate::sim::{plot, series_mean_std, Aggregate, RunResult, Series};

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
    /// Side of the initial square (cube), in units of d_AA.
    #[arg(long, default_value_t = 12.0)]
    pub spread: f64,
    /// Smallest distance between two robots at the start, in units of d_AA.
    #[arg(long, default_value_t = 0.25)]
    pub min_spacing: f64,
    /// Body radius, in units of d_AA: robots closer than twice this are in
    /// contact (counted as collisions).
    #[arg(long, default_value_t = 0.05)]
    pub body_radius: f64,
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
    /// Virtual Group Velocity Obstacle, the dissertation's (eqs. 4.9–4.15).
    Vgvo,
    /// VGVO with the keep-left social rule (`side_bias` 2).
    VgvoSocial,
    /// `vgvo-social` with weaker cohesion (β 0.1) and ω 5, for completion time.
    VgvoFast,
    /// `vgvo-social` steering round the other teams, β 0.05, ω 3, for completion time.
    VgvoSteer,
    /// Reciprocal Velocity Obstacle.
    Rvo,
    /// Attractive/repulsive potential field.
    Apf,
    /// Hierarchical abstraction.
    Hierarchical,
}

impl ControllerArg {
    /// The controller of that name.
    fn kind(self) -> ControllerKind {
        match self {
            ControllerArg::Vgvo => ControllerKind::Vgvo,
            ControllerArg::VgvoSocial => ControllerKind::VgvoSocial,
            ControllerArg::VgvoFast => ControllerKind::VgvoFast,
            ControllerArg::VgvoSteer => ControllerKind::VgvoSteer,
            ControllerArg::Rvo => ControllerKind::Rvo,
            ControllerArg::Apf => ControllerKind::Apf,
            ControllerArg::Hierarchical => ControllerKind::Hierarchical,
        }
    }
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
    /// Override a controller parameter, e.g. `--param omega=12 --param shape=convex-hull`
    /// (names as in docs/results.md; repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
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
    /// Override a controller parameter (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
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

fn write_series(dir: &Path, name: &str, s: &Series) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(name);
    let mut w = csv::Writer::from_path(&path).with_context(|| format!("writing {}", path.display()))?;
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
    results: &[(RunResult, Series)],
) -> Result<()> {
    let runs: Vec<RunResult> = results.iter().map(|(r, _)| r.clone()).collect();
    let series: Vec<&Series> = results.iter().map(|(_, s)| s).collect();
    let aggregate = Aggregate::of(&runs, &series);
    match format {
        Format::Json => println!(
            "{}",
            serde_json::to_string(&Report {
                scenario,
                parameters,
                runs: &runs,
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
                "  {:>6} {:>7} {:>11} {:>10} {:>9} {:>10} {:>10} {:>9} {:>9}",
                "seed", "steps", "segregated", "final_m", "collide", "min_sep", "complete", "at_goal", "margin"
            );
            for r in &runs {
                let opt = |v: Option<u64>| v.map_or("-".to_string(), |s| s.to_string());
                println!(
                    "  {:>6} {:>7} {:>11} {:>10} {:>9} {:>10.3} {:>10} {:>9} {:>9}",
                    r.seed,
                    r.steps,
                    r.segregated.map_or("-".into(), |b| b.to_string()),
                    r.final_m.map_or("-".into(), |m| format!("{m:.3}")),
                    r.collisions,
                    r.min_separation,
                    opt(r.completion_step),
                    opt(r.all_at_goal_step),
                    r.min_kumar_margin.map_or("-".into(), |m| format!("{m:.3}")),
                );
            }
            for r in runs.iter().filter(|r| r.invalid.is_some()) {
                println!("  seed {}: no verdict, {}", r.seed, r.invalid.as_deref().unwrap_or(""));
            }
            print_summary(&aggregate);
        }
    }
    Ok(())
}

/// The aggregate's counts with their 95 % intervals.
fn print_summary(a: &Aggregate) {
    if let Some(s) = a.segregated {
        println!("  segregated:             {s}");
    }
    if let Some(m) = a.m_zero_throughout {
        println!("  M = 0 at every step:    {m}");
    }
    println!("  no contact event:       {}", a.no_contact);
    if let Some(h) = a.held_without_contact {
        println!("  eq. 4.16 and no contact: {h}");
    }
    if let Some(c) = a.completion_step {
        println!(
            "  completion step:        {:.0} ± {:.0} (95 % CI of the mean, {} runs)",
            c.mean, c.ci95, c.n
        );
    }
}

/// CSV per run, the mean ± sd plot over runs, and snapshots of the first run.
fn write_outputs(dir: &Path, name: &str, results: &[(RunResult, Series)], title: &str, ylabel: &str) -> Result<()> {
    for (r, s) in results {
        write_series(dir, &format!("{name}-seed{}.csv", r.seed), s)?;
    }
    let series: Vec<&Series> = results.iter().map(|(_, s)| s).collect();
    let navigation = name != "clustering";
    let curves: Vec<plot::Curve> = series_mean_std(&series)
        .into_iter()
        // Navigation plots show the d_avg curves (Fig. 4.5); M and separation stay in the CSV.
        .filter(|(c, _)| !navigation || name.starts_with("circle") || c.starts_with("d_"))
        .map(|(label, pts)| plot::Curve {
            label,
            points: pts.into_iter().map(|(s, m, sd)| (s as f64, m, sd)).collect(),
        })
        .collect();
    let plotted = plot::curves(&dir.join(name), &format!("{name}: {title}"), "step", ylabel, &curves).and_then(|()| {
        let (_, first) = &results[0];
        plot::snapshot(
            &dir.join(format!("{name}-initial")),
            &format!("{name}: initial"),
            &first.initial,
            &first.teams,
        )?;
        plot::snapshot(
            &dir.join(format!("{name}-final")),
            &format!("{name}: final"),
            &first.last,
            &first.teams,
        )
    });
    if let Err(e) = plotted {
        tracing::warn!(error = %e, "plots skipped; CSV series written");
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
                spread: a.spread,
                min_spacing: a.min_spacing,
                body_radius: a.body_radius,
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
            let b = super::progress_bar(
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
                write_outputs(dir, "clustering", &results, "M(q, τ) over runs (mean ± 1 sd)", "M")?;
            }
            print_report(a.output.format, "clustering", setup, &results)
        }
        Command::Crossroad(a) => {
            if a.runs == 0 {
                return Err(BadInput("--runs must be at least 1".into()).into());
            }
            let b = super::progress_bar(a.max_steps * a.runs as u64, format!("crossroad {:?}", a.controller));
            let mut results = Vec::new();
            for r in 0..a.runs {
                let seed = a.seed + r as u64;
                let mut setup = navigation::crossroad(a.robots, a.groups, 20.0, 3.0, seed).map_err(BadInput)?;
                setup.max_steps = a.max_steps;
                results.push(run_nav(&setup, a.controller, a.samples, &a.params, seed, &|s| {
                    b.set_position(r as u64 * a.max_steps + s)
                })?);
            }
            b.finish_and_clear();
            let name = format!("crossroad{}-{}", a.groups, format!("{:?}", a.controller).to_lowercase());
            if let Some(dir) = &a.output.out {
                write_outputs(
                    dir,
                    &name,
                    &results,
                    "average distances within and between teams",
                    "d_avg",
                )?;
            }
            print_report(
                a.output.format,
                "crossroad",
                (a.robots, a.groups, format!("{:?}", a.controller)),
                &results,
            )
        }
        Command::Circle(a) => {
            if a.controller == ControllerArg::Hierarchical {
                return Err(BadInput(
                    "circle has one team: it runs vgvo, vgvo-social, vgvo-fast, vgvo-steer, rvo or apf, not hierarchical".into(),
                )
                .into());
            }
            let mut setup = navigation::circle(a.agents);
            setup.max_steps = a.max_steps;
            let b = super::progress_bar(a.max_steps, format!("circle {:?}", a.controller));
            let results = vec![run_nav(&setup, a.controller, a.samples, &a.params, a.seed, &|s| {
                b.set_position(s)
            })?];
            b.finish_and_clear();
            let name = format!("circle-{}", format!("{:?}", a.controller).to_lowercase());
            if let Some(dir) = &a.output.out {
                write_outputs(dir, &name, &results, "smallest centre distance", "distance")?;
            }
            print_report(
                a.output.format,
                "circle",
                (a.agents, format!("{:?}", a.controller)),
                &results,
            )
        }
    }
}

/// Apply `NAME=VALUE` overrides to a parameter struct
/// ([`crate::control::apply_params`]); unknown names and bad values are bad
/// input naming the valid names.
pub fn apply_params<T: Serialize + serde::de::DeserializeOwned>(base: T, overrides: &[String]) -> Result<T, BadInput> {
    let mut table = Vec::new();
    for o in overrides {
        let (k, v) = o
            .split_once('=')
            .ok_or_else(|| BadInput(format!("--param {o}: expected NAME=VALUE")))?;
        let parsed = match v.trim() {
            "none" | "null" => serde_json::Value::Null,
            t => serde_json::from_str(t).unwrap_or_else(|_| serde_json::Value::String(t.to_string())),
        };
        table.push((k.trim().replace('-', "_"), parsed));
    }
    crate::control::apply_params(base, &table).map_err(|e| match e.name {
        Some(name) => {
            let given = overrides.iter().find(|o| {
                o.split_once('=')
                    .is_some_and(|(k, _)| k.trim().replace('-', "_") == name)
            });
            BadInput(format!(
                "--param {}: `{name}`: {}",
                given.map_or(name.as_str(), |g| g.as_str()),
                e.message
            ))
        }
        None => BadInput(format!("--param: {}", e.message)),
    })
}

/// Build the controller for a navigation scenario; Circle uses RVO2's example values.
fn run_nav(
    setup: &NavSetup,
    c: ControllerArg,
    samples: usize,
    overrides: &[String],
    seed: u64,
    progress: &dyn Fn(u64),
) -> Result<(RunResult, Series)> {
    let circle = !setup.team_metrics;
    let vo = |base: VoParams| -> Result<VoParams, BadInput> {
        let mut p = base;
        p.samples = samples;
        if circle {
            p.max_speed = 2.0;
            p.pref_speed = 1.0;
            p.max_accel = 1.0;
            p.sensing_radius = 15.0;
            p.max_neighbours = Some(10);
            p.omega = 7.5;
            p.sampling = Sampling::SpeedDisc;
        }
        let p = apply_params(p, overrides)?;
        p.check().map_err(BadInput)?;
        Ok(p)
    };
    let mut controller: Box<dyn SwarmController> = match c {
        ControllerArg::Vgvo
        | ControllerArg::VgvoSocial
        | ControllerArg::VgvoFast
        | ControllerArg::VgvoSteer
        | ControllerArg::Rvo => {
            let kind = c.kind();
            Box::new(Sampled {
                name: kind.as_str(),
                params: vo(kind.vo_defaults().expect("a sampled-VO controller"))?,
                seed,
            })
        }
        ControllerArg::Apf => {
            let base = if circle {
                ApfParams {
                    attract_distance: 1.0,
                    repel_gain: 0.5,
                    max_speed: 2.0,
                    sensing_radius: 15.0,
                    influence: 3.0,
                    ..Default::default()
                }
            } else {
                ApfParams::default()
            };
            Box::new(Apf {
                params: apply_params(base, overrides)?,
            })
        }
        ControllerArg::Hierarchical => {
            Box::new(Hierarchical::new(apply_params(HierParams::default(), overrides)?, seed))
        }
    };
    Ok(navigation::run(setup, controller.as_mut(), seed, progress))
}
