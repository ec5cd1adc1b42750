//! The synthetic Jezero-like site, deterministic from the seed.
//!
//! Everything is built from value-noise fBm fields (random values on a coarse lattice,
//! quintic-interpolated, octaves summed), thresholded at quantiles so the class proportions
//! are the same on every seed, plus a few explicitly placed hazards. Each layer draws from
//! its own ChaCha8 stream (`seed`, stream id), so adding a layer never shifts another.
//! All passes are O(cells); no per-cell allocation.
//!
//! Layers, with the physical scales they use (metres, converted to cells):
//! - bedrock outcrops: fBm of 28 m base scale, top 16 % of cells;
//! - sand sheets: fBm of 34 m, the top 25 % of the remaining cells; their cores (score
//!   `f_sand + 0.35 f_dune`, 9 m detail) are dunes (8 % of all cells), the rest rippled sand
//!   (17 %); ripples are periodic crests of about 2.5 m wavelength across one wind
//!   direction, made sinuous by a 6 m warp field, and dunes carry 12 m crests;
//! - rock fields: fBm of 12 m biased towards bedrock margins (talus), 12 % of all cells,
//!   sprinkled with passable small rocks (0.1-0.35 m radius) that make their texture richer;
//! - regolith: everything else (about 47 %, less the hazards);
//! - hazards (impassable, about 1 %): 2 scarps (circular arcs, 1.2 m thick; 1 on maps
//!   under 100 m), 1 breached crater rim (a 1 m wide annulus with a 50 deg gap; none on
//!   maps under 40 m), and about 12 large rocks per 160 m x 160 m (0.8-1.8 m radius, 2 to
//!   64 of them, placed in rock fields first). Crater and scarp radii scale with the map.
//!   Every hazard's bounding circle stays 3 m inside the map, 3 m clear of every other
//!   hazard's, and `site.keep_clear_radius_m` clear of every `site.keep_clear_m` point, so
//!   no hazard can wall off a region: the passable cells stay connected.
//!
//! The texture (copter noise) factor is the class's `texture` times a modulation: ripples
//! `1 + 0.25 sin(crest phase)`, dunes `1 + 0.15 sin(...)`, elsewhere `1 + 0.2` fBm of 3 m,
//! small rocks x 0.6; never below 0.05 x the class's texture.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::schema::{Scenario, TerrainRole};

/// Independent random streams of the generator.
mod stream {
    pub const BEDROCK: u64 = 1;
    pub const SAND: u64 = 2;
    pub const DUNE: u64 = 3;
    pub const ROCK: u64 = 4;
    pub const TEXTURE: u64 = 5;
    pub const WARP: u64 = 6;
    pub const RIPPLE: u64 = 7;
    pub const SMALL_ROCKS: u64 = 8;
    pub const HAZARDS: u64 = 9;
}

/// Target fractions of all cells.
const BEDROCK_FRACTION: f64 = 0.16;
const SAND_FRACTION: f64 = 0.25;
const DUNE_FRACTION: f64 = 0.08;
const ROCK_FIELD_FRACTION: f64 = 0.12;

fn rng(seed: u64, id: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(id);
    r
}

#[inline]
fn quintic(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Adds `amp` x one octave of value noise with lattice spacing `cell` (cells) to `out`.
fn add_value_noise(out: &mut [f32], w: usize, h: usize, cell: f32, amp: f32, rng: &mut ChaCha8Rng) {
    let nx = (w as f32 / cell).ceil() as usize + 2;
    let ny = (h as f32 / cell).ceil() as usize + 2;
    let lattice: Vec<f32> = (0..nx * ny).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let (ox, oy): (f32, f32) = (rng.random(), rng.random());
    let cols: Vec<(usize, f32)> = (0..w)
        .map(|ix| {
            let u = (ix as f32 + 0.5) / cell + ox;
            let i = u.floor();
            ((i as usize).min(nx - 2), quintic(u - i))
        })
        .collect();
    for (iy, row) in out.chunks_exact_mut(w).enumerate().take(h) {
        let v = (iy as f32 + 0.5) / cell + oy;
        let j = v.floor();
        let ty = quintic(v - j);
        let j = (j as usize).min(ny - 2);
        let r0 = &lattice[j * nx..(j + 1) * nx];
        let r1 = &lattice[(j + 1) * nx..(j + 2) * nx];
        for (o, &(i, tx)) in row.iter_mut().zip(&cols) {
            let a = r0[i] + (r0[i + 1] - r0[i]) * tx;
            let b = r1[i] + (r1[i + 1] - r1[i]) * tx;
            *o += amp * (a + (b - a) * ty);
        }
    }
}

/// Fractional Brownian motion of value noise: octaves from `base` cells down to about 2
/// cells (at most 6), gain 1/2, scaled to about [-1, 1].
pub(crate) fn fbm(w: usize, h: usize, base: f32, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let mut out = vec![0.0f32; w * h];
    let (mut cell, mut amp, mut total) = (base.max(1.0), 1.0f32, 0.0f32);
    for _ in 0..6 {
        add_value_noise(&mut out, w, h, cell, amp, rng);
        total += amp;
        cell *= 0.5;
        amp *= 0.5;
        if cell < 2.0 {
            break;
        }
    }
    let inv = 1.0 / total;
    out.iter_mut().for_each(|v| *v *= inv);
    out
}

/// The threshold `t` such that about `fraction` of the included cells have `value >= t`
/// (a 8192-bin histogram, O(cells)). `None` when no cell is included.
fn top_threshold(values: &[f32], include: impl Fn(usize) -> bool, fraction: f64) -> Option<f32> {
    let (mut lo, mut hi, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0usize);
    for (i, &v) in values.iter().enumerate() {
        if include(i) {
            lo = lo.min(v);
            hi = hi.max(v);
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    const BINS: usize = 8192;
    let span = (hi - lo).max(1e-20);
    let bin = |v: f32| (((v - lo) / span * BINS as f32) as usize).min(BINS - 1);
    let mut hist = vec![0usize; BINS];
    for (i, &v) in values.iter().enumerate() {
        if include(i) {
            hist[bin(v)] += 1;
        }
    }
    let want = (fraction.clamp(0.0, 1.0) * n as f64).round() as usize;
    if want == 0 {
        return Some(f32::INFINITY);
    }
    let mut acc = 0;
    for b in (0..BINS).rev() {
        acc += hist[b];
        if acc >= want {
            return Some(lo + span * b as f32 / BINS as f32);
        }
    }
    Some(lo)
}

/// The largest factor the generator multiplies a class's texture by (the ripples'
/// `1 + 0.25 sin`; dunes reach 1.15, the other classes `1 + 0.2 fbm` <= 1.2, small rocks only
/// lower it). [`crate::Scenario::validate`] bounds a class's texture by `f32::MAX` over this,
/// so the generated texture stays finite.
pub(crate) const MAX_TEXTURE_MODULATION: f32 = 1.25;

/// What the generator makes: per cell, the class index and the texture factor.
pub(crate) struct SynthLayers {
    /// Index into `scenario.terrain.classes`.
    pub class_map: Vec<u8>,
    /// Texture factor (class texture x modulation).
    pub texture: Vec<f32>,
}

/// A hazard's bounding circle, cells.
#[derive(Clone, Copy)]
struct Circle {
    x: f32,
    y: f32,
    r: f32,
}

struct HazardPlacer<'a> {
    w: f32,
    h: f32,
    margin: f32,
    gap: f32,
    keep_clear: &'a [(f32, f32)],
    keep_clear_r: f32,
    placed: Vec<Circle>,
}

impl HazardPlacer<'_> {
    fn fits(&self, c: Circle) -> bool {
        let inside = c.x - c.r >= self.margin
            && c.y - c.r >= self.margin
            && c.x + c.r <= self.w - self.margin
            && c.y + c.r <= self.h - self.margin;
        let d = |a: (f32, f32)| ((a.0 - c.x).powi(2) + (a.1 - c.y).powi(2)).sqrt();
        inside
            && self.keep_clear.iter().all(|&p| d(p) - c.r >= self.keep_clear_r)
            && self.placed.iter().all(|o| d((o.x, o.y)) - c.r - o.r >= self.gap)
    }
}

/// Generates the class map and the texture of a synthetic site.
pub(crate) fn generate(scn: &Scenario) -> SynthLayers {
    let (w, h) = (scn.site.width as usize, scn.site.height as usize);
    let n = w * h;
    let res = scn.site.resolution_m as f32;
    let seed = scn.site.seed;
    let cells = |metres: f32| metres / res;
    let role_index =
        |role: TerrainRole| scn.terrain.classes.iter().position(|c| c.role == Some(role)).unwrap_or(0) as u8;
    let [bedrock, regolith, rock_field, ripples, dunes, hazard] = TerrainRole::ALL.map(role_index);

    let f_bed = fbm(w, h, cells(28.0), &mut rng(seed, stream::BEDROCK));
    let f_sand = fbm(w, h, cells(34.0), &mut rng(seed, stream::SAND));
    let f_dune = fbm(w, h, cells(9.0), &mut rng(seed, stream::DUNE));
    let f_rock = fbm(w, h, cells(12.0), &mut rng(seed, stream::ROCK));

    let mut class_map = vec![regolith; n];
    if let Some(t) = top_threshold(&f_bed, |_| true, BEDROCK_FRACTION) {
        for (c, &v) in class_map.iter_mut().zip(&f_bed) {
            if v >= t {
                *c = bedrock;
            }
        }
    }
    let free = |cm: &[u8], i: usize| cm[i] == regolith;
    let remaining = class_map.iter().filter(|&&c| c == regolith).count().max(1) as f64;
    if let Some(t) = top_threshold(&f_sand, |i| free(&class_map, i), SAND_FRACTION * n as f64 / remaining) {
        for i in 0..n {
            if class_map[i] == regolith && f_sand[i] >= t {
                class_map[i] = ripples;
            }
        }
    }
    let dune_score: Vec<f32> = f_sand.iter().zip(&f_dune).map(|(s, d)| s + 0.35 * d).collect();
    let sand_cells = class_map.iter().filter(|&&c| c == ripples).count().max(1) as f64;
    if let Some(t) =
        top_threshold(&dune_score, |i| class_map[i] == ripples, DUNE_FRACTION * n as f64 / sand_cells)
    {
        for i in 0..n {
            if class_map[i] == ripples && dune_score[i] >= t {
                class_map[i] = dunes;
            }
        }
    }
    drop(dune_score);
    let rock_score: Vec<f32> = f_rock.iter().zip(&f_bed).map(|(r, b)| r + 0.6 * b).collect();
    let remaining = class_map.iter().filter(|&&c| c == regolith).count().max(1) as f64;
    if let Some(t) =
        top_threshold(&rock_score, |i| free(&class_map, i), ROCK_FIELD_FRACTION * n as f64 / remaining)
    {
        for i in 0..n {
            if class_map[i] == regolith && rock_score[i] >= t {
                class_map[i] = rock_field;
            }
        }
    }
    drop(rock_score);
    drop(f_dune);
    drop(f_rock);
    drop(f_sand);
    drop(f_bed);

    // Texture modulation.
    let f_tex = fbm(w, h, cells(3.0), &mut rng(seed, stream::TEXTURE));
    let f_warp = fbm(w, h, cells(6.0), &mut rng(seed, stream::WARP));
    let mut rr = rng(seed, stream::RIPPLE);
    let theta: f32 = rr.random_range(0.0..std::f32::consts::PI);
    let ripple_wavelength = cells(rr.random_range(2.0f32..3.0));
    let dune_wavelength = cells(12.0);
    let (ct, st) = (theta.cos(), theta.sin());
    let tau = std::f32::consts::TAU;
    let class_texture: Vec<f32> = scn.terrain.classes.iter().map(|c| c.texture as f32).collect();
    let mut texture = vec![1.0f32; n];
    for iy in 0..h {
        for ix in 0..w {
            let i = iy * w + ix;
            let c = class_map[i];
            let along = ix as f32 * ct + iy as f32 * st;
            let m = if c == ripples {
                1.0 + 0.25 * (tau * along / ripple_wavelength + 2.0 * f_warp[i]).sin()
            } else if c == dunes {
                1.0 + 0.15 * (tau * along / dune_wavelength + 1.0 * f_warp[i]).sin()
            } else if c == hazard {
                1.0
            } else {
                1.0 + 0.2 * f_tex[i]
            };
            texture[i] = class_texture.get(c as usize).copied().unwrap_or(1.0) * m.max(0.05);
        }
    }
    drop(f_tex);
    drop(f_warp);

    // Small rocks in the rock fields: feature-rich, passable.
    let mut sr = rng(seed, stream::SMALL_ROCKS);
    let tries = n / 50;
    for _ in 0..tries {
        let i = sr.random_range(0..n);
        let radius = cells(sr.random_range(0.1f32..0.35));
        if class_map[i] != rock_field {
            continue;
        }
        let (cx, cy) = ((i % w) as f32, (i / w) as f32);
        stamp_disk(w, h, cx, cy, radius, |j| {
            if class_map[j] == rock_field {
                texture[j] *= 0.6;
            }
        });
    }

    place_hazards(scn, &mut class_map, hazard, rock_field, w, h);
    SynthLayers { class_map, texture }
}

/// Calls `f(index)` for every cell whose centre is within `r` cells of `(cx, cy)` (cell
/// coordinates of centres: cell `ix` has centre `ix`).
fn stamp_disk(w: usize, h: usize, cx: f32, cy: f32, r: f32, mut f: impl FnMut(usize)) {
    let (x0, x1) = ((cx - r).ceil().max(0.0) as usize, ((cx + r).floor().max(0.0) as usize).min(w - 1));
    let (y0, y1) = ((cy - r).ceil().max(0.0) as usize, ((cy + r).floor().max(0.0) as usize).min(h - 1));
    for y in y0..=y1 {
        for x in x0..=x1 {
            if (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2) <= r * r {
                f(y * w + x);
            }
        }
    }
}

fn place_hazards(scn: &Scenario, class_map: &mut [u8], hazard: u8, rock_field: u8, w: usize, h: usize) {
    let res = scn.site.resolution_m as f32;
    let cells = |metres: f32| metres / res;
    // Cell coordinates here are of centres: metres / res - 0.5.
    let keep_clear: Vec<(f32, f32)> =
        scn.site.keep_clear_m.iter().map(|p| (p[0] as f32 / res - 0.5, p[1] as f32 / res - 0.5)).collect();
    let mut placer = HazardPlacer {
        w: w as f32,
        h: h as f32,
        margin: cells(3.0),
        gap: cells(3.0),
        keep_clear: &keep_clear,
        keep_clear_r: cells(scn.site.keep_clear_radius_m as f32),
        placed: Vec::new(),
    };
    let mut rng = rng(scn.site.seed, stream::HAZARDS);
    let min_side = w.min(h) as f32; // cells
    let area_m2 = w as f32 * h as f32 * res * res;
    let tau = std::f32::consts::TAU;
    let mark = |class_map: &mut [u8], j: usize| class_map[j] = hazard;

    // Scarps: circular arcs.
    let scarps = if min_side * res >= 100.0 { 2 } else { 1 };
    for _ in 0..scarps {
        for _attempt in 0..200 {
            let radius = rng.random_range(0.12f32..0.2) * min_side;
            let span = rng.random_range(70f32..110.0).to_radians();
            let a0: f32 = rng.random_range(0.0..tau);
            let (cx, cy) = (rng.random_range(0.0..w as f32), rng.random_range(0.0..h as f32));
            let thick = cells(1.2);
            let point = |a: f32| (cx + radius * a.cos(), cy + radius * a.sin());
            let (p0, pm, p1) = (point(a0), point(a0 + span / 2.0), point(a0 + span));
            let (bx, by) = ((p0.0 + pm.0 + p1.0) / 3.0, (p0.1 + pm.1 + p1.1) / 3.0);
            let br = (0..=16)
                .map(|k| {
                    let p = point(a0 + span * k as f32 / 16.0);
                    ((p.0 - bx).powi(2) + (p.1 - by).powi(2)).sqrt()
                })
                .fold(0.0f32, f32::max)
                + thick;
            let circle = Circle { x: bx, y: by, r: br };
            if !placer.fits(circle) {
                continue;
            }
            placer.placed.push(circle);
            let (r_in, r_out) = (radius - thick / 2.0, radius + thick / 2.0);
            stamp_disk(w, h, bx, by, br, |j| {
                let (x, y) = ((j % w) as f32 - cx, (j / w) as f32 - cy);
                let d2 = x * x + y * y;
                if d2 < r_in * r_in || d2 > r_out * r_out {
                    return;
                }
                let ang = (y.atan2(x) - a0).rem_euclid(tau);
                if ang <= span {
                    mark(class_map, j);
                }
            });
            break;
        }
    }

    // A small breached crater: a rim annulus with a gap.
    if min_side * res >= 40.0 {
        for _attempt in 0..200 {
            let radius = rng.random_range(0.035f32..0.055) * min_side;
            let (cx, cy) = (rng.random_range(0.0..w as f32), rng.random_range(0.0..h as f32));
            let rim = cells(1.0);
            let gap_at: f32 = rng.random_range(0.0..tau);
            let gap = 50f32.to_radians();
            let circle = Circle { x: cx, y: cy, r: radius + rim };
            if !placer.fits(circle) {
                continue;
            }
            placer.placed.push(circle);
            let (r_in, r_out) = (radius - rim / 2.0, radius + rim / 2.0);
            stamp_disk(w, h, cx, cy, r_out, |j| {
                let (x, y) = ((j % w) as f32 - cx, (j / w) as f32 - cy);
                let d2 = x * x + y * y;
                let ang = (y.atan2(x) - gap_at).rem_euclid(tau);
                if d2 >= r_in * r_in && ang > gap {
                    mark(class_map, j);
                }
            });
            break;
        }
    }

    // Large rocks, in rock fields when possible.
    let rocks = ((12.0 * area_m2 / 25_600.0).round() as usize).clamp(2, 64);
    for _ in 0..rocks {
        for attempt in 0..200 {
            let radius = cells(rng.random_range(0.8f32..1.8));
            let (cx, cy) = (rng.random_range(0.0..w as f32), rng.random_range(0.0..h as f32));
            let (ix, iy) = ((cx as usize).min(w - 1), (cy as usize).min(h - 1));
            if attempt < 150 && class_map[iy * w + ix] != rock_field {
                continue;
            }
            let circle = Circle { x: cx, y: cy, r: radius };
            if !placer.fits(circle) {
                continue;
            }
            placer.placed.push(circle);
            stamp_disk(w, h, cx, cy, radius, |j| mark(class_map, j));
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_threshold_hits_the_fraction() {
        let v: Vec<f32> = (0..10_000).map(|i| ((i * 7919) % 10_000) as f32).collect();
        let t = top_threshold(&v, |_| true, 0.25).expect("cells");
        let above = v.iter().filter(|&&x| x >= t).count();
        assert!((2400..=2600).contains(&above), "{above}");
        assert!(top_threshold(&v, |_| false, 0.5).is_none());
    }
}
