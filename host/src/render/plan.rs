//! Planning a spec's controllers on this machine: how many, of which kind,
//! with how many threads, pinned to which cores. Host threads take the
//! first cores; coprocessors share the rest. Tested below.

use super::device::spec::{Device, DeviceSpec};
use crate::offload::Watchdog;
use phitrace_protocol::MAX_THREADS;
use std::path::PathBuf;
use thiserror::Error;

/// How coprocessors are started for `mic` devices.
#[derive(Clone, Debug)]
pub struct CoprocessorOptions {
    /// The `phitrace` executable to start; default: this executable.
    pub program: Option<PathBuf>,
    /// Cores given to each coprocessor; default: the cores the host threads leave, shared out.
    pub cores: Option<usize>,
    /// Threads of each coprocessor; default: 4 per core, as on the Xeon Phi.
    pub threads: Option<usize>,
    /// When a coprocessor that stops answering is declared hung (`None`:
    /// never); default: [`Watchdog::default`].
    pub watchdog: Option<Watchdog>,
}

impl Default for CoprocessorOptions {
    fn default() -> CoprocessorOptions {
        CoprocessorOptions { program: None, cores: None, threads: None, watchdog: Some(Watchdog::default()) }
    }
}

/// Whether threads are pinned to cores.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Pin {
    /// Pin when the machine has a core for every host thread and coprocessor.
    #[default]
    Auto,
    /// Pin, and refuse a spec that needs more cores than the machine has.
    #[value(alias = "yes")]
    On,
    /// Never pin.
    #[value(alias = "no")]
    Off,
}

/// Why a spec cannot be planned on this machine.
#[derive(Debug, Error)]
pub enum PlanError {
    #[error("device spec '{spec}' needs {needed} cores to pin every host thread and coprocessor, but this machine has {available} (use --pin auto or off to share cores)")]
    NotEnoughCores { spec: String, needed: usize, available: usize },
    #[error("{cores} cores asked for each coprocessor; it takes 1 to the {available} logical CPUs of this machine")]
    CoprocessorCores { cores: usize, available: usize },
    #[error("{threads} threads asked for each coprocessor; it runs 1 to {MAX_THREADS}")]
    CoprocessorThreads { threads: usize },
}

/// What kind of controller a device is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    Cpu,
    Omp,
    Mic,
}

/// One controller of the schedule, with its threads and cores.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ControllerPlan {
    pub name: String,
    pub kind: ControllerKind,
    pub threads: u32,
    /// Logical CPUs its threads are pinned to (empty: not pinned).
    pub cores: Vec<usize>,
}

/// The controllers of `spec` on a machine with `machine_cores`: host
/// threads get the first cores, coprocessors share the rest.
pub fn plan_controllers(
    spec: &DeviceSpec,
    pin: Pin,
    cop: &CoprocessorOptions,
    machine_cores: &[usize],
) -> Result<Vec<ControllerPlan>, PlanError> {
    let available = machine_cores.len().max(1);
    if let Some(cores) = cop.cores.filter(|&c| c == 0 || c > available) {
        return Err(PlanError::CoprocessorCores { cores, available });
    }
    if let Some(threads) = cop.threads.filter(|&t| t == 0 || t > MAX_THREADS) {
        return Err(PlanError::CoprocessorThreads { threads });
    }
    let host = spec.threads() as usize;
    let mics = spec.coprocessors() as usize;
    let needed = host + mics * cop.cores.unwrap_or(1).max(1);
    let left = machine_cores.len().saturating_sub(host);
    let per = cop.cores.unwrap_or((left / mics.max(1)).max(1)).max(1);
    // Auto pins the host threads when they fit, and the coprocessors too
    // when cores are left for all of them.
    let pin_cops = match pin {
        Pin::Off => false,
        Pin::Auto | Pin::On => needed <= machine_cores.len(),
    };
    let pinned = match pin {
        Pin::Off => false,
        Pin::Auto => host <= machine_cores.len(),
        Pin::On if needed <= machine_cores.len() => true,
        Pin::On => {
            return Err(PlanError::NotEnoughCores { spec: spec.to_string(), needed, available: machine_cores.len() });
        }
    };
    let mut next_core = 0usize;
    let mut take = |n: usize, pinned: bool| -> Vec<usize> {
        if !pinned {
            return Vec::new();
        }
        let c = machine_cores[next_core..next_core + n].to_vec();
        next_core += n;
        c
    };
    let mut plans = Vec::new();
    let (mut cpu, mut omp) = (0, 0);
    for part in &spec.parts {
        match *part {
            Device::Cpu { threads } => {
                for _ in 0..threads {
                    plans.push(ControllerPlan {
                        name: format!("cpu{cpu}"),
                        kind: ControllerKind::Cpu,
                        threads: 1,
                        cores: take(1, pinned),
                    });
                    cpu += 1;
                }
            }
            Device::Omp { threads, controllers } => {
                for _ in 0..controllers {
                    let cores = take(threads as usize, pinned);
                    plans.push(ControllerPlan { name: format!("omp{omp}"), kind: ControllerKind::Omp, threads, cores });
                    omp += 1;
                }
            }
            Device::Mic { .. } => {}
        }
    }
    // Coprocessors share what the host threads left (at least one core each).
    let nominal = if pin_cops { per } else { cop.cores.unwrap_or((left / mics.max(1)).max(1)) };
    let mut mic = 0;
    for part in &spec.parts {
        if let Device::Mic { count } = *part {
            for _ in 0..count {
                // Fits when pinned: `needed` counted `per` cores for each coprocessor.
                let cores = take(per, pin_cops);
                let threads = cop.threads.unwrap_or((4 * nominal.max(1)).min(MAX_THREADS)) as u32;
                plans.push(ControllerPlan { name: format!("mic{mic}"), kind: ControllerKind::Mic, threads, cores });
                mic += 1;
            }
        }
    }
    Ok(plans)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cores_are_assigned_explicitly() {
        let cop = CoprocessorOptions::default();
        let machine: Vec<usize> = (0..16).collect();
        let plans = plan_controllers(&"omp:15+mic".parse().unwrap(), Pin::Auto, &cop, &machine).unwrap();
        assert_eq!(plans.len(), 2);
        assert_eq!(plans[0].cores, (0..15).collect::<Vec<_>>());
        assert_eq!((plans[1].kind, plans[1].cores.clone(), plans[1].threads), (ControllerKind::Mic, vec![15], 4));
        let plans = plan_controllers(&"omp:8x2+mic".parse().unwrap(), Pin::Auto, &cop, &machine).unwrap();
        assert_eq!(plans.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(), ["omp0", "omp1", "mic0"]);
        assert_eq!(plans[1].cores, (8..16).collect::<Vec<_>>());
        assert!(plans[2].cores.is_empty(), "no core is left for the coprocessor: it is not pinned");
        let plans = plan_controllers(&"omp:8x2+mic".parse().unwrap(), Pin::Off, &cop, &machine).unwrap();
        assert!(plans.iter().all(|p| p.cores.is_empty()));
        let e = plan_controllers(&"cpu:17".parse().unwrap(), Pin::On, &cop, &machine).unwrap_err();
        assert!(
            e.to_string().contains("needs 17 cores to pin every host thread and coprocessor, but this machine has 16"),
            "{e}"
        );
        let e = plan_controllers(&"omp:8x2+mic".parse().unwrap(), Pin::On, &cop, &machine).unwrap_err();
        assert!(e.to_string().contains("needs 17 cores"), "{e}");
        let plans = plan_controllers(&"mic:2".parse().unwrap(), Pin::Auto, &cop, &machine).unwrap();
        assert_eq!((plans[0].cores.len(), plans[1].cores[0], plans[1].threads), (8, 8, 32));
    }
}
