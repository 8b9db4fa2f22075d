//! How big the sweeps are: three named scales, and the sizes of every sweep
//! at each ([`Scale::params`]).
//!
//! Numbers only: this file must not measure, read the machine or touch
//! files, so that a scale means the same sizes on every machine (the core
//! count changes the configurations, never the sizes). `tests/paper.rs`
//! counts the rows and columns of a tiny run against `Scale::Tiny.params()`.

use clap::ValueEnum;

/// How big the sweeps are. clap derives the parsing of `--scale`, so an
/// unknown scale is refused with the list of possible values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum Scale {
    /// Seconds in total: for the test suite.
    Tiny,
    /// Minutes on 2 cores (the default).
    #[default]
    Small,
    /// The paper's sizes: 2048x2048, 256 spp, detail 1 (hours).
    Paper,
}

impl std::fmt::Display for Scale {
    /// The name `--scale` takes, as clap spells it, so that a scale is
    /// printed the way it is typed and the names are written once.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let value = self.to_possible_value().expect("no Scale variant is skipped");
        f.write_str(value.get_name())
    }
}

/// The sizes of every sweep at one scale.
#[derive(Clone, Debug)]
pub struct ScaleParams {
    /// Frame side of Tables 1, 3 and 4 (the paper: 2048).
    pub res: u32,
    /// Samples per pixel of Tables 1, 2 and 4 (the paper: 256).
    pub spp: u32,
    /// Detail of the tatra terrain, Tables 1 to 3 (1.0: the paper's triangle count).
    pub tatra_detail: f32,
    /// Detail of the bones mesh, Table 4 (1.0: the paper's triangle count).
    pub bones_detail: f32,
    /// Path length limit of every sweep.
    pub bounces: u32,
    /// Runs per point (median, min and max are recorded).
    pub runs: usize,
    /// Tile sides of Tables 1 and 4.
    pub tiles: Vec<u32>,
    /// Frame sides of Table 2 (the paper: 256 to 2048, `res/8` to `res`).
    pub resolutions: Vec<u32>,
    /// Samples of Table 3 (the paper: 32 to 1024, `spp/8` to `4 spp`).
    pub samples: Vec<u32>,
    /// Tile side of Tables 2 and 3 (the paper: 512, `res/4`).
    pub fixed_tile: u32,
    /// Detail levels of the memory table.
    pub memory_details: Vec<(&'static str, f32)>,
    /// Cornell frame side of the kernel micro benchmark.
    pub micro_res: u32,
    /// Samples per pixel of the kernel micro benchmark.
    pub micro_spp: u32,
    /// Rays per BVH micro benchmark.
    pub micro_rays: usize,
    /// Round trips of the offload micro benchmark.
    pub micro_round_trips: usize,
}

/// Tile sides from 16 (the scaled stand-in for the paper's 32x32) in
/// powers of two below `res`, then the full frame.
pub fn tile_sizes(res: u32) -> Vec<u32> {
    let mut v: Vec<u32> = std::iter::successors(Some(16u32), |t| Some(t * 2)).take_while(|&t| t < res).collect();
    v.push(res);
    v
}

impl Scale {
    /// The sizes at this scale. `Small` keeps the paper's ratios (tiles a
    /// quarter of the frame in Tables 2 and 3, resolutions `res/8 .. res`,
    /// samples `spp/8 .. 4 spp`) at a frame an eighth of the paper's side.
    pub fn params(self) -> ScaleParams {
        match self {
            Scale::Tiny => ScaleParams {
                res: 32,
                spp: 2,
                tatra_detail: 0.002,
                bones_detail: 0.002,
                bounces: 4,
                runs: 1,
                tiles: tile_sizes(32),
                resolutions: vec![16, 32],
                samples: vec![1, 2],
                fixed_tile: 16,
                memory_details: vec![("tatra", 0.001), ("tatra", 0.002), ("bones", 0.001), ("bones", 0.002)],
                micro_res: 16,
                micro_spp: 2,
                micro_rays: 2_000,
                micro_round_trips: 200,
            },
            Scale::Small => ScaleParams {
                res: 256,
                spp: 16,
                tatra_detail: 0.1,
                bones_detail: 0.05,
                bounces: 8,
                runs: 3,
                tiles: tile_sizes(256),
                resolutions: vec![32, 64, 128, 256],
                samples: vec![2, 4, 8, 16, 32, 64],
                fixed_tile: 64,
                memory_details: vec![
                    ("tatra", 0.025),
                    ("tatra", 0.05),
                    ("tatra", 0.1),
                    ("bones", 0.0125),
                    ("bones", 0.025),
                    ("bones", 0.05),
                ],
                micro_res: 64,
                micro_spp: 16,
                micro_rays: 200_000,
                micro_round_trips: 5_000,
            },
            Scale::Paper => ScaleParams {
                res: 2048,
                spp: 256,
                tatra_detail: 1.0,
                bones_detail: 1.0,
                bounces: 8,
                runs: 3,
                tiles: tile_sizes(2048),
                resolutions: vec![256, 512, 1024, 2048],
                samples: vec![32, 64, 128, 256, 512, 1024],
                fixed_tile: 512,
                memory_details: vec![
                    ("tatra", 0.1),
                    ("tatra", 0.3),
                    ("tatra", 1.0),
                    ("bones", 0.1),
                    ("bones", 0.3),
                    ("bones", 1.0),
                ],
                micro_res: 256,
                micro_spp: 64,
                micro_rays: 1_000_000,
                micro_round_trips: 20_000,
            },
        }
    }
}
