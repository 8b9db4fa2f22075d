//! `--device-map`: a device spec per host (or per rank) for jobs whose
//! nodes differ, e.g. `node1=omp:15+mic,node2=omp:16`. A key of digits is a
//! rank (`0=omp:2`); any other key is a host name as MPI reports it. A rank
//! takes its rank's entry, else its host's, else `--device`.

use crate::render::DeviceSpec;
use std::collections::BTreeMap;
use std::str::FromStr;

/// Where an entry of the map applies.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Key {
    Rank(usize),
    Host(String),
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Key::Rank(r) => write!(f, "rank {r}"),
            Key::Host(h) => write!(f, "host '{h}'"),
        }
    }
}

/// A parsed `--device-map`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeviceMap {
    entries: BTreeMap<Key, DeviceSpec>,
}

impl FromStr for DeviceMap {
    type Err = String;

    fn from_str(s: &str) -> Result<DeviceMap, String> {
        let mut entries = BTreeMap::new();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let (key, spec) = item
                .split_once('=')
                .ok_or_else(|| format!("--device-map entry '{item}' is not HOST=SPEC (or RANK=SPEC)"))?;
            let key = key.trim();
            if key.is_empty() {
                return Err(format!("--device-map entry '{item}' names no host"));
            }
            let key = match key.parse::<usize>() {
                Ok(r) if key.bytes().all(|b| b.is_ascii_digit()) => Key::Rank(r),
                _ => Key::Host(key.to_string()),
            };
            let spec: DeviceSpec = spec.trim().parse().map_err(|e| format!("--device-map {key}: {e}"))?;
            if entries.insert(key.clone(), spec).is_some() {
                return Err(format!("--device-map names {key} twice"));
            }
        }
        if entries.is_empty() {
            return Err("--device-map is empty".into());
        }
        Ok(DeviceMap { entries })
    }
}

impl DeviceMap {
    /// The spec of rank `rank` on `host`, if the map has one.
    pub fn spec_for(&self, rank: usize, host: &str) -> Option<&DeviceSpec> {
        self.entries.get(&Key::Rank(rank)).or_else(|| self.entries.get(&Key::Host(host.to_string())))
    }

    /// Entries that match no rank of a job of `hosts` (rank i on `hosts[i]`),
    /// as an error naming them and the job's hosts.
    pub fn check_against(&self, hosts: &[String]) -> Result<(), String> {
        let unknown: Vec<String> = self
            .entries
            .keys()
            .filter(|k| match k {
                Key::Rank(r) => *r >= hosts.len(),
                Key::Host(h) => !hosts.contains(h),
            })
            .map(Key::to_string)
            .collect();
        if unknown.is_empty() {
            return Ok(());
        }
        let mut names: Vec<&str> = hosts.iter().map(String::as_str).collect();
        names.dedup();
        Err(format!(
            "--device-map names {} not in this job ({} ranks on {})",
            unknown.join(", "),
            hosts.len(),
            names.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_win_over_hosts() {
        let map: DeviceMap = "node1=omp:15+mic, node2=omp:16,3=cpu:1".parse().unwrap();
        assert_eq!(map.spec_for(0, "node1").unwrap().to_string(), "omp:15+mic");
        assert_eq!(map.spec_for(3, "node1").unwrap().to_string(), "cpu:1");
        assert_eq!(map.spec_for(1, "node2").unwrap().to_string(), "omp:16");
        assert!(map.spec_for(1, "node3").is_none());
        let hosts: Vec<String> = ["node1", "node1", "node2", "node2"].map(String::from).into();
        assert_eq!(map.check_against(&hosts), Ok(()));
    }

    #[test]
    fn bad_maps_are_named() {
        let err = |s: &str| s.parse::<DeviceMap>().unwrap_err();
        assert!(err("node1").contains("is not HOST=SPEC"), "{}", err("node1"));
        assert!(err("=omp:1").contains("names no host"));
        assert!(err("node1=gpu:2").starts_with("--device-map host 'node1': "), "{}", err("node1=gpu:2"));
        assert!(err("a=cpu:1,a=cpu:2").contains("names host 'a' twice"));
        assert!(err(" , ").contains("is empty"));
        let map: DeviceMap = "node9=cpu:1,5=cpu:1,node1=cpu:2".parse().unwrap();
        let hosts: Vec<String> = ["node1", "node1"].map(String::from).into();
        assert_eq!(
            map.check_against(&hosts),
            Err("--device-map names rank 5, host 'node9' not in this job (2 ranks on node1)".into())
        );
    }
}
