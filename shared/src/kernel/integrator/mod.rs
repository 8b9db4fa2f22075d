//! The sample loops: unidirectional path tracing with next-event
//! estimation, multiple importance sampling (power heuristic) and Russian
//! roulette, all random numbers from the Cranley-Patterson rotated Sobol
//! sequence. The public entries ([`path_trace`], [`path_trace_row`] and
//! their variants with a chosen instruction set and way of shading) run
//! one of two loops in the instruction set `isa` picks: two paths in
//! flight (`path_trace_samples`) or eight, shaded in lanes where they can
//! be (`path_trace_lanes`). The path itself is `path::Path` (the state
//! machine each loop drives), its random numbers `dims::SampleDims`. The
//! instruction-set entries are here too (`with_ray_tests!`, `in_v3`), so
//! that each holds the whole loop it inlines.
//!
//! A loop decides only which path goes next and where its sample goes: it
//! must not change a path's value (each sample is what it would be alone,
//! and the film's fixed-point sum does not depend on the order). Every
//! function here stays `#[inline(always)]` down from the entries, so that
//! each instruction set's entry holds the whole loop. `tests/kernel.rs`
//! renders per pixel and by rows, one-path and in lanes, in every
//! instruction set, and demands the same bits.

use super::adaptive;
use super::bvh::{intersect_closest_with, occluded_with, scanned, trace_two, Baseline, RayTests};
use super::dims::{PixelShifts, SampleDims};
use super::isa::Isa;
use super::lanes::{self, LANES};
use super::row_film::RowFilm;
use crate::film::PixelAccum;
use crate::layout::{light_kind, KernelGlobals};
use glam::Vec3A;
use path::{lane_material, trace_ray, LaneBuffers, LaneContext, Path};

mod path;

/// Accumulate samples `start..end` of pixel (x, y) into `acc`. The result
/// depends only on the KernelGlobals, the pixel and the sample indices: the
/// kernel runs in the best instruction set of this CPU ([`Isa::best`]), and
/// every instruction set gives the same bits.
pub fn path_trace(kg: &KernelGlobals<'_>, x: u32, y: u32, start: u32, end: u32, acc: &mut PixelAccum) {
    path_trace_isa(Isa::best(), kg, x, y, start, end, acc);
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
    let adaptive = adaptive::applies(kg, start, end);
    // The rounds' closures are inlined, so that they are compiled for the
    // entry's instruction set: left to the compiler, they were compiled for
    // the baseline, and adaptive renders took 1.2x the time of fixed ones
    // on the Cornell box (1.03x inlined).
    match shading {
        Shading::Lanes if lanes_apply(kg) => with_ray_tests!(isa, kg, |test| {
            if adaptive {
                adaptive::row(
                    kg,
                    end,
                    accs,
                    #[inline(always)]
                    |off, from, to, round| path_trace_lanes(test, kg, x + off, y, from, to, round),
                )
            } else {
                path_trace_lanes(test, kg, x, y, start, end, accs)
            }
        }),
        _ => with_ray_tests!(isa, kg, |test| {
            if adaptive {
                adaptive::row(
                    kg,
                    end,
                    accs,
                    #[inline(always)]
                    |off, from, to, round| path_trace_pixels(test, kg, x + off, y, from, to, round),
                )
            } else {
                path_trace_pixels(test, kg, x, y, start, end, accs)
            }
        }),
    }
}

/// [`path_trace_samples`] for each pixel of the row that takes samples.
#[inline(always)]
fn path_trace_pixels<F: RowFilm + ?Sized>(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    x: u32,
    y: u32,
    start: u32,
    end: u32,
    film: &mut F,
) {
    for i in 0..film.pixels() {
        if film.takes(i) {
            path_trace_samples(test, kg, x + i, y, start, end, |sample, rgb| film.add(i, sample, rgb));
        }
    }
}

/// Whether the lane code can shade any bounce of the scene: it has an
/// emissive triangle and a diffuse material without emission.
/// Elsewhere (a scene lit by the environment alone, say) the lanes would
/// only add their bookkeeping to the one-path code.
fn lanes_apply(kg: &KernelGlobals<'_>) -> bool {
    kg.lights.iter().any(|l| l.kind == light_kind::TRIANGLE) && kg.materials.iter().any(lane_material)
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
    mut add: impl FnMut(u32, [f32; 3]),
) {
    let shifts = PixelShifts::new(kg, x, y);
    let scan = scanned(kg);
    let mut next = start;
    // A function, not a closure: a closure is compiled for the baseline
    // set, whichever entry calls it, unless the compiler inlines it (this
    // one, called three times, it did not); a function that is always
    // inlined is compiled for the entry.
    #[inline(always)]
    fn begin<'a>(
        kg: &KernelGlobals<'a>,
        shifts: &'a PixelShifts,
        next: &mut u32,
        end: u32,
        (x, y): (u32, u32),
    ) -> Option<(u32, SampleDims<'a>, Path)> {
        if *next >= end {
            return None;
        }
        let dims = SampleDims::new(kg, *next, shifts);
        *next += 1;
        let path = Path::start(kg, &dims, x, y);
        Some((*next - 1, dims, path))
    }
    let (mut a, mut b) = (begin(kg, &shifts, &mut next, end, (x, y)), begin(kg, &shifts, &mut next, end, (x, y)));
    while let (Some((_, dims_a, path_a)), Some((_, dims_b, path_b))) = (a.as_mut(), b.as_mut()) {
        let ((hit_a, blocked_a), (hit_b, blocked_b)) = trace_two(
            test,
            kg,
            scan,
            (path_a.o, path_a.d, path_a.pending.as_ref().map(|p| &p.0)),
            (path_b.o, path_b.d, path_b.pending.as_ref().map(|p| &p.0)),
        );
        let live_a = path_a.advance(test, kg, dims_a, hit_a, blocked_a);
        let live_b = path_b.advance(test, kg, dims_b, hit_b, blocked_b);
        for (slot, live) in [(&mut a, live_a), (&mut b, live_b)] {
            if !live {
                if let Some((sample, _, path)) = slot.take() {
                    add(sample, path.finish(test, kg).to_array());
                }
                *slot = begin(kg, &shifts, &mut next, end, (x, y));
            }
        }
    }
    // Samples have run out: at most one path is left.
    for (sample, dims, mut path) in [a, b].into_iter().flatten() {
        path.run_alone(test, kg, &dims);
        add(sample, path.finish(test, kg).to_array());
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
fn path_trace_lanes<F: RowFilm + ?Sized>(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    x: u32,
    y: u32,
    start: u32,
    end: u32,
    film: &mut F,
) {
    let ring: [PixelShifts; RING] = std::array::from_fn(|_| PixelShifts::new(kg, x, y));
    let mut issue =
        Issue { kg, x, y, start, end, pixels: film.pixels(), pixel: 0, sample: start, shifts: None, users: [0; RING] };
    let scan = scanned(kg);
    let mut slots: [Option<Slot<'_>>; LANES] = std::array::from_fn(|_| issue.next(&ring, film));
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
            slot.path.settle_shadow_in(test, kg, &buffers.state, i, blocked);
            let live = match &hit {
                Some(hit) if slot.path.gather_diffuse(kg, &mut ctx, &slot.dims, hit, &mut buffers, i) => {
                    gathered[i] = true;
                    any = true;
                    continue;
                }
                _ => {
                    slot.path.leave_lanes(kg, &buffers.state, i);
                    slot.path.advance_hit(kg, &slot.dims, hit)
                }
            };
            if !live {
                end_path(test, kg, entry, film, &mut issue, &ring);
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
                    end_path(test, kg, entry, film, &mut issue, &ring);
                }
            }
        }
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
    sample: u32,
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
    fn next<'r, F: RowFilm + ?Sized>(&mut self, ring: &'r [PixelShifts; RING], film: &F) -> Option<Slot<'r>>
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
            if self.sample < self.end && (self.shifts.is_some() || film.takes(self.pixel)) {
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
                ring[k].reset(self.kg, x, y);
                self.users[k] = 1;
                self.shifts = Some(k);
                k
            }
        };
        self.users[k] += 1;
        let (dims, sample) = (SampleDims::new(self.kg, self.sample, &ring[k]), self.sample);
        self.sample += 1;
        let path = Path::start(self.kg, &dims, x, y);
        Some(Slot { dims, path, pixel: self.pixel, sample, shifts: k })
    }
}

/// The path in `entry` has ended: its radiance into the film, and the
/// slot to the next sample (empty when there is none).
#[inline(always)]
fn end_path<'r, 'g: 'r, F: RowFilm + ?Sized>(
    test: impl RayTests,
    kg: &KernelGlobals<'_>,
    entry: &mut Option<Slot<'r>>,
    film: &mut F,
    issue: &mut Issue<'_, 'g>,
    ring: &'r [PixelShifts; RING],
) {
    if let Some(slot) = entry.take() {
        film.add(slot.pixel, slot.sample, slot.path.finish(test, kg).to_array());
        issue.users[slot.shifts] -= 1;
    }
    *entry = issue.next(ring, film);
}
