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
use crate::record::report::ReportBuilder;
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
    let mcap = |e: crate::record::RecordError| bad(format!("{:#}", anyhow::Error::new(e)));
    let size = std::fs::metadata(&args.recording).map(|m| m.len()).unwrap_or(0);
    let bar = super::progress_bar(size, format!("reading {}", args.recording.display()));
    let mut reader = read::open(&args.recording).map_err(mcap)?;
    // The recording streams past: the report keeps its per-frame figures,
    // and the first and last frames for the snapshots.
    let (mut roster, mut builder) = (None, None);
    let (mut first, mut last) = (None, None);
    while let Some(item) = reader.next() {
        bar.set_position(reader.bytes_read());
        match item.map_err(mcap)? {
            read::Item::Config(_, toml) => {
                let r = crate::config::roster(&toml).map_err(|e| bad(format!("recorded config: {e}")))?;
                builder = Some(ReportBuilder::new(&r));
                roster = Some(r);
            }
            read::Item::Tracks(t, tracks) => {
                let b = builder
                    .as_mut()
                    .ok_or_else(|| bad("tracks before the recording's /config".into()))?;
                b.frame(t, &tracks);
                if first.is_none() {
                    first = Some(tracks);
                } else {
                    last = Some(tracks);
                }
            }
            read::Item::Commands(_, commands) => {
                if let Some(b) = builder.as_mut() {
                    b.commands(&commands);
                }
            }
        }
    }
    bar.finish_and_clear();
    let (Some(roster), Some(builder)) = (roster, builder) else {
        return Err(bad("the recording holds no /config".into()).into());
    };
    let Some(first) = first else {
        return Err(bad("the recording holds no tracks".into()).into());
    };
    let last = last.unwrap_or_else(|| first.clone());
    let r = builder.finish(reader.complete());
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
    for (name, tracks) in [("start", &first), ("end", &last)] {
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
    args.format.print(&r)?;
    eprintln!("plots and summary.json in {}", args.out.display());
    Ok(())
}
