//! The plan picture (the paper's Fig. 3): the prior localizability map with the initial and
//! final rover paths, the copter's flight path, its observation points and their footprints,
//! a legend, a colour bar and a scale bar.
//!
//! Drawn with `tiny-skia` (anti-aliased paths) and labelled with the public-domain 8x8
//! bitmap font of `font8x8`, so no font file is needed at run time.

use font8x8::UnicodeFonts;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, StrokeDash, Transform};
use wtm_belief::{BeliefCell, Grid};
use wtm_planner::copter::Observation;

/// Everything the picture shows.
pub struct PlanPicture<'a> {
    /// The grid.
    pub grid: Grid,
    /// The prior belief (its mean is the background).
    pub prior: &'a [BeliefCell],
    /// 1 = passable, 0 = hazard or keep-out.
    pub passable: &'a [u8],
    /// The first rover path, on the prior (cell indices).
    pub initial_path: &'a [u32],
    /// The final rover path, on the final predicted (or fused) belief.
    pub final_path: &'a [u32],
    /// Label of the final path in the legend.
    pub final_label: &'a str,
    /// The copter's flight path, metres.
    pub flight_path: &'a [[f64; 3]],
    /// The planned images.
    pub observations: &'a [Observation],
    /// A title line.
    pub title: &'a str,
}

/// Why a picture could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The canvas could not be allocated (zero or absurd size).
    #[error("cannot allocate a {0} x {1} px canvas")]
    Canvas(u32, u32),
    /// The belief or mask does not match the grid.
    #[error("picture data has {got} cells, the grid has {expected}")]
    SizeMismatch {
        /// Cells of the grid.
        expected: usize,
        /// Cells given.
        got: usize,
    },
    /// PNG encoding or writing failed.
    #[error("cannot write PNG {path}: {reason}")]
    Write {
        /// File.
        path: String,
        /// Why.
        reason: String,
    },
}

pub(crate) const MARGIN: u32 = 16;
const PANEL_W: u32 = 250;
pub(crate) const MAP_PX: u32 = 800;

/// Perceptual colour map (viridis, 9 stops) for the localizability index: dark = feature-rich
/// (little drift), yellow = feature-poor.
const VIRIDIS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [71, 44, 122],
    [59, 81, 139],
    [44, 113, 142],
    [33, 144, 141],
    [39, 173, 129],
    [92, 200, 99],
    [170, 220, 50],
    [253, 231, 37],
];

pub(crate) fn colormap(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f32;
    let i = (t.floor() as usize).min(VIRIDIS.len() - 2);
    let f = t - i as f32;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    std::array::from_fn(|c| (a[c] as f32 + f * (b[c] as f32 - a[c] as f32)).round() as u8)
}

pub(crate) struct Canvas {
    pub(crate) pixmap: Pixmap,
    /// Pixels per metre of the map panel.
    pub(crate) scale: f32,
    pub(crate) map_h: f32,
}

impl Canvas {
    /// Map metres to canvas pixels (y up in the map, down on the canvas).
    pub(crate) fn to_px(&self, x: f64, y: f64) -> (f32, f32) {
        (MARGIN as f32 + x as f32 * self.scale, MARGIN as f32 + self.map_h - y as f32 * self.scale)
    }

    pub(crate) fn stroke_polyline(
        &mut self,
        pts: &[(f32, f32)],
        color: Color,
        width: f32,
        dash: Option<[f32; 2]>,
    ) {
        let mut pb = PathBuilder::new();
        for (i, &(x, y)) in pts.iter().enumerate() {
            if i == 0 { pb.move_to(x, y) } else { pb.line_to(x, y) }
        }
        let Some(path) = pb.finish() else { return };
        let mut paint = Paint::default();
        paint.set_color(color);
        paint.anti_alias = true;
        let mut stroke = Stroke { width, ..Stroke::default() };
        if let Some([on, off]) = dash {
            stroke.dash = StrokeDash::new(vec![on, off], 0.0);
        }
        self.pixmap.stroke_path(&path, &paint, &stroke, Transform::identity(), None);
    }

    pub(crate) fn fill_rect(&mut self, x: f32, y: f32, w: f32, h: f32, color: Color) {
        if let Some(r) = Rect::from_xywh(x, y, w, h) {
            let mut paint = Paint::default();
            paint.set_color(color);
            self.pixmap.fill_rect(r, &paint, Transform::identity(), None);
        }
    }

    pub(crate) fn fill_circle(&mut self, x: f32, y: f32, r: f32, color: Color) {
        if let Some(path) = PathBuilder::from_circle(x, y, r) {
            let mut paint = Paint::default();
            paint.set_color(color);
            paint.anti_alias = true;
            self.pixmap.fill_path(&path, &paint, FillRule::Winding, Transform::identity(), None);
        }
    }

    /// Draws text with the 8x8 bitmap font at `size` pixels per font pixel.
    pub(crate) fn text(&mut self, x: f32, y: f32, s: &str, size: f32, color: Color) {
        for (n, ch) in s.chars().enumerate() {
            let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else { continue };
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        let gx = x + (n as f32 * 8.0 + col as f32) * size;
                        self.fill_rect(gx, y + row as f32 * size, size, size, color);
                    }
                }
            }
        }
    }
}

pub(crate) fn rgb(r: u8, g: u8, b: u8) -> Color {
    Color::from_rgba8(r, g, b, 255)
}

/// The colours of the picture, shared with the legend.
const INITIAL: (u8, u8, u8) = (30, 120, 255);
const FINAL: (u8, u8, u8) = (255, 140, 0);
const COPTER: (u8, u8, u8) = (230, 20, 20);

/// Draws the picture and returns the PNG bytes.
pub fn render_png(pic: &PlanPicture<'_>) -> Result<Vec<u8>, RenderError> {
    let grid = pic.grid;
    for len in [pic.prior.len(), pic.passable.len()] {
        if len != grid.cells() {
            return Err(RenderError::SizeMismatch { expected: grid.cells(), got: len });
        }
    }
    let (wm, hm) = grid.extent_m();
    let scale = MAP_PX as f32 / wm.max(hm) as f32;
    let (map_w, map_h) = ((wm as f32 * scale).round() as u32, (hm as f32 * scale).round() as u32);
    let (cw, ch) = (map_w + PANEL_W + 3 * MARGIN, map_h + 2 * MARGIN + 40);
    let pixmap = Pixmap::new(cw, ch).ok_or(RenderError::Canvas(cw, ch))?;
    let mut cv = Canvas { pixmap, scale, map_h: map_h as f32 };
    cv.pixmap.fill(rgb(255, 255, 255));

    // Background: the prior mean, colour-mapped over its 1st..99th percentile range.
    let (lo, hi) = mean_range(pic.prior);
    {
        let px_per_cell = scale * grid.resolution_m as f32;
        let data = cv.pixmap.data_mut();
        for py in 0..map_h {
            let y_m = (map_h as f32 - py as f32 - 0.5) / scale;
            let iy = ((y_m / grid.resolution_m as f32) as u32).min(grid.height - 1);
            for px in 0..map_w {
                let ix = (((px as f32 + 0.5) / px_per_cell) as u32).min(grid.width - 1);
                let i = grid.index(ix, iy) as usize;
                let c = if pic.passable[i] == 0 {
                    [20, 20, 20]
                } else {
                    colormap((pic.prior[i].mean - lo) / (hi - lo).max(1e-6))
                };
                let o = (((py + MARGIN) * cw + px + MARGIN) * 4) as usize;
                data[o..o + 4].copy_from_slice(&[c[0], c[1], c[2], 255]);
            }
        }
    }

    let path_px = |cv: &Canvas, path: &[u32]| -> Vec<(f32, f32)> {
        path.iter()
            .map(|&i| {
                let (x, y) = grid.centre_of(i);
                cv.to_px(x, y)
            })
            .collect()
    };
    // Footprints, then paths, then points on top.
    let copter = rgb(COPTER.0, COPTER.1, COPTER.2);
    for o in pic.observations {
        let h = o.footprint_side_m / 2.0;
        let corners = [
            (o.x - h, o.y - h),
            (o.x + h, o.y - h),
            (o.x + h, o.y + h),
            (o.x - h, o.y + h),
            (o.x - h, o.y - h),
        ];
        let pts: Vec<_> = corners.iter().map(|&(x, y)| cv.to_px(x, y)).collect();
        cv.stroke_polyline(&pts, copter, 2.0, None);
    }
    let initial = path_px(&cv, pic.initial_path);
    cv.stroke_polyline(&initial, rgb(255, 255, 255), 5.0, None);
    cv.stroke_polyline(&initial, rgb(INITIAL.0, INITIAL.1, INITIAL.2), 3.0, None);
    let fin = path_px(&cv, pic.final_path);
    cv.stroke_polyline(&fin, rgb(FINAL.0, FINAL.1, FINAL.2), 3.0, Some([10.0, 6.0]));
    let flight: Vec<_> = pic.flight_path.iter().map(|p| cv.to_px(p[0], p[1])).collect();
    cv.stroke_polyline(&flight, copter, 2.0, None);
    for o in pic.observations {
        let (x, y) = cv.to_px(o.x, o.y);
        cv.fill_circle(x, y, 5.0, rgb(255, 255, 255));
        cv.fill_circle(x, y, 4.0, copter);
    }
    let mark = |cv: &mut Canvas, p: Option<&u32>, label: &str| {
        if let Some(&i) = p {
            let (x, y) = grid.centre_of(i);
            let (px, py) = cv.to_px(x, y);
            cv.fill_circle(px, py, 6.0, rgb(255, 255, 255));
            cv.fill_circle(px, py, 4.0, rgb(0, 0, 0));
            cv.text(px + 8.0, py - 8.0, label, 2.0, rgb(255, 255, 255));
        }
    };
    mark(&mut cv, pic.initial_path.first(), "S");
    mark(&mut cv, pic.initial_path.last(), "G");

    // Scale bar: 20 m (or a fifth of the map when smaller), bottom left under the map.
    let bar_m = nice_length(wm / 5.0);
    let y0 = MARGIN as f32 + map_h as f32 + 14.0;
    cv.fill_rect(MARGIN as f32, y0, bar_m as f32 * scale, 6.0, rgb(0, 0, 0));
    cv.text(MARGIN as f32 + bar_m as f32 * scale + 8.0, y0 - 4.0, &format!("{bar_m} m"), 2.0, rgb(0, 0, 0));
    cv.text(MARGIN as f32 + 260.0, y0 - 4.0, pic.title, 1.5, rgb(0, 0, 0));

    // Legend panel.
    let lx = (2 * MARGIN + map_w) as f32;
    let mut ly = MARGIN as f32;
    let black = rgb(0, 0, 0);
    cv.text(lx, ly, "Legend", 2.0, black);
    ly += 28.0;
    let entries: [(&str, Color, Option<[f32; 2]>); 3] = [
        ("initial rover path", rgb(INITIAL.0, INITIAL.1, INITIAL.2), None),
        (pic.final_label, rgb(FINAL.0, FINAL.1, FINAL.2), Some([10.0, 6.0])),
        ("copter flight path", copter, None),
    ];
    for (label, color, dash) in entries {
        cv.stroke_polyline(&[(lx, ly + 6.0), (lx + 36.0, ly + 6.0)], color, 3.0, dash);
        cv.text(lx + 44.0, ly + 2.0, label, 1.25, black);
        ly += 22.0;
    }
    cv.fill_circle(lx + 18.0, ly + 6.0, 4.0, copter);
    cv.text(lx + 44.0, ly + 2.0, "observation point", 1.25, black);
    ly += 22.0;
    cv.stroke_polyline(
        &[(lx + 10.0, ly), (lx + 26.0, ly), (lx + 26.0, ly + 12.0), (lx + 10.0, ly + 12.0), (lx + 10.0, ly)],
        copter,
        2.0,
        None,
    );
    cv.text(lx + 44.0, ly + 2.0, "image footprint", 1.25, black);
    ly += 22.0;
    cv.fill_rect(lx + 10.0, ly, 16.0, 12.0, rgb(20, 20, 20));
    cv.text(lx + 44.0, ly + 2.0, "hazard / keep-out", 1.25, black);
    ly += 36.0;

    // Colour bar of the prior mean.
    cv.text(lx, ly, "prior localizability", 1.25, black);
    ly += 14.0;
    cv.text(lx, ly, "(mean; drift per m)", 1.25, black);
    ly += 18.0;
    let bar_h = 200.0;
    for k in 0..bar_h as u32 {
        let t = 1.0 - k as f32 / bar_h;
        let c = colormap(t);
        cv.fill_rect(lx, ly + k as f32, 24.0, 1.0, rgb(c[0], c[1], c[2]));
    }
    cv.text(lx + 32.0, ly, &format!("{hi:.2} feature-poor"), 1.25, black);
    cv.text(lx + 32.0, ly + bar_h - 10.0, &format!("{lo:.2} feature-rich"), 1.25, black);
    cv.pixmap.encode_png().map_err(|e| RenderError::Write { path: String::new(), reason: e.to_string() })
}

/// Draws the picture into a PNG file.
pub fn write_png(path: &std::path::Path, pic: &PlanPicture<'_>) -> Result<(), RenderError> {
    let bytes = render_png(pic)?;
    std::fs::write(path, bytes)
        .map_err(|e| RenderError::Write { path: path.display().to_string(), reason: e.to_string() })
}

/// 1st and 99th percentile of the means, so a few outliers do not wash out the map.
pub(crate) fn mean_range(cells: &[BeliefCell]) -> (f32, f32) {
    let mut m: Vec<f32> = cells.iter().map(|c| c.mean).filter(|v| v.is_finite()).collect();
    if m.is_empty() {
        return (0.0, 1.0);
    }
    m.sort_by(f32::total_cmp);
    let at = |q: f64| m[((m.len() - 1) as f64 * q).round() as usize];
    (at(0.01), at(0.99))
}

/// The largest of 1, 2, 5 x 10^k not above `x`.
pub(crate) fn nice_length(x: f64) -> f64 {
    let p = 10f64.powf(x.max(1e-9).log10().floor());
    [5.0, 2.0, 1.0].into_iter().map(|k| k * p).find(|&v| v <= x).unwrap_or(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_lengths() {
        assert_eq!(nice_length(32.0), 20.0);
        assert_eq!(nice_length(9.0), 5.0);
        assert_eq!(nice_length(1.0), 1.0);
    }

    #[test]
    fn draws_a_picture_with_the_paths_on_it() {
        let grid = Grid::new(50, 40, 0.5).expect("valid");
        let prior: Vec<BeliefCell> =
            (0..grid.cells()).map(|i| BeliefCell::prior(0.5 + (i % 50) as f32 / 25.0, 0.1)).collect();
        let mut passable = vec![1u8; grid.cells()];
        passable[grid.index(25, 20) as usize] = 0;
        let path: Vec<u32> = (2..30).map(|k| grid.index(k, k.min(35))).collect();
        let obs = [Observation { x: 10.0, y: 5.0, z: 5.0, footprint_side_m: 6.0, noise_var: 0.01 }];
        let pic = PlanPicture {
            grid,
            prior: &prior,
            passable: &passable,
            initial_path: &path,
            final_path: &path,
            final_label: "final rover path",
            flight_path: &[[1.0, 15.0, 2.0], [10.0, 5.0, 5.0], [20.0, 18.0, 2.0]],
            observations: &obs,
            title: "test",
        };
        let png = render_png(&pic).expect("renders");
        assert_eq!(&png[1..4], b"PNG");
        let img = Pixmap::decode_png(&png).expect("decodes");
        // The observation point is drawn in the copter colour at its position: the 25 m wide
        // map spans 800 px, 32 px per metre.
        let (x, y) = (MARGIN as f32 + 10.0 * 32.0, MARGIN as f32 + 640.0 - 5.0 * 32.0);
        let p = img.pixel(x as u32, y as u32).expect("inside");
        assert_eq!((p.red(), p.green(), p.blue()), COPTER);
        let bad = PlanPicture { prior: &prior[1..], ..pic };
        assert!(matches!(render_png(&bad), Err(RenderError::SizeMismatch { .. })));
    }
}
