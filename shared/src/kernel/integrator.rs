//! The path loop: unidirectional path tracing with next-event estimation,
//! multiple importance sampling (power heuristic) and Russian roulette, all
//! random numbers from the Cranley-Patterson rotated Sobol sequence.

use super::bvh::{
    intersect_closest_with, occluded_with, scanned, trace_pair, trace_two, Baseline, Hit, RayTests, ShadowQuery,
};
use super::camera::camera_ray;
use super::geometry::{hit_geometry, offset_ray_origin, surface_point};
use super::lanes::{self, DiffuseBounces, DiffuseHits, Lanes3, LANES};
use super::light::{emission, env_pdf, env_radiance, sample_light, triangle_light_pdf};
use super::texture::{eval_texture, WrapV};
use crate::bsdf::Bsdf;
use crate::film::PixelAccum;
use crate::layout::{light_kind, material_flags, material_kind, KMaterial, KernelGlobals, NONE};
use crate::sampling::{is_black, power_heuristic, CdfSampler, Frame};
use crate::sobol;
use glam::{Vec2, Vec3, Vec3A};
use std::cell::Cell;

/// Random numbers of one pixel sample: dimension `d` of Sobol point `index`,
/// rotated by the pixel's hash, taken a bounce's dimensions at a time.
struct SampleDims<'a> {
    directions: &'a [u32],
    /// The point's row of the arena's points table; empty past the table.
    row: &'a [u32],
    shifts: &'a PixelShifts,
    index: u32,
}

/// Bounces whose Cranley-Patterson shifts are cached per pixel.
const CACHED_BOUNCES: usize = 15;

/// The dimensions of one bounce.
const BOUNCE_DIMS: usize = sobol::DIMS_PER_BOUNCE as usize;

/// The first dimension of bounce `bounce`.
#[inline(always)]
fn bounce_base(bounce: u32) -> u32 {
    sobol::DIMS_BASE + sobol::DIMS_PER_BOUNCE * bounce
}

/// A pixel's Cranley-Patterson shifts: the camera's at once, a bounce's on
/// its first use, kept for all the pixel's samples (the shift depends on the
/// pixel and dimension only, so the values are exactly those of
/// `sobol::dimension_shift`).
pub(crate) struct PixelShifts {
    pixel_hash: Cell<u32>,
    camera: Cell<[u32; sobol::DIMS_BASE as usize]>,
    /// Bit `b` set when `bounces[b]` holds bounce `b`'s shifts.
    filled: Cell<u32>,
    bounces: [Cell<[u32; BOUNCE_DIMS]>; CACHED_BOUNCES],
}

impl PixelShifts {
    pub(crate) fn new(pixel_hash: u32) -> PixelShifts {
        let shifts = PixelShifts {
            pixel_hash: Cell::new(0),
            camera: Cell::new([0; sobol::DIMS_BASE as usize]),
            filled: Cell::new(0),
            bounces: [const { Cell::new([0; BOUNCE_DIMS]) }; CACHED_BOUNCES],
        };
        shifts.reset(pixel_hash);
        shifts
    }

    /// Make these the shifts of another pixel (no sample may still read
    /// the old ones).
    fn reset(&self, pixel_hash: u32) {
        self.pixel_hash.set(pixel_hash);
        self.camera.set(std::array::from_fn(|d| sobol::dimension_shift(pixel_hash, d as u32)));
        self.filled.set(0);
    }

    /// The shifts of bounce `bounce`'s dimensions.
    #[inline(always)]
    fn bounce(&self, bounce: u32) -> [u32; BOUNCE_DIMS] {
        match self.bounces.get(bounce as usize) {
            Some(cached) if self.filled.get() & (1 << bounce) != 0 => cached.get(),
            _ => self.fill(bounce),
        }
    }

    /// [`PixelShifts::bounce`] on a bounce's first use in the pixel (or
    /// past the cache): the shifts computed, and cached where they fit.
    #[cold]
    #[inline(never)]
    fn fill(&self, bounce: u32) -> [u32; BOUNCE_DIMS] {
        let first = bounce_base(bounce);
        let shifts = std::array::from_fn(|i| sobol::dimension_shift(self.pixel_hash.get(), first + i as u32));
        if let Some(cached) = self.bounces.get(bounce as usize) {
            cached.set(shifts);
            self.filled.set(self.filled.get() | 1 << bounce);
        }
        shifts
    }
}

impl SampleDims<'_> {
    /// The unshifted points of dimensions `first..first + N`: a slice of the
    /// table's row, or computed past it.
    #[inline(always)]
    fn points<const N: usize>(&self, first: u32) -> [u32; N] {
        let tabulated = self.row.get(first as usize..first as usize + N).and_then(|p| <[u32; N]>::try_from(p).ok());
        tabulated
            .unwrap_or_else(|| std::array::from_fn(|i| sobol::sobol(self.directions, self.index, first + i as u32)))
    }

    /// The shifted points in [0, 1), all lanes at once (integer additions
    /// and exact conversions: the values of one dimension at a time).
    #[inline(always)]
    fn unit<const N: usize>(points: [u32; N], shifts: [u32; N]) -> [f32; N] {
        let mut out = [0.0; N];
        for i in 0..N {
            out[i] = sobol::to_unit(points[i].wrapping_add(shifts[i]));
        }
        out
    }

    /// The camera's dimensions: subpixel position, then lens position.
    #[inline(always)]
    fn camera(&self) -> [f32; sobol::DIMS_BASE as usize] {
        Self::unit(self.points(0), self.shifts.camera.get())
    }

    /// Bounce `bounce`'s dimensions (indexed by `sobol::BSDF_U` and the like).
    #[inline(always)]
    fn bounce(&self, bounce: u32) -> [f32; BOUNCE_DIMS] {
        Self::unit(self.points(bounce_base(bounce)), self.shifts.bounce(bounce))
    }
}

/// Accumulate samples `start..end` of pixel (x, y) into `acc`. The result
/// depends only on the KernelGlobals, the pixel and the sample indices: the
/// kernel runs in the best instruction set of this CPU ([`Isa::best`]), and
/// every instruction set gives the same bits.
pub fn path_trace(kg: &KernelGlobals<'_>, x: u32, y: u32, start: u32, end: u32, acc: &mut PixelAccum) {
    path_trace_isa(Isa::best(), kg, x, y, start, end, acc);
}

/// The instruction sets the kernel is compiled for. The same Rust code is
/// compiled once per set and chosen at run time; no set changes a result
/// (there is no floating-point contraction or fast-math, and glam picks its
/// code paths from the crate-wide target features, which stay the baseline).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// What the target guarantees (SSE2 on x86_64).
    Baseline,
    /// x86-64-v3: AVX2, FMA, BMI1/2, LZCNT, POPCNT (Haswell and later). The
    /// gain is the three-operand VEX encoding and the bit instructions.
    #[cfg(target_arch = "x86_64")]
    X86_64V3,
}

impl Isa {
    /// The fastest set this CPU runs (detected once).
    pub fn best() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            use std::sync::OnceLock;
            static BEST: OnceLock<Isa> = OnceLock::new();
            *BEST.get_or_init(|| if Isa::X86_64V3.supported() { Isa::X86_64V3 } else { Isa::Baseline })
        }
        #[cfg(not(target_arch = "x86_64"))]
        Isa::Baseline
    }

    /// Whether the set has a fused multiply-add instruction: the host then
    /// builds arenas whose triangle tests use it (`fused_triangle_test`).
    pub fn has_fma(self) -> bool {
        match self {
            Isa::Baseline => cfg!(any(target_arch = "aarch64", target_feature = "fma")),
            #[cfg(target_arch = "x86_64")]
            Isa::X86_64V3 => true,
        }
    }

    /// Whether this CPU runs the set.
    pub fn supported(self) -> bool {
        match self {
            Isa::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Isa::X86_64V3 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                    && std::arch::is_x86_feature_detected!("bmi1")
                    && std::arch::is_x86_feature_detected!("bmi2")
                    && std::arch::is_x86_feature_detected!("lzcnt")
                    && std::arch::is_x86_feature_detected!("popcnt")
            }
        }
    }
}

/// Evaluates `$body` with `$test` bound to the ray tests of `$isa` for the
/// triangle arithmetic of `$kg`: the AVX2 tests, inside [`in_v3`], where
/// `$isa` is x86-64-v3 and this CPU runs it; the baseline ones otherwise.
/// `$body` is compiled once per set.
macro_rules! with_ray_tests {
    ($isa:expr, $kg:expr, |$test:ident| $body:expr) => {{
        let fused = super::bvh::fused($kg);
        match $isa {
            #[cfg(target_arch = "x86_64")]
            isa @ Isa::X86_64V3 if isa.supported() => match super::bvh::Avx2::detect(fused) {
                // SAFETY: the CPU has every feature `in_v3` is compiled for
                // (checked by `supported` just above).
                Some(avx2) => unsafe {
                    in_v3(
                        avx2,
                        #[inline(always)]
                        move |$test| $body,
                    )
                },
                None => {
                    let $test = Baseline { fused };
                    $body
                }
            },
            _ => {
                let $test = Baseline { fused };
                $body
            }
        }
    }};
}

/// The x86-64-v3 entry: `kernel` is inlined here, so everything it inlines
/// (the whole path loop) is generated with these features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
fn in_v3<R>(avx2: super::bvh::Avx2, kernel: impl FnOnce(super::bvh::Avx2) -> R) -> R {
    kernel(avx2)
}

/// [`path_trace`] in a chosen instruction set; a set this CPU lacks falls
/// back to the baseline.
pub fn path_trace_isa(isa: Isa, kg: &KernelGlobals<'_>, x: u32, y: u32, start: u32, end: u32, acc: &mut PixelAccum) {
    path_trace_row_shading(isa, Shading::Lanes, kg, x, y, start, end, std::slice::from_mut(acc))
}

/// How the kernel shades its paths. Both give the same bits; the choice is
/// there for tests and measurements.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shading {
    /// Eight paths in flight, the common diffuse bounces shaded in
    /// vectors (the default).
    Lanes,
    /// Two paths in flight, each shaded on its own.
    OnePath,
}

/// [`path_trace`] for the pixels (x, y) to (x + n - 1, y), `n` the length
/// of `accs` (`accs[i]` takes pixel (x + i, y)): the same values as a call
/// per pixel, but the paths in flight are the row's, not one pixel's, so
/// that the lanes stay full until the row's last paths.
pub fn path_trace_row(kg: &KernelGlobals<'_>, x: u32, y: u32, start: u32, end: u32, accs: &mut [PixelAccum]) {
    path_trace_row_shading(Isa::best(), Shading::Lanes, kg, x, y, start, end, accs)
}

/// [`path_trace_row`] in a chosen instruction set and way of shading.
#[allow(clippy::too_many_arguments)]
pub fn path_trace_row_shading(
    isa: Isa,
    shading: Shading,
    kg: &KernelGlobals<'_>,
    x: u32,
    y: u32,
    start: u32,
    end: u32,
    accs: &mut [PixelAccum],
) {
    match shading {
        Shading::Lanes if lanes_apply(kg) => {
            with_ray_tests!(isa, kg, |test| path_trace_lanes(test, kg, x, y, start, end, accs))
        }
        _ => with_ray_tests!(isa, kg, |test| {
            for (i, acc) in accs.iter_mut().enumerate() {
                path_trace_samples(test, kg, x + i as u32, y, start, end, acc)
            }
        }),
    }
}

/// Whether the lane code can shade any bounce of the scene: it has an
/// emissive triangle and a diffuse material without emission.
/// Elsewhere (a scene lit by the environment alone, say) the lanes would
/// only add their bookkeeping to the one-path code.
fn lanes_apply(kg: &KernelGlobals<'_>) -> bool {
    kg.lights.iter().any(|l| l.kind == light_kind::TRIANGLE) && kg.materials.iter().any(lane_material)
}

/// A material the lane code shades: diffuse, without emission (a base
/// colour texture is looked up when the bounce is gathered).
#[inline(always)]
fn lane_material(m: &KMaterial) -> bool {
    m.kind != material_kind::DIELECTRIC
        && m.kind != material_kind::CONDUCTOR
        && is_black(Vec3::from_slice(&m.emission[..3]))
}

/// How many of `rays` (origin, unit direction) hit a surface: closest-hit
/// queries, or with `shadow` any-hit queries of that length. The rays are
/// traced in the chosen instruction set with its ray tests, as the path
/// loop traces them; for throughput measurements.
pub fn count_hits(isa: Isa, kg: &KernelGlobals<'_>, rays: &[(Vec3A, Vec3A)], shadow: Option<f32>) -> usize {
    with_ray_tests!(isa, kg, |test| count_hits_with(test, kg, rays, shadow))
}

#[inline(always)]
fn count_hits_with(test: impl RayTests, kg: &KernelGlobals<'_>, rays: &[(Vec3A, Vec3A)], shadow: Option<f32>) -> usize {
    match shadow {
        Some(len) => rays.iter().filter(|(o, d)| occluded_with(test, kg, *o, *d, len)).count(),
        None => rays.iter().filter(|(o, d)| intersect_closest_with(test, kg, *o, *d, f32::INFINITY).is_some()).count(),
    }
}

/// The sample loop, inlined into each instruction set's entry with that
/// set's ray tests. Two samples are in flight at a time and take their
/// bounces side by side, their rays walked in turns ([`trace_two`]), so
/// that the core overlaps up to four chains of dependent node loads; when
/// a path ends, the next sample of the range takes its place, so that
/// both slots stay busy until the samples run out (only the last path
/// goes on alone). Each sample's value is what it would be alone, and the
/// film's fixed-point sum does not depend on the order of the samples.
#[inline(always)]
fn path_trace_samples(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    x: u32,
    y: u32,
    start: u32,
    end: u32,
    acc: &mut PixelAccum,
) {
    let shifts = PixelShifts::new(sobol::pixel_hash(x, y, kg.integrator[0].seed));
    let scan = scanned(kg);
    let mut next = start;
    let mut begin = || {
        (next < end).then(|| {
            let dims = SampleDims::new(kg, next, &shifts);
            next += 1;
            let path = Path::start(kg, &dims, x, y);
            (dims, path)
        })
    };
    let (mut a, mut b) = (begin(), begin());
    while let (Some((dims_a, path_a)), Some((dims_b, path_b))) = (a.as_mut(), b.as_mut()) {
        let ((hit_a, blocked_a), (hit_b, blocked_b)) = trace_two(
            test,
            kg,
            scan,
            (path_a.o, path_a.d, path_a.pending.as_ref().map(|p| &p.0)),
            (path_b.o, path_b.d, path_b.pending.as_ref().map(|p| &p.0)),
        );
        let live_a = path_a.advance(kg, dims_a, hit_a, blocked_a);
        let live_b = path_b.advance(kg, dims_b, hit_b, blocked_b);
        for (slot, live) in [(&mut a, live_a), (&mut b, live_b)] {
            if !live {
                if let Some((_, path)) = slot.take() {
                    acc.add_sample(path.finish(test, kg).to_array());
                }
                *slot = begin();
            }
        }
    }
    // Samples have run out: at most one path is left.
    for (dims, mut path) in [a, b].into_iter().flatten() {
        path.run_alone(test, kg, &dims);
        acc.add_sample(path.finish(test, kg).to_array());
    }
}

/// The sample loop with [`LANES`] paths in flight, over a row of pixels
/// (`accs[i]` takes pixel (x + i, y)): all traced (two at a time, as in
/// [`path_trace_samples`]), then the bounces that the lane code covers
/// shaded at once ([`lanes::shade_diffuse`]) and the others one path at a
/// time. A path shaded in the lanes keeps its ray and throughput there
/// (slot `i` in lane `i`) until a bounce of the one-path code needs them.
/// A path that ends gives its slot to the next sample, the pixel's
/// or the next pixel's, so that the lanes stay full until the row's
/// samples run out. Each sample's value is that of [`path_trace_samples`].
#[inline(always)]
fn path_trace_lanes(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    x: u32,
    y: u32,
    start: u32,
    end: u32,
    accs: &mut [PixelAccum],
) {
    let ring: [PixelShifts; RING] = std::array::from_fn(|_| PixelShifts::new(0));
    let mut issue = Issue {
        kg,
        x,
        y,
        start,
        end,
        pixels: accs.len() as u32,
        pixel: 0,
        sample: start,
        shifts: None,
        users: [0; RING],
    };
    let scan = scanned(kg);
    let mut slots: [Option<Slot<'_>>; LANES] = std::array::from_fn(|_| issue.next(&ring));
    let mut ctx = LaneContext::new(kg);
    let mut buffers = LaneBuffers::default();
    loop {
        // Trace every path in flight, two at a time.
        let mut traced = [(None, false); LANES];
        let mut waiting = None;
        for i in 0..LANES {
            let Some(slot) = &slots[i] else { continue };
            match waiting.take() {
                None => waiting = Some(i),
                Some(j) => {
                    let a = slots[j].as_ref().expect("a waiting slot holds a path").path.ray(&buffers.state, j);
                    let b = slot.path.ray(&buffers.state, i);
                    (traced[j], traced[i]) =
                        trace_two(test, kg, scan, (a.0, a.1, a.2.as_ref()), (b.0, b.1, b.2.as_ref()));
                }
            }
        }
        if let Some(j) = waiting {
            let (o, d, shadow) = slots[j].as_ref().expect("a waiting slot holds a path").path.ray(&buffers.state, j);
            traced[j] = trace_ray(test, kg, o, d, shadow.as_ref());
        }

        // Shade: the lane code's bounces gathered, the others done here.
        let mut gathered = [false; LANES];
        let mut any = false;
        for (i, entry) in slots.iter_mut().enumerate() {
            let Some(slot) = entry else { continue };
            let (hit, blocked) = traced[i];
            slot.path.settle_shadow_in(&buffers.state, i, blocked);
            let live = match &hit {
                Some(hit) if slot.path.gather_diffuse(kg, &mut ctx, &slot.dims, hit, &mut buffers, i) => {
                    gathered[i] = true;
                    any = true;
                    continue;
                }
                _ => {
                    slot.path.leave_lanes(&buffers.state, i);
                    slot.path.advance_hit(kg, &slot.dims, hit)
                }
            };
            if !live {
                end_path(test, kg, entry, accs, &mut issue, &ring);
            }
        }
        if !any {
            if slots.iter().all(Option::is_none) {
                return;
            }
            continue;
        }
        lanes::shade_diffuse(&buffers.hits, &mut buffers.state);
        for (i, entry) in slots.iter_mut().enumerate() {
            if gathered[i] {
                let slot = entry.as_mut().expect("a gathered slot holds a path");
                if !slot.path.stay_in_lanes(&buffers.state, i) {
                    end_path(test, kg, entry, accs, &mut issue, &ring);
                }
            }
        }
    }
}

/// The closest hit of a ray and whether its shadow ray (if any) is
/// blocked, the two walked in turns.
#[inline(always)]
fn trace_ray(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    o: Vec3A,
    d: Vec3A,
    shadow: Option<&ShadowQuery>,
) -> (Option<Hit>, bool) {
    match shadow {
        None => (intersect_closest_with(test, kg, o, d, f32::INFINITY), false),
        Some(shadow) => trace_pair(test, kg, o, d, shadow),
    }
}

/// Lane `lane` of a vector quantity of the lanes.
#[inline(always)]
fn lane_vec(a: &Lanes3, lane: usize) -> Vec3A {
    Vec3A::new(a[0][lane], a[1][lane], a[2][lane])
}

/// The shadow ray that lane `lane` of `state` holds, if any.
#[inline(always)]
fn lane_shadow(state: &DiffuseBounces, lane: usize) -> Option<ShadowQuery> {
    (state.shadow[lane] != 0).then(|| ShadowQuery {
        origin: lane_vec(&state.shadow_origin, lane),
        dir: lane_vec(&state.shadow_dir, lane),
        tmax: state.shadow_tmax[lane],
    })
}

/// The lanes of [`path_trace_lanes`]: the hits gathered for the lane code
/// and the state of the paths in the lanes.
#[derive(Default)]
struct LaneBuffers {
    hits: DiffuseHits,
    state: DiffuseBounces,
}

/// What [`path_trace_lanes`] reads once per call for its gathers: the
/// light table's sampler and the lights picked so far.
struct LaneContext<'a> {
    /// `None` for a scene without lights (a table of fewer than 2 entries).
    light_pick: Option<CdfSampler<'a>>,
    /// Lights by index modulo [`LIGHT_CACHE`], with the index + 1 (0: none).
    light_keys: [u32; LIGHT_CACHE],
    lights: [Option<LaneLight>; LIGHT_CACHE],
}

/// Entries of [`LaneContext`]'s light cache.
const LIGHT_CACHE: usize = 8;

/// An emissive triangle as the lane code samples it.
#[derive(Clone, Copy, Debug)]
struct LaneLight {
    v0: [f32; 3],
    e1: [f32; 3],
    e2: [f32; 3],
    /// Not black.
    emission: [f32; 3],
    /// All bits set where the material emits on both sides.
    two_sided: u32,
}

impl<'a> LaneContext<'a> {
    fn new(kg: &KernelGlobals<'a>) -> LaneContext<'a> {
        LaneContext {
            light_pick: CdfSampler::new(kg.light_cdf),
            light_keys: [0; LIGHT_CACHE],
            lights: [None; LIGHT_CACHE],
        }
    }

    /// The light that `sample_light` picks with `u_pick` and the probability
    /// of picking it, where the lane code samples it: an emissive triangle
    /// whose material has no emission texture. `None` otherwise (the bounce
    /// goes through the one-path code).
    #[inline(always)]
    fn pick_light(&mut self, kg: &KernelGlobals<'_>, u_pick: f32) -> Option<(LaneLight, f32)> {
        if kg.lights.is_empty() {
            return None;
        }
        let (index, pmf, _) = self.light_pick.map_or((0, 0.0, 0.0), |s| s.sample(u_pick));
        let slot = index % LIGHT_CACHE;
        if self.light_keys[slot] != index as u32 + 1 {
            self.light_keys[slot] = index as u32 + 1;
            self.lights[slot] = Self::lane_light(kg, index);
        }
        self.lights[slot].map(|light| (light, pmf))
    }

    /// Light `index` as the lane code needs it, if it samples that light.
    #[cold]
    fn lane_light(kg: &KernelGlobals<'_>, index: usize) -> Option<LaneLight> {
        let light = kg.lights.get(index)?;
        if light.kind != light_kind::TRIANGLE {
            return None;
        }
        let prim = light.index as usize;
        let mat = &kg.materials[kg.tri_verts[prim].material as usize];
        let emission = Vec3::from_slice(&mat.emission[..3]);
        if mat.emission_texture != NONE || is_black(emission) {
            return None;
        }
        let tri = kg.triangle(prim);
        let xyz = |v: [f32; 4]| [v[0], v[1], v[2]];
        Some(LaneLight {
            v0: xyz(tri.v0),
            e1: xyz(tri.e1),
            e2: xyz(tri.e2),
            emission: emission.to_array(),
            two_sided: if mat.flags & material_flags::EMISSION_TWO_SIDED != 0 { !0 } else { 0 },
        })
    }
}

/// Pixels whose shifts [`path_trace_lanes`] keeps at once: one more than
/// the paths in flight, so that a pixel can always start while every slot
/// holds a path of another pixel.
const RING: usize = LANES + 1;

/// A path in flight in [`path_trace_lanes`]: its sample, the pixel (index
/// into the row) and the ring entry with the pixel's shifts.
struct Slot<'a> {
    dims: SampleDims<'a>,
    path: Path,
    pixel: u32,
    shifts: usize,
}

/// The samples of a row of pixels, pixel after pixel, handed to the slots
/// of [`path_trace_lanes`]; each pixel's shifts in an entry of the ring
/// that no path in flight uses.
struct Issue<'k, 'g> {
    kg: &'k KernelGlobals<'g>,
    x: u32,
    y: u32,
    start: u32,
    end: u32,
    pixels: u32,
    /// The pixel being handed out, its next sample and its ring entry.
    pixel: u32,
    sample: u32,
    shifts: Option<usize>,
    /// Paths in flight per ring entry, plus one for the pixel being handed out.
    users: [u8; RING],
}

impl<'g> Issue<'_, 'g> {
    /// The next sample's path; `None` when the row's samples have run out.
    #[inline(always)]
    fn next<'r>(&mut self, ring: &'r [PixelShifts; RING]) -> Option<Slot<'r>>
    where
        'g: 'r,
    {
        if self.start >= self.end {
            return None;
        }
        loop {
            if self.pixel >= self.pixels {
                return None;
            }
            if self.sample < self.end {
                break;
            }
            if let Some(k) = self.shifts.take() {
                self.users[k] -= 1;
            }
            self.pixel += 1;
            self.sample = self.start;
        }
        let (x, y) = (self.x + self.pixel, self.y);
        let k = match self.shifts {
            Some(k) => k,
            None => {
                let k = self.users.iter().position(|&u| u == 0).expect("the ring has an unused entry");
                ring[k].reset(sobol::pixel_hash(x, y, self.kg.integrator[0].seed));
                self.users[k] = 1;
                self.shifts = Some(k);
                k
            }
        };
        self.users[k] += 1;
        let dims = SampleDims::new(self.kg, self.sample, &ring[k]);
        self.sample += 1;
        let path = Path::start(self.kg, &dims, x, y);
        Some(Slot { dims, path, pixel: self.pixel, shifts: k })
    }
}

/// The path in `entry` has ended: its radiance into its pixel's `accs`
/// entry, and the slot to the next sample (empty when there is none).
#[inline(always)]
fn end_path<'r, 'g: 'r>(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    entry: &mut Option<Slot<'r>>,
    accs: &mut [PixelAccum],
    issue: &mut Issue<'_, 'g>,
    ring: &'r [PixelShifts; RING],
) {
    if let Some(slot) = entry.take() {
        accs[slot.pixel as usize].add_sample(slot.path.finish(test, kg).to_array());
        issue.users[slot.shifts] -= 1;
    }
    *entry = issue.next(ring);
}

#[inline]
fn max_component(v: Vec3) -> f32 {
    v.x.max(v.y).max(v.z)
}

impl<'a> SampleDims<'a> {
    #[inline(always)]
    fn new(kg: &KernelGlobals<'a>, index: u32, shifts: &'a PixelShifts) -> SampleDims<'a> {
        let integ = &kg.integrator[0];
        let width = integ.sobol_dimensions as usize;
        let row = if index < integ.sobol_points {
            kg.sobol_points.get(index as usize * width..(index as usize + 1) * width).unwrap_or_default()
        } else {
            &[]
        };
        SampleDims { directions: kg.sobol_directions, row, shifts, index }
    }
}

/// One camera path between bounces: the ray to trace next and what the
/// path has gathered.
struct Path {
    o: Vec3A,
    d: Vec3A,
    radiance: Vec3,
    throughput: Vec3,
    /// Density of the direction that led here, for MIS; delta scattering
    /// (and the camera) gives full weight to what is hit.
    prev_pdf: f32,
    prev_delta: bool,
    bounce: u32,
    /// The last bounce's shadow ray and what it brings if unblocked: traced
    /// together with the next ray (the two are independent), added before
    /// anything that ray finds, so the sum keeps its order.
    pending: Option<(ShadowQuery, Vec3)>,
    /// In [`path_trace_lanes`]: the ray (`o`, `d`), `throughput`,
    /// `prev_pdf` (with `prev_delta` false) and the pending shadow ray are
    /// not these fields but the slot's lane of the loop's
    /// [`DiffuseBounces`], where the last (lane) bounce left them.
    in_lanes: bool,
}

impl Path {
    #[inline(always)]
    fn start(kg: &KernelGlobals<'_>, dims: &SampleDims<'_>, x: u32, y: u32) -> Path {
        let c = dims.camera();
        let pair = |d: u32| Vec2::new(c[d as usize], c[d as usize + 1]);
        let (o, d) = camera_ray(&kg.camera[0], x, y, pair(sobol::FILTER_U), pair(sobol::LENS_U));
        Path {
            o,
            d,
            radiance: Vec3::ZERO,
            throughput: Vec3::ONE,
            prev_pdf: 0.0,
            prev_delta: true,
            bounce: 0,
            pending: None,
            in_lanes: false,
        }
    }

    /// The closest hit of the ray and whether the pending shadow ray (if
    /// any) is blocked, the two walked in turns.
    #[inline(always)]
    fn trace(&self, test: impl RayTests, kg: &KernelGlobals<'_>) -> (Option<Hit>, bool) {
        trace_ray(test, kg, self.o, self.d, self.pending.as_ref().map(|p| &p.0))
    }

    /// Trace and advance the path until it ends.
    #[inline(always)]
    fn run_alone(&mut self, test: impl RayTests, kg: &KernelGlobals<'_>, dims: &SampleDims<'_>) {
        loop {
            let (hit, blocked) = self.trace(test, kg);
            if !self.advance(kg, dims, hit, blocked) {
                return;
            }
        }
    }

    /// The path was traced (`hit` for its ray, `blocked` for its pending
    /// shadow ray): gather what was found and pick the next ray. False
    /// when the path has ended.
    #[inline(always)]
    fn advance(&mut self, kg: &KernelGlobals<'_>, dims: &SampleDims<'_>, hit: Option<Hit>, blocked: bool) -> bool {
        self.settle_shadow(blocked);
        self.advance_hit(kg, dims, hit)
    }

    /// The ray to trace next and the pending shadow ray: the fields, or
    /// lane `lane` of `state` where the path is in the lanes.
    #[inline(always)]
    fn ray(&self, state: &DiffuseBounces, lane: usize) -> (Vec3A, Vec3A, Option<ShadowQuery>) {
        if self.in_lanes {
            (lane_vec(&state.o, lane), lane_vec(&state.d, lane), lane_shadow(state, lane))
        } else {
            (self.o, self.d, self.pending.as_ref().map(|p| p.0))
        }
    }

    /// [`Path::settle_shadow`] for a path that may be in the lanes.
    #[inline(always)]
    fn settle_shadow_in(&mut self, state: &DiffuseBounces, lane: usize, blocked: bool) {
        if !self.in_lanes {
            return self.settle_shadow(blocked);
        }
        if state.shadow[lane] != 0 && !blocked {
            self.radiance += Vec3::from(lane_vec(&state.shadow_light, lane));
        }
    }

    /// A path in the lanes (its shadow ray settled) takes its ray,
    /// throughput and density from lane `lane` of `state` into its fields,
    /// for the one-path code.
    #[inline(always)]
    fn leave_lanes(&mut self, state: &DiffuseBounces, lane: usize) {
        if !self.in_lanes {
            return;
        }
        self.o = lane_vec(&state.o, lane);
        self.d = lane_vec(&state.d, lane);
        self.throughput = lane_vec(&state.throughput, lane).into();
        self.prev_pdf = state.pdf[lane];
        self.prev_delta = false;
        self.in_lanes = false;
    }

    /// The pending shadow ray was traced: add what it brings unless it is
    /// `blocked`.
    #[inline(always)]
    fn settle_shadow(&mut self, blocked: bool) {
        if let Some((_, light)) = self.pending.take() {
            if !blocked {
                self.radiance += light;
            }
        }
    }

    /// [`Path::advance`] once the shadow ray is settled.
    #[inline(always)]
    fn advance_hit(&mut self, kg: &KernelGlobals<'_>, dims: &SampleDims<'_>, hit: Option<Hit>) -> bool {
        let integ = &kg.integrator[0];
        let d = self.d;
        // The environment where nothing is hit.
        let Some(hit) = hit else {
            let le = env_radiance(kg, d);
            if !is_black(le) {
                let w = if self.prev_delta { 1.0 } else { power_heuristic(1.0, self.prev_pdf, 1.0, env_pdf(kg, d)) };
                self.radiance += self.throughput * le * w;
            }
            return false;
        };
        let sp = surface_point(kg, &hit, d);

        // Emission seen by this ray, weighted against light sampling.
        let le = emission(kg, sp.material, sp.uv, sp.front);
        if !is_black(le) {
            let w = if self.prev_delta {
                1.0
            } else {
                let cos_light = sp.ng.dot(d);
                power_heuristic(1.0, self.prev_pdf, 1.0, triangle_light_pdf(kg, hit.prim, sp.area, hit.t, cos_light))
            };
            self.radiance += self.throughput * le * w;
        }
        if self.bounce >= integ.max_bounces {
            return false;
        }
        let u = dims.bounce(self.bounce);
        let pair = |d: u32| Vec2::new(u[d as usize], u[d as usize + 1]);

        // Build the BSDF in a shading frame on the side the ray came from
        // (glass keeps the outside frame and sees which side from wo).
        let mat = &kg.materials[sp.material as usize];
        let mut color = Vec3::from_slice(&mat.base_color[..3]);
        if mat.base_color_texture != NONE {
            color *= eval_texture(kg, mat.base_color_texture, sp.uv, WrapV::Repeat).truncate();
        }
        let wo = -d;
        let (bsdf, ng) = match mat.kind {
            material_kind::DIELECTRIC => (Bsdf::Dielectric { eta: mat.ior, tint: color }, sp.ng),
            material_kind::CONDUCTOR => {
                (Bsdf::Conductor { f0: color, alpha: mat.alpha }, if sp.front { sp.ng } else { -sp.ng })
            }
            _ => (Bsdf::Diffuse { albedo: color }, if sp.front { sp.ng } else { -sp.ng }),
        };
        let ns = if ng.dot(sp.ns) < 0.0 { -sp.ns } else { sp.ns };
        // A shading normal bent away from the viewer gives no usable frame.
        let n = if ns.dot(wo).signum() == ng.dot(wo).signum() { ns } else { ng };
        let frame = Frame::from_normal(n.into());
        let wo_local = frame.to_local(wo.into());

        // Sample direct light (next-event estimation), weighted against BSDF
        // sampling; its shadow ray is traced with the next ray.
        if !bsdf.is_delta() {
            let u_pick = u[sobol::LIGHT_PICK as usize];
            if let Some(ls) = sample_light(kg, sp.p, u_pick, pair(sobol::LIGHT_U)) {
                let same_side = ls.wi.dot(ng) > 0.0;
                let (f, bsdf_pdf) = bsdf.eval(wo_local, frame.to_local(ls.wi.into()));
                if same_side && !is_black(f) {
                    let origin = offset_ray_origin(sp.p, ng);
                    let tmax = if ls.dist.is_finite() { ls.dist * (1.0 - 1e-4) } else { f32::INFINITY };
                    // A delta light cannot be hit by a BSDF ray: full weight.
                    let w = if ls.delta { 1.0 } else { power_heuristic(1.0, ls.pdf, 1.0, bsdf_pdf) };
                    let light = self.throughput * f * ls.radiance * (w / ls.pdf);
                    self.pending = Some((ShadowQuery { origin, dir: ls.wi, tmax }, light));
                }
            }
        }

        // Sample the BSDF for the next direction.
        let Some(bs) = bsdf.sample(wo_local, pair(sobol::BSDF_U), u[sobol::BSDF_LOBE as usize]) else {
            return false;
        };
        let wi = Vec3A::from(frame.to_world(bs.wi));
        // Reflection must leave on the viewer's side of the true surface,
        // transmission on the other: anything else leaks light.
        let leaves_front = wi.dot(ng) > 0.0;
        let reflects = bs.wi.z * wo_local.z > 0.0;
        if leaves_front != (reflects == (wo.dot(ng) > 0.0)) || is_black(bs.weight) {
            return false;
        }
        self.throughput *= bs.weight;
        self.prev_pdf = bs.pdf;
        self.prev_delta = bs.delta;
        self.bounce += 1;

        // Possibly end the path with Russian roulette.
        if self.bounce > integ.rr_start_bounce {
            let q = max_component(self.throughput).min(1.0);
            if q.is_nan() || q <= 0.0 || u[sobol::TERMINATE as usize] >= q {
                return false;
            }
            self.throughput /= q;
        }
        self.o = offset_ray_origin(sp.p, if leaves_front { ng } else { -ng });
        self.d = wi;
        true
    }

    /// Put the bounce at `hit` into lane `lane` of the buffers' hits where
    /// the lane code shades it (see [`lanes`](super::lanes)), and the
    /// path's ray direction and throughput into its state there unless the
    /// path is in the lanes already: a diffuse surface without emission
    /// (its base colour texture looked up here), a bounce below the limit,
    /// and an emissive triangle without emission texture picked for
    /// next-event estimation. False, with nothing written, for every other
    /// bounce.
    #[inline(always)]
    fn gather_diffuse(
        &self,
        kg: &KernelGlobals<'_>,
        ctx: &mut LaneContext<'_>,
        dims: &SampleDims<'_>,
        hit: &Hit,
        buffers: &mut LaneBuffers,
        lane: usize,
    ) -> bool {
        let integ = &kg.integrator[0];
        if self.bounce >= integ.max_bounces {
            return false;
        }
        let prim = hit.prim as usize;
        let tv = &kg.tri_verts[prim];
        let mat = &kg.materials[tv.material as usize];
        if !lane_material(mat) {
            return false;
        }
        let units = dims.bounce(self.bounce);
        let Some((light, pmf)) = ctx.pick_light(kg, units[sobol::LIGHT_PICK as usize]) else {
            return false;
        };

        let (hits, state) = (&mut buffers.hits, &mut buffers.state);
        let put = |a: &mut Lanes3, v: [f32; 3]| {
            for (c, x) in a.iter_mut().zip(v) {
                c[lane] = x;
            }
        };
        let (p, n, ns) = hit_geometry(kg, hit);
        put(&mut hits.p, p.to_array());
        put(&mut hits.n, n.to_array());
        put(&mut hits.ns, ns.to_array());
        // The albedo as `advance_hit` forms it: the texture at the hit's
        // coordinates (interpolated as `surface_point` does) times the colour.
        let mut color = Vec3::from_slice(&mat.base_color[..3]);
        if mat.base_color_texture != NONE {
            let (u, v) = (hit.u, hit.v);
            let t = |i: usize| Vec2::from_array(kg.uvs[tv.v[i] as usize]);
            let uv = (1.0 - u - v) * t(0) + u * t(1) + v * t(2);
            color *= eval_texture(kg, mat.base_color_texture, uv, WrapV::Repeat).truncate();
        }
        put(&mut hits.albedo, color.to_array());
        if !self.in_lanes {
            put(&mut state.d, self.d.to_array());
            put(&mut state.throughput, self.throughput.to_array());
        }
        for k in lanes::LANE_DIMS.map(|k| k as usize) {
            hits.dims[k][lane] = units[k];
        }
        hits.roulette[lane] = if self.bounce + 1 > integ.rr_start_bounce { !0 } else { 0 };
        put(&mut hits.light_v0, light.v0);
        put(&mut hits.light_e1, light.e1);
        put(&mut hits.light_e2, light.e2);
        hits.light_pmf[lane] = pmf;
        put(&mut hits.light_emission, light.emission);
        hits.light_two_sided[lane] = light.two_sided;
        true
    }

    /// The lane code shaded the path's bounce (gathered by
    /// [`Path::gather_diffuse`]) into lane `lane` of `state`: where the
    /// path goes on, it stays there (in the lanes); where it has ended, its
    /// shadow ray (if any) is taken out for [`Path::finish`] and the answer
    /// is false.
    #[inline(always)]
    fn stay_in_lanes(&mut self, state: &DiffuseBounces, lane: usize) -> bool {
        if state.live[lane] == 0 {
            self.in_lanes = false;
            self.pending = lane_shadow(state, lane).map(|query| (query, lane_vec(&state.shadow_light, lane).into()));
            return false;
        }
        self.in_lanes = true;
        self.bounce += 1;
        true
    }

    /// The path's radiance once it has ended: a shadow ray still pending
    /// (the path ended after sampling a light) is traced alone.
    #[inline(always)]
    fn finish(self, test: impl RayTests, kg: &KernelGlobals<'_>) -> Vec3 {
        let mut radiance = self.radiance;
        if let Some((shadow, light)) = self.pending {
            if !occluded_with(test, kg, shadow.origin, shadow.dir, shadow.tmax) {
                radiance += light;
            }
        }
        radiance
    }
}
