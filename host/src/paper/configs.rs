//! The paper's device configurations mapped onto this machine's logical
//! CPUs ([`configurations`]; the table is in the module documentation of
//! `paper`), with the reference rows the hybrid efficiency needs.
//!
//! Planning only: it asks `render::plan_controllers` where each controller
//! would run, and must neither start a render or a coprocessor nor ask the
//! OS for cores (the caller passes the core list), so the same list gives
//! the same configurations. The specs for 2 and 16 cores are tested below;
//! `tests/paper.rs` checks that every configuration has its rows.

use crate::render::{plan_controllers, CoprocessorOptions, Device, DeviceSpec, Pin};

/// What a configuration is for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Role {
    /// One of the paper's rows.
    Paper,
    /// A single-device reference row for the hybrid efficiency.
    Reference,
}

/// One device configuration of the sweeps.
#[derive(Clone, Debug)]
pub struct Config {
    /// The paper's name (`OMP15MIC`), or a reference row's (`MIC@1 (mic part)`).
    pub label: String,
    /// The device spec as `--device` takes it.
    pub spec: String,
    /// Cores given to each coprocessor (`None`: the cores the host threads leave).
    pub cop_cores: Option<usize>,
    /// The controllers, their threads and cores on this machine.
    pub mapping: String,
    /// Whether the row is the paper's or only there for the efficiency.
    pub role: Role,
    /// For a hybrid: the labels of its host part alone and its coprocessor alone.
    pub parts: Option<(String, String)>,
}

/// Core ids as ranges, `0-3 8 10-11`, so that a 64-core mapping stays one
/// readable line.
fn ranges(cores: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cores.len() {
        let mut j = i;
        while j + 1 < cores.len() && cores[j + 1] == cores[j] + 1 {
            j += 1;
        }
        out.push(if j == i { cores[i].to_string() } else { format!("{}-{}", cores[i], cores[j]) });
        i = j + 1;
    }
    out.join(" ")
}

/// Controllers of `spec` on `machine` as one line without commas (it is a
/// CSV field), e.g. `omp0 1 thr on cpu 0; mic0 4 thr on cpu 1`, and the
/// number of cores each coprocessor gets.
fn mapping(spec: &DeviceSpec, cop_cores: Option<usize>, machine: &[usize]) -> (String, Vec<usize>) {
    let cop = CoprocessorOptions { program: None, cores: cop_cores, threads: None, ..Default::default() };
    match plan_controllers(spec, Pin::Auto, &cop, machine) {
        Ok(plans) => {
            let mic_cores = plans.iter().filter(|p| p.name.starts_with("mic")).map(|p| p.cores.len()).collect();
            let text = plans
                .iter()
                .map(|p| {
                    let on = if p.cores.is_empty() {
                        "unpinned".to_string()
                    } else {
                        format!("on cpu {}", ranges(&p.cores))
                    };
                    format!("{} {} thr {on}", p.name, p.threads)
                })
                .collect::<Vec<_>>()
                .join("; ");
            (text, mic_cores)
        }
        Err(e) => (format!("not plannable: {e}").replace(',', ";"), Vec::new()),
    }
}

/// The paper's configurations on a machine with these logical CPUs, then the
/// reference rows their hybrids need (see the module documentation).
pub fn configurations(machine: &[usize]) -> Vec<Config> {
    let n = machine.len().max(1);
    let half = (n / 2).max(1);
    let host15 = n.saturating_sub(1).max(1);
    let hybrid2 = if n >= 16 {
        format!("omp:{}x2+mic", n / 2)
    } else if n >= 3 {
        format!("omp:{}x2+mic", (n - 1) / 2)
    } else {
        "cpu:1+mic".to_string()
    };
    let paper = [
        ("CPU16", format!("cpu:{n}")),
        ("OMP16", format!("omp:{n}")),
        ("OMP8CPU2", format!("omp:{half}x2")),
        ("MIC", "mic".to_string()),
        ("OMP15MIC", format!("omp:{host15}+mic")),
        ("OMP8CPU2MIC", hybrid2),
    ];
    let mut configs: Vec<Config> = paper
        .iter()
        .map(|(label, spec)| {
            let parsed: DeviceSpec = spec.parse().expect("built-in spec");
            Config {
                label: label.to_string(),
                spec: spec.clone(),
                cop_cores: None,
                mapping: mapping(&parsed, None, machine).0,
                role: Role::Paper,
                parts: None,
            }
        })
        .collect();
    let mut refs: Vec<Config> = Vec::new();
    for i in 0..configs.len() {
        let parsed: DeviceSpec = configs[i].spec.parse().expect("built-in spec");
        if parsed.coprocessors() == 0 || parsed.threads() == 0 {
            continue;
        }
        let host =
            DeviceSpec { parts: parsed.parts.iter().filter(|d| !matches!(d, Device::Mic { .. })).cloned().collect() };
        let host_spec = host.to_string();
        let (_, mic_cores) = mapping(&parsed, None, machine);
        let k =
            mic_cores.first().copied().filter(|&k| k > 0).unwrap_or(n.saturating_sub(host.threads() as usize).max(1));
        let find = |all: &[Config], refs: &[Config], spec: &str, cores: Option<usize>| {
            all.iter().chain(refs).find(|c| c.spec == spec && c.cop_cores == cores).map(|c| c.label.clone())
        };
        let host_label = match find(&configs, &refs, &host_spec, None) {
            Some(l) => l,
            None => {
                let label = format!("{} (host part)", host.paper_name());
                refs.push(Config {
                    label: label.clone(),
                    mapping: mapping(&host, None, machine).0,
                    spec: host_spec,
                    cop_cores: None,
                    role: Role::Reference,
                    parts: None,
                });
                label
            }
        };
        let mic_label = match find(&configs, &refs, "mic", Some(k)) {
            Some(l) => l,
            None => {
                let label = format!("MIC@{k} (mic part)");
                let mic: DeviceSpec = "mic".parse().expect("built-in spec");
                refs.push(Config {
                    label: label.clone(),
                    spec: "mic".into(),
                    cop_cores: Some(k),
                    mapping: mapping(&mic, Some(k), machine).0,
                    role: Role::Reference,
                    parts: None,
                });
                label
            }
        };
        configs[i].parts = Some((host_label, mic_label));
    }
    configs.extend(refs);
    configs
}

#[cfg(test)]
mod tests {
    use super::{configurations, ranges, Role};

    /// The specs of the paper's rows, in the paper's order.
    fn paper_specs(cores: usize) -> Vec<String> {
        let machine: Vec<usize> = (0..cores).collect();
        configurations(&machine).into_iter().filter(|c| c.role == Role::Paper).map(|c| c.spec).collect()
    }

    #[test]
    fn the_module_table_for_2_and_16_cores() {
        assert_eq!(paper_specs(2), ["cpu:2", "omp:2", "omp:1x2", "mic", "omp:1+mic", "cpu:1+mic"]);
        assert_eq!(paper_specs(16), ["cpu:16", "omp:16", "omp:8x2", "mic", "omp:15+mic", "omp:8x2+mic"]);
    }

    #[test]
    fn every_hybrid_names_rows_that_exist() {
        for cores in [1, 2, 3, 4, 16] {
            let configs = configurations(&(0..cores).collect::<Vec<_>>());
            for c in &configs {
                let Some((host, mic)) = &c.parts else { continue };
                for part in [host, mic] {
                    assert!(configs.iter().any(|r| &r.label == part), "{cores} cores: {} needs {part}", c.label);
                }
            }
        }
    }

    #[test]
    fn core_ranges() {
        assert_eq!(ranges(&[0, 1, 2, 3, 8, 10, 11]), "0-3 8 10-11");
        assert_eq!(ranges(&[]), "");
    }
}
