//! Controller throughput (`cargo bench --bench controllers`).
//!
//! - VGVO and RVO agent-steps per second at 250, 1,000 and 10,000 agents, on a
//!   crossroad-like scene whose density matches the 200-robot crossroad;
//!   reported with the VGVO/RVO ratio measured in the same run.
//! - The clustering experiment: 100 runs × 150 robots × 10,000 steps (target < 60 s on 2 cores).
//!
//! Without `--bench` (as `cargo test --all-targets` runs it), or with
//! `SWARMRIG_BENCH_QUICK=1`, everything is shortened to a smoke run.

use std::time::Instant;

use rayon::prelude::*;
use swarmrig::control::swarm::{Sampled, SwarmController};
use swarmrig::control::vo::VoParams;
use swarmrig::sim::clustering::{self, ClusteringSetup};
use swarmrig::sim::navigation;

fn agent_steps_per_s(n: usize, params: VoParams, steps: u64) -> f64 {
    // Keep the crossroad's density: σ = 3 for 100 per team, growing with √n.
    let sigma = 3.0 * ((n as f64 / 200.0).sqrt()).max(1.0);
    let setup = navigation::crossroad(n, 2, 6.0 * sigma, sigma, 1).expect("scene");
    let mut c = Sampled {
        name: "bench",
        params,
        seed: 1,
    };
    let mut s = setup.state.clone();
    // Warm up: get the teams moving.
    for k in 0..5 {
        let v = c.velocities(&s, setup.dt, k);
        for (q, vi) in s.q.iter_mut().zip(&v) {
            *q += vi * setup.dt;
        }
        s.v = v;
    }
    let t0 = Instant::now();
    for k in 0..steps {
        let v = c.velocities(&s, setup.dt, 5 + k);
        for (q, vi) in s.q.iter_mut().zip(&v) {
            *q += vi * setup.dt;
        }
        s.v = v;
    }
    (n as u64 * steps) as f64 / t0.elapsed().as_secs_f64()
}

fn main() {
    let quick = std::env::var_os("SWARMRIG_BENCH_QUICK").is_some() || !std::env::args().any(|a| a == "--bench");
    if quick {
        println!("smoke run (figures are not meaningful; use `cargo bench --bench controllers`)");
    }
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "{:>8} {:>16} {:>16} {:>10}",
        "agents", "VGVO steps/s", "RVO steps/s", "VGVO/RVO"
    );
    for &n in &[250usize, 1000, 10_000] {
        let steps = if quick {
            3
        } else if n >= 10_000 {
            20
        } else {
            100
        };
        let vgvo = agent_steps_per_s(n, VoParams::vgvo(), steps);
        let rvo = agent_steps_per_s(n, VoParams::rvo(), steps);
        println!("{n:>8} {vgvo:>16.0} {rvo:>16.0} {:>10.2}", vgvo / rvo);
    }
    let (runs, steps) = if quick { (4, 500) } else { (100, 10_000) };
    for types in [5usize, 10, 15] {
        let setup = ClusteringSetup {
            types,
            steps,
            ..Default::default()
        };
        let t0 = Instant::now();
        let seg = (0..runs)
            .into_par_iter()
            .filter(|&r| clustering::run(&setup, 1 + r as u64).0.segregated == Some(true))
            .count();
        println!(
            "clustering {runs} runs x 150 robots x {steps} steps, {types:>2} types: {:.1} s, {seg}/{runs} segregated",
            t0.elapsed().as_secs_f64()
        );
    }
}
