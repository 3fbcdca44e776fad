//! Simulated experiments of the dissertation: clustering (Fig. 3.2), the
//! crossroad (Figs. 4.4–4.6) and RVO2's Circle benchmark. Pure code: the
//! same seed gives the same result.

pub mod clustering;
pub mod hull3;
pub mod metrics;
pub mod navigation;
pub mod plot;

use serde::Serialize;

/// The outcome of one run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RunResult {
    /// Seed.
    pub seed: u64,
    /// Steps simulated.
    pub steps: u64,
    /// Clustering: M reached 0 and stayed; navigation: eq. 4.16 held at every step.
    pub segregated: Option<bool>,
    /// M at the end (2D clustering and navigation); 3D clustering: the
    /// number of ordered type pairs whose convex hulls intersect.
    pub final_m: Option<f64>,
    /// Navigation: the largest M (eq. 3.15) over all steps; 0 means no two
    /// teams' convex hulls ever overlapped.
    pub max_m: Option<f64>,
    /// Distinct contact events (pairs closer than the sum of their radii).
    pub collisions: u64,
    /// Smallest centre distance seen.
    pub min_separation: f64,
    /// Clustering: first step of the final M = 0 stretch; navigation: the
    /// step at which d_avg between teams, having dipped, came back to 0.98 ×
    /// its value in the goal configuration.
    pub completion_step: Option<u64>,
    /// First step at which every robot was within its goal radius.
    pub all_at_goal_step: Option<u64>,
    /// Smallest eq. 4.16 margin over all steps (navigation).
    pub min_kumar_margin: Option<f64>,
    /// Fraction of robots within their goal radius at the end (navigation).
    pub final_at_goal: Option<f64>,
    /// Why the run makes no verdict (its state diverged or the swarm flew
    /// apart), if it does not; such a run never counts as segregated.
    pub invalid: Option<String>,
}

/// Per-step series of a run, for CSV and plots, with the initial and final
/// configurations (planar positions, by team) for snapshots.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Column names.
    pub columns: Vec<String>,
    /// Rows: step, then one value per column.
    pub rows: Vec<(u64, Vec<f64>)>,
    /// Initial positions (x, y).
    pub initial: Vec<crate::geometry::Vec2>,
    /// Final positions (x, y).
    pub last: Vec<crate::geometry::Vec2>,
    /// Team of each robot.
    pub teams: Vec<usize>,
}

/// `(step, mean, std)` of one column over runs.
pub type ColumnStats = Vec<(u64, f64, f64)>;

/// Mean and standard deviation of each column over runs, step by step
/// (steps that only some runs reached use those runs).
pub fn series_mean_std(series: &[&Series]) -> Vec<(String, ColumnStats)> {
    let Some(first) = series.first() else {
        return Vec::new();
    };
    let mut by_step: std::collections::BTreeMap<u64, Vec<&Vec<f64>>> = Default::default();
    for s in series {
        for (step, row) in &s.rows {
            by_step.entry(*step).or_default().push(row);
        }
    }
    first
        .columns
        .iter()
        .enumerate()
        .map(|(c, name)| {
            let pts = by_step
                .iter()
                .filter_map(|(step, rows)| {
                    MeanStd::of(rows.iter().filter_map(|r| r.get(c).copied())).map(|m| (*step, m.mean, m.std))
                })
                .collect();
            (name.clone(), pts)
        })
        .collect()
}

/// Mean and standard deviation.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Half-width of the 95 % confidence interval of the mean (Student's t
    /// with the sample standard deviation; 0 for a single value).
    pub ci95: f64,
    /// Number of values.
    pub n: usize,
}

impl MeanStd {
    /// Of the finite values (None if there are none).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let ss = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
        let ci95 = if v.len() > 1 {
            t95(v.len() - 1) * (ss / (n - 1.0)).sqrt() / n.sqrt()
        } else {
            0.0
        };
        Some(Self {
            mean,
            std: (ss / n).sqrt(),
            ci95,
            n: v.len(),
        })
    }
}

/// The 97.5 % quantile of Student's t with `df` degrees of freedom: the
/// table's values up to 30 (3 decimals), above that its Cornish–Fisher
/// expansion around the normal quantile (within 0.01 % from 30 on).
pub fn t95(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    if (1..=30).contains(&df) {
        return TABLE[df - 1];
    }
    let z: f64 = 1.959_964;
    let d = df.max(1) as f64;
    z + (z.powi(3) + z) / (4.0 * d) + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * d * d)
}

/// How many of the runs have a property, with the 95 % Wilson score interval
/// of the fraction (which stays inside [0, 1] and is honest at 0 or n of n).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Proportion {
    /// Runs with the property.
    pub count: usize,
    /// Runs.
    pub runs: usize,
    /// 95 % interval of the fraction.
    pub ci95: [f64; 2],
}

impl Proportion {
    /// `count` of `runs`.
    pub fn of(count: usize, runs: usize) -> Self {
        if runs == 0 {
            return Self {
                count,
                runs,
                ci95: [0.0, 1.0],
            };
        }
        let (k, n, z) = (count as f64, runs as f64, 1.959_964f64);
        let p = k / n;
        let denom = 1.0 + z * z / n;
        let centre = (p + z * z / (2.0 * n)) / denom;
        let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
        Self {
            count,
            runs,
            ci95: [(centre - half).max(0.0), (centre + half).min(1.0)],
        }
    }
}

impl std::fmt::Display for Proportion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}/{} [{:.0}–{:.0} %]",
            self.count,
            self.runs,
            self.ci95[0] * 100.0,
            self.ci95[1] * 100.0
        )
    }
}

/// Aggregate over runs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Aggregate {
    /// Runs.
    pub runs: usize,
    /// Fraction of the runs with a verdict that have `segregated == Some(true)`.
    pub fraction_segregated: f64,
    /// Runs that make no verdict (`RunResult::invalid`).
    pub invalid: usize,
    /// Runs with a verdict that segregated (clustering: M reached 0 and
    /// stayed; navigation: eq. 4.16 at every step); none for scenarios
    /// without teams (Circle).
    pub segregated: Option<Proportion>,
    /// Navigation: runs in which M (eq. 3.15) was 0 at every step.
    pub m_zero_throughout: Option<Proportion>,
    /// Runs without a single contact event.
    pub no_contact: Proportion,
    /// Navigation: runs that keep eq. 4.16 at every step with no contact
    /// event (the dissertation's claim for VGVO).
    pub held_without_contact: Option<Proportion>,
    /// Final M.
    pub final_m: Option<MeanStd>,
    /// Collisions.
    pub collisions: Option<MeanStd>,
    /// Min separation.
    pub min_separation: Option<MeanStd>,
    /// Completion step.
    pub completion_step: Option<MeanStd>,
    /// All-at-goal step.
    pub all_at_goal_step: Option<MeanStd>,
    /// Per column of the per-step series: `[step, mean, std]` over runs
    /// (at most ~500 points per column).
    pub series: std::collections::BTreeMap<String, Vec<[f64; 3]>>,
}

impl Aggregate {
    /// Aggregate a set of runs and their series. Void runs (`invalid`) are
    /// counted, and left out of every other figure.
    pub fn of(runs: &[RunResult], series: &[&Series]) -> Self {
        let (valid, series): (Vec<&RunResult>, Vec<&Series>) = runs
            .iter()
            .zip(series)
            .filter(|(r, _)| r.invalid.is_none())
            .map(|(r, s)| (r, *s))
            .unzip();
        let n = valid.len().max(1) as f64;
        let count = |f: &dyn Fn(&RunResult) -> bool| Proportion::of(valid.iter().filter(|r| f(r)).count(), valid.len());
        let navigation = valid.iter().any(|r| r.max_m.is_some());
        let series = series_mean_std(&series)
            .into_iter()
            .map(|(name, pts)| {
                let stride = pts.len().div_ceil(500).max(1);
                let thin = pts
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| k % stride == 0 || *k + 1 == pts.len())
                    .map(|(_, &(step, m, sd))| [step as f64, m, sd])
                    .collect();
                (name, thin)
            })
            .collect();
        let segregated = valid
            .iter()
            .any(|r| r.segregated.is_some())
            .then(|| count(&|r| r.segregated == Some(true)));
        Self {
            series,
            runs: runs.len(),
            fraction_segregated: segregated.map_or(0.0, |p| p.count as f64 / n),
            invalid: runs.len() - valid.len(),
            segregated,
            m_zero_throughout: navigation.then(|| count(&|r| r.max_m == Some(0.0))),
            no_contact: count(&|r| r.collisions == 0),
            held_without_contact: navigation.then(|| count(&|r| r.segregated == Some(true) && r.collisions == 0)),
            final_m: MeanStd::of(valid.iter().filter_map(|r| r.final_m)),
            collisions: MeanStd::of(valid.iter().map(|r| r.collisions as f64)),
            min_separation: MeanStd::of(valid.iter().map(|r| r.min_separation)),
            completion_step: MeanStd::of(valid.iter().filter_map(|r| r.completion_step.map(|s| s as f64))),
            all_at_goal_step: MeanStd::of(valid.iter().filter_map(|r| r.all_at_goal_step.map(|s| s as f64))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_match_the_tables() {
        // Wilson 95 % intervals (e.g. Newcombe 1998, table I: 0/10 and 18/20).
        let p = Proportion::of(0, 10);
        assert!(
            (p.ci95[0] - 0.0).abs() < 1e-4 && (p.ci95[1] - 0.2775).abs() < 1e-4,
            "{p:?}"
        );
        let p = Proportion::of(18, 20);
        assert!(
            (p.ci95[0] - 0.6990).abs() < 1e-3 && (p.ci95[1] - 0.9721).abs() < 1e-3,
            "{p:?}"
        );
        // Student's t, 97.5 %: the table and its expansion beyond.
        for (df, t) in [
            (1, 12.706),
            (2, 4.303),
            (5, 2.571),
            (10, 2.228),
            (30, 2.042),
            (60, 2.000),
            (99, 1.984),
            (120, 1.980),
        ] {
            assert!((t95(df) - t).abs() < 5e-4 * t, "df {df}: {} vs {t}", t95(df));
        }
        // The mean's interval uses the sample standard deviation.
        let m = MeanStd::of([1.0, 2.0, 3.0]).unwrap();
        assert!((m.ci95 - 4.303 * 1.0 / 3f64.sqrt()).abs() < 1e-9, "{m:?}");
        assert!((m.std - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
    }
}
