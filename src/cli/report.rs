//! `swarmrig report FILE.mcap --out DIR [--format text|json]`: the
//! dissertation-style plots and a summary of a recorded session.
//!
//! Writes `d_avg.svg/png` (average distance within and between teams over
//! time, as Fig. 4.5), `M.svg/png` (the teams' hull overlap, eq. 3.15),
//! `start.svg/png` and `end.svg/png` (the first and last tracked positions
//! by team) and `summary.json`, and prints the summary.

use std::path::PathBuf;

use anyhow::{Context, Result};

use super::{BadInput, Format};
use crate::geometry::Vec2;
use crate::record::read;
use crate::record::report::report;
use crate::sim::plot;

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A recording (`run` / `replay --record`).
    pub recording: PathBuf,
    /// Folder for the plots and `summary.json` (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Summary format on stdout.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let bad = |m: String| BadInput(format!("{}: {m}", args.recording.display()));
    let rec = read::read(&args.recording).map_err(|e| bad(format!("{:#}", anyhow::Error::new(e))))?;
    let (_, toml) = rec
        .config
        .clone()
        .ok_or_else(|| bad("the recording holds no /config".into()))?;
    let roster = crate::config::roster(&toml).map_err(|e| bad(format!("recorded config: {e}")))?;
    if rec.frames.is_empty() {
        return Err(bad("the recording holds no tracks".into()).into());
    }
    let r = report(&rec, &roster);
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    // d_avg^{kl} over time for every pair of teams (k ≤ l), and M.
    let k = roster.teams.len();
    let mut curves = Vec::new();
    for a in 0..k {
        for b in a..k {
            curves.push(plot::Curve {
                label: format!("d_avg {}{}", roster.teams[a], roster.teams[b]),
                points: r.series.iter().map(|s| (s.t, s.d_avg[a][b], 0.0)).collect(),
            });
        }
    }
    plot::curves(
        &args.out.join("d_avg"),
        "d_avg within and between teams",
        "time (s)",
        "metres",
        &curves,
    )?;
    let m = [plot::Curve {
        label: "M".into(),
        points: r.series.iter().map(|s| (s.t, s.m, 0.0)).collect(),
    }];
    plot::curves(
        &args.out.join("M"),
        "M: overlap of the teams' hulls",
        "time (s)",
        "square metres",
        &m,
    )?;
    for (name, (_, tracks)) in [("start", &rec.frames[0]), ("end", rec.frames.last().expect("frames"))] {
        let (mut q, mut teams) = (Vec::new(), Vec::new());
        for tr in tracks {
            if let (Some(x), Some(y), Some(&team)) = (tr.x, tr.y, roster.robots.get(&tr.robot)) {
                q.push(Vec2::new(x, y));
                teams.push(team);
            }
        }
        plot::snapshot(&args.out.join(name), name, &q, &teams)?;
    }
    let json = serde_json::to_string_pretty(&r)?;
    std::fs::write(args.out.join("summary.json"), &json)
        .with_context(|| format!("cannot write {}", args.out.join("summary.json").display()))?;
    match args.format {
        Format::Text => print!("{r}"),
        Format::Json => println!("{}", serde_json::to_string(&r)?),
    }
    eprintln!("plots and summary.json in {}", args.out.display());
    Ok(())
}
