//! Memory guard: refuse a run that cannot fit before it starts, not after hours of swapping.

use std::path::Path;

use crate::config::Config;
use crate::error::Result;
use crate::probe::TrialRecord;

/// A conservative estimate of the peak resident memory of one run of `cfg`, in bytes. Measured
/// peaks (one epoch, LSTM, 8 steps, 2 agents; hidden x layers x batch from 8x1x32 to
/// 1024x2x512) were 0.75 to 1.0 times this: a base of 32 MiB, about 240 bytes per weight-matrix
/// element h^2 per layer (weights, gradients, optimizer state, target network, packed copies),
/// about 80 bytes per hidden unit, layer, step, agent and trial kept for the backward pass, and
/// the probe records of every checkpoint.
pub fn memory_estimate(cfg: &Config) -> u64 {
    let h = cfg.model.hidden as u64;
    let l = cfg.model.layers as u64;
    let b = cfg.batch as u64;
    let steps = cfg.nsteps() as u64;
    let agents = cfg.make_game().info().n_agents as u64;
    let base = 32 << 20;
    let weights = 240 * l * h * h;
    let activations = 80 * b * steps * agents * l * h;
    let probes = cfg.probe.checkpoints.len() as u64
        * cfg.probe.probe_trials as u64
        * steps
        * agents
        * cfg.model.comm_bits as u64
        * std::mem::size_of::<TrialRecord>() as u64;
    base + weights + activations + probes
}

/// The memory this process may still use: MemAvailable of /proc/meminfo, or less under a
/// cgroup (v2) limit. None where neither can be read.
pub fn memory_available() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        let line = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
        let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb * 1024)
    });
    let read = |f: &str| -> Option<u64> {
        std::fs::read_to_string(format!("/sys/fs/cgroup/{f}"))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    let cgroup = match (read("memory.max"), read("memory.current")) {
        (Some(max), Some(cur)) => Some(max.saturating_sub(cur)),
        _ => None,
    };
    match (meminfo, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn gib(bytes: u64) -> String {
    format!("{:.1} GiB", bytes as f64 / (1u64 << 30) as f64)
}

/// Refuse to start `parallel` runs of `cfg` at once when their estimated memory exceeds what
/// the machine has available ([`Error::Refused`](crate::error::Error::Refused) on `what`, with the estimate).
pub fn check_memory(cfg: &Config, parallel: usize, what: &Path, override_flag: &str) -> Result<()> {
    let need = memory_estimate(cfg).saturating_mul(parallel.max(1) as u64);
    let Some(avail) = memory_available() else {
        return Ok(());
    };
    if need <= avail {
        return Ok(());
    }
    let runs = if parallel > 1 {
        format!("{parallel} parallel runs of ")
    } else {
        "a run of ".to_string()
    };
    Err(crate::Error::refused(
        what,
        format!(
            "{runs}this configuration (model.hidden {}, model.layers {}, batch {}, {} steps) needs about {}, more than the {} available; lower model.hidden, model.layers or batch{}, or pass {override_flag} to try anyway",
            cfg.model.hidden,
            cfg.model.layers,
            cfg.batch,
            cfg.nsteps(),
            gib(need),
            gib(avail),
            if parallel > 1 { ", use fewer --jobs" } else { "" },
        ),
    ))
}
