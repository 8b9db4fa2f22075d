//! The spine of a render, in one place: a scene becomes kernel data
//! ([`crate::build`]), one flat arena (encoded, then decoded in full once to
//! prove it valid), the devices of a spec render it into a film
//! ([`crate::render`]), and the film becomes an image ([`crate::output`]).
//!
//! The CLI, the paper runner, the benches and the tests all go through
//! [`Session`], so that they render exactly what a user's command renders.
//! It does no I/O of its own except writing the images it is asked for.

use crate::build::{build, BuildError, BuildStats, KernelSettings};
use crate::output::{write_image, write_image_until, ImageFormat, OutputError};
use crate::render::{render_decoded, Film, Progress, RenderError, RenderOptions, Rendered};
use crate::scene::Scene;
use phitrace_shared::arena::{decode, encode, view_validated};
use phitrace_shared::{ArenaBuf, ArenaError, KernelGlobals};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Instant;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SessionError {
    #[error("scene '{scene}': {source}")]
    Build { scene: String, source: BuildError },
    #[error("the arena does not decode: {0}")]
    Arena(#[from] ArenaError),
}

/// A scene prepared for rendering: its arena, valid by construction, and
/// what preparing it took.
pub struct Session {
    arena: ArenaBuf,
    /// The scene's name, for messages and the summary.
    pub scene_name: String,
    pub settings: KernelSettings,
    pub build: BuildStats,
    /// Seconds to encode the arena and validate it.
    pub encode_seconds: f64,
    /// Seconds the scene took to read from its file or to generate (0 where
    /// the caller made it and did not say), set by whoever made it.
    pub import_seconds: f64,
    /// Seconds to hand the preparation's freed memory back to the system
    /// ([`Session::release_build_memory`]).
    pub release_seconds: f64,
}

impl Session {
    /// Build the kernel data of `scene` rendered with `settings` and encode
    /// it into one arena, decoded in full once to prove it valid.
    pub fn new(scene: &Scene, settings: &KernelSettings) -> Result<Session, SessionError> {
        let (kd, build) =
            build(scene, settings).map_err(|source| SessionError::Build { scene: scene.name.clone(), source })?;
        let started = Instant::now();
        let arena = encode(&kd.view());
        drop(kd);
        decode(arena.as_bytes())?;
        Ok(Session {
            arena,
            scene_name: scene.name.clone(),
            settings: *settings,
            build,
            encode_seconds: started.elapsed().as_secs_f64(),
            import_seconds: 0.0,
            release_seconds: 0.0,
        })
    }

    /// Seconds from the scene file to the arena: import, build (BVH and
    /// the rest), encoding and validation, and the release of the memory
    /// they freed.
    pub fn prepare_seconds(&self) -> f64 {
        self.import_seconds + self.build.total_seconds + self.encode_seconds + self.release_seconds
    }

    /// Return the memory that preparing the session freed to the system
    /// ([`crate::heap::release_free_pages`]): for the caller to call once it
    /// has dropped the scene too, before rendering. The time it takes counts
    /// in [`Session::prepare_seconds`].
    pub fn release_build_memory(&mut self) {
        let started = Instant::now();
        crate::heap::release_free_pages();
        self.release_seconds += started.elapsed().as_secs_f64();
    }

    /// The arena's bytes, as every device receives them.
    pub fn arena(&self) -> &[u8] {
        self.arena.as_bytes()
    }

    /// The kernel's view of the arena (zero-copy; validated when the session
    /// was made).
    pub fn view(&self) -> KernelGlobals<'_> {
        view_validated(self.arena.as_bytes()).expect("the session's arena was decoded when it was made")
    }

    /// Render the frame with the devices of `opts`.
    pub fn render(&self, opts: &RenderOptions, progress: &Progress) -> Result<Rendered, RenderError> {
        render_decoded(self.arena(), &self.view(), opts, progress)
    }

    /// Render and return only the film (tests and benches).
    pub fn film(&self, opts: &RenderOptions) -> Result<Film, RenderError> {
        self.render(opts, &Progress::default()).map(|r| r.film)
    }
}

impl Rendered {
    /// Write the image to `path`: `.exr` linear RGBA f32, `.png` an 8-bit
    /// sRGB preview; it appears complete or not at all.
    pub fn write_image(&self, path: &Path) -> Result<(), OutputError> {
        self.write_image_until(path, &AtomicBool::new(false))
    }

    /// [`Rendered::write_image`], abandoned (nothing written) once `cancel`
    /// reads true.
    pub fn write_image_until(&self, path: &Path, cancel: &AtomicBool) -> Result<(), OutputError> {
        write_image_until(path, self.film.width, self.film.height, &self.film.to_rgba(), cancel)
    }

    /// Write each pixel's sample count: `.exr` the counts exactly (in R, G
    /// and B), `.png` as grey levels, the largest count white.
    pub fn write_sample_map(&self, path: &Path) -> Result<(), OutputError> {
        let counts = &self.film.pixels;
        let scale = match ImageFormat::from_path(path)? {
            ImageFormat::Exr => 1.0,
            _ => 1.0 / counts.iter().map(|p| p.samples).max().unwrap_or(1).max(1) as f64,
        };
        let pixels: Vec<[f32; 4]> = counts
            .iter()
            .map(|p| {
                let v = (p.samples as f64 * scale) as f32;
                [v, v, v, 1.0]
            })
            .collect();
        write_image(path, self.film.width, self.film.height, &pixels)
    }

    /// Write a PNG of the image coloured by the device that rendered each pixel.
    pub fn write_tile_map(&self, path: &Path) -> Result<(), OutputError> {
        let pixels: Vec<[f32; 4]> = self.owner.iter().map(|&o| device_colour(o)).collect();
        write_image(path, self.film.width, self.film.height, &pixels)
    }
}

/// A distinct linear colour per device index, for tile maps.
fn device_colour(device: u16) -> [f32; 4] {
    const PALETTE: [[f32; 3]; 8] = [
        [0.9, 0.1, 0.1],
        [0.1, 0.6, 0.1],
        [0.1, 0.2, 0.9],
        [0.9, 0.7, 0.05],
        [0.6, 0.1, 0.7],
        [0.05, 0.7, 0.7],
        [0.9, 0.35, 0.05],
        [0.5, 0.5, 0.5],
    ];
    if device == u16::MAX {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let c = PALETTE[device as usize % PALETTE.len()];
    // Cycle brightness for specs with more devices than colours.
    let k = 1.0 / (1 + device as usize / PALETTE.len()) as f32;
    [c[0] * k, c[1] * k, c[2] * k, 1.0]
}
