//! The campaign picture: the whole traverse on the prior map (the driven path coloured by
//! sol, each sol's start marked), every sortie's flight and footprints in its sol's colour,
//! and beside the map the battery over the sols (with the reserve and the sorties) above
//! the planned `J` and the realized cost so far.

use tiny_skia::{Color, Pixmap};
use wtm_belief::BeliefCell;
use wtm_campaign::{CampaignSettings, CampaignState};
use wtm_mission::MissionSetup;

use crate::render::{Canvas, MAP_PX, MARGIN, RenderError, colormap, mean_range, nice_length, rgb};

/// Width of the side panel, pixels.
const PANEL_W: u32 = 440;

/// Sol colours (cycled): distinct on the viridis background.
const SOL_COLOURS: [(u8, u8, u8); 8] = [
    (255, 255, 255),
    (255, 80, 80),
    (255, 170, 0),
    (0, 220, 255),
    (255, 0, 200),
    (120, 255, 120),
    (255, 255, 0),
    (170, 120, 255),
];

fn sol_colour(sol: u32) -> Color {
    let (r, g, b) = SOL_COLOURS[(sol.saturating_sub(1) as usize) % SOL_COLOURS.len()];
    rgb(r, g, b)
}

fn lighten(c: u8) -> u8 {
    (c as u16 + (255 - c as u16) * 2 / 5) as u8
}

/// Draws the campaign of `state` (finished) and returns the PNG bytes.
pub fn render_campaign_png(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    state: &CampaignState,
    mask: &[u8],
) -> Result<Vec<u8>, RenderError> {
    let grid = *setup.grid();
    let prior: &[BeliefCell] = setup.site.prior.cells();
    for len in [prior.len(), mask.len()] {
        if len != grid.cells() {
            return Err(RenderError::SizeMismatch { expected: grid.cells(), got: len });
        }
    }
    let (wm, hm) = grid.extent_m();
    let scale = MAP_PX as f32 / wm.max(hm) as f32;
    let (map_w, map_h) = ((wm as f32 * scale).round() as u32, (hm as f32 * scale).round() as u32);
    let (cw, ch) = (map_w + PANEL_W + 3 * MARGIN, map_h.max(560) + 2 * MARGIN + 40);
    let pixmap = Pixmap::new(cw, ch).ok_or(RenderError::Canvas(cw, ch))?;
    let mut cv = Canvas { pixmap, scale, map_h: map_h as f32 };
    cv.pixmap.fill(rgb(255, 255, 255));
    let black = rgb(0, 0, 0);

    // The prior mean, lightened so the coloured tracks stand out.
    let (lo, hi) = mean_range(prior);
    {
        let px_per_cell = scale * grid.resolution_m as f32;
        let data = cv.pixmap.data_mut();
        for py in 0..map_h {
            let y_m = (map_h as f32 - py as f32 - 0.5) / scale;
            let iy = ((y_m / grid.resolution_m as f32) as u32).min(grid.height - 1);
            for px in 0..map_w {
                let ix = (((px as f32 + 0.5) / px_per_cell) as u32).min(grid.width - 1);
                let i = grid.index(ix, iy) as usize;
                let c = if mask[i] == 0 {
                    [40, 40, 40]
                } else {
                    colormap((prior[i].mean - lo) / (hi - lo).max(1e-6)).map(lighten)
                };
                let o = (((py + MARGIN) * cw + px + MARGIN) * 4) as usize;
                data[o..o + 4].copy_from_slice(&[c[0], c[1], c[2], 255]);
            }
        }
    }

    // Sorties: footprints and flight paths in their sol's colour, images as dots.
    for r in &state.records {
        let Some(s) = &r.sortie else { continue };
        let colour = sol_colour(r.sol);
        for o in &s.observations {
            let h = o.footprint_side_m / 2.0;
            let pts: Vec<_> = [
                (o.x - h, o.y - h),
                (o.x + h, o.y - h),
                (o.x + h, o.y + h),
                (o.x - h, o.y + h),
                (o.x - h, o.y - h),
            ]
            .iter()
            .map(|&(x, y)| cv.to_px(x, y))
            .collect();
            cv.stroke_polyline(&pts, black, 4.0, None);
            cv.stroke_polyline(&pts, colour, 2.0, None);
        }
        let flight: Vec<_> = s.flight_path.iter().map(|p| cv.to_px(p[0], p[1])).collect();
        cv.stroke_polyline(&flight, black, 3.5, Some([8.0, 5.0]));
        cv.stroke_polyline(&flight, colour, 1.8, Some([8.0, 5.0]));
        for o in &s.observations {
            let (x, y) = cv.to_px(o.x, o.y);
            cv.fill_circle(x, y, 5.0, black);
            cv.fill_circle(x, y, 3.5, colour);
        }
    }

    // The driven path, sol by sol.
    let driven = &state.track.driven;
    let mut from = 0usize;
    for r in &state.records {
        let to = (from + r.cells_entered as usize).min(driven.len() - 1);
        let pts: Vec<_> = driven[from..=to]
            .iter()
            .map(|&i| {
                let (x, y) = grid.centre_of(i);
                cv.to_px(x, y)
            })
            .collect();
        cv.stroke_polyline(&pts, black, 6.0, None);
        cv.stroke_polyline(&pts, sol_colour(r.sol), 3.5, None);
        let (x, y) = grid.centre_of(driven[from]);
        let (px, py) = cv.to_px(x, y);
        cv.fill_circle(px, py, 7.0, black);
        cv.fill_circle(px, py, 5.0, sol_colour(r.sol));
        cv.text(px + 9.0, py - 16.0, &format!("{}", r.sol), 2.0, black);
        from = to;
    }
    let mark = |cv: &mut Canvas, x: f64, y: f64, label: &str| {
        let (px, py) = cv.to_px(x, y);
        cv.fill_circle(px, py, 7.0, rgb(255, 255, 255));
        cv.fill_circle(px, py, 5.0, black);
        cv.text(px + 9.0, py + 2.0, label, 2.0, black);
    };
    let (gx, gy) = grid.centre_of(setup.rover_goal);
    mark(&mut cv, gx, gy, "G");
    mark(&mut cv, settings.first_takeoff[0], settings.first_takeoff[1], "T");
    mark(&mut cv, settings.home[0], settings.home[1], "H");

    // Scale bar and title.
    let bar_m = nice_length(wm / 5.0);
    let y0 = MARGIN as f32 + map_h as f32 + 14.0;
    cv.fill_rect(MARGIN as f32, y0, bar_m as f32 * scale, 6.0, black);
    cv.text(MARGIN as f32 + bar_m as f32 * scale + 8.0, y0 - 4.0, &format!("{bar_m} m"), 2.0, black);
    let title = format!(
        "{}: {}, truth {}, Omega {:.4} (J_init {:.4}), {} sorties",
        setup.scenario.site.name,
        state.policy.name(),
        state.draw,
        state.track.omega(setup.cost.weight()),
        state.j_initial.unwrap_or(f64::NAN),
        state.flights
    );
    cv.text(MARGIN as f32 + 200.0, y0 - 2.0, &title, 1.25, black);

    // Side panel: legend, battery, costs.
    let lx = (2 * MARGIN + map_w) as f32;
    let mut ly = MARGIN as f32;
    cv.text(lx, ly, "Traverse by sol", 2.0, black);
    ly += 26.0;
    for r in &state.records {
        let c = sol_colour(r.sol);
        cv.fill_rect(lx, ly, 30.0, 8.0, black);
        cv.fill_rect(lx + 1.0, ly + 1.0, 28.0, 6.0, c);
        let what = match &r.sortie {
            Some(s) => format!(
                "sol {:>2}: {:>4.1} m, sortie {} images {:.1} Wh",
                r.sol,
                r.driven_m,
                s.observations.len(),
                s.energy_wh
            ),
            None => format!("sol {:>2}: {:>4.1} m", r.sol, r.driven_m),
        };
        cv.text(lx + 38.0, ly, &what, 1.0, black);
        ly += 12.0;
    }
    ly += 6.0;
    cv.text(lx, ly, "T take-off, H copter home, G goal; dashed: flights", 1.0, black);
    ly += 14.0;
    cv.text(lx, ly, "squares: image footprints; dark: hazard/keep-out", 1.0, black);
    ly += 24.0;

    // Two charts over the sols: the battery (morning, after the sortie, next morning) and
    // the costs (the realized one so far, and each sol's J planned for the whole traverse).
    struct Series {
        points: Vec<(f64, f64)>,
        colour: Color,
        line: bool,
    }
    let sols = state.records.len().max(1) as f64;
    let chart =
        |cv: &mut Canvas, top: f32, title: &str, ymax: f64, series: &[Series], hlines: &[(f64, Color)]| {
            let (x0, w, h) = (lx + 44.0, PANEL_W as f32 - 64.0, 150.0);
            cv.text(lx, top, title, 1.0, black);
            let top = top + 14.0;
            cv.fill_rect(x0, top, 1.0, h, black);
            cv.fill_rect(x0, top + h, w, 1.0, black);
            let to =
                |s: f64, v: f64| (x0 + (s / sols) as f32 * w, top + h - (v / ymax.max(1e-12)) as f32 * h);
            for &(v, c) in hlines {
                let (ax, ay) = to(0.0, v);
                let (bx, _) = to(sols, v);
                cv.stroke_polyline(&[(ax, ay), (bx, ay)], c, 1.0, Some([4.0, 4.0]));
            }
            for sr in series {
                let pts: Vec<_> = sr.points.iter().map(|&(s, v)| to(s, v)).collect();
                if sr.line {
                    cv.stroke_polyline(&pts, sr.colour, 2.0, None);
                }
                for &(x, y) in &pts {
                    cv.fill_circle(x, y, 3.0, sr.colour);
                }
            }
            cv.text(lx, top - 2.0, &format!("{ymax:.1}"), 1.0, black);
            cv.text(lx, top + h - 8.0, "0", 1.0, black);
            for k in 0..state.records.len() {
                let (x, _) = to(k as f64 + 0.5, 0.0);
                cv.text(x - 4.0, top + h + 4.0, &format!("{}", k + 1), 1.0, black);
            }
            cv.text(x0 + w - 24.0, top + h + 14.0, "sol", 1.0, black);
            top + h + 26.0
        };
    let mut charge = Vec::new();
    let mut after = Vec::new();
    for (k, r) in state.records.iter().enumerate() {
        let s = k as f64;
        charge.push((s, r.battery_wh));
        if let Some(sortie) = &r.sortie {
            charge.push((s + 0.5, r.battery_wh - sortie.energy_wh));
            charge.push((s + 0.5, r.battery_wh - sortie.energy_wh));
            after.push((s + 0.5, r.battery_wh - sortie.energy_wh));
        }
        charge.push((s + 1.0, r.battery_end_wh));
    }
    ly = chart(
        &mut cv,
        ly,
        "battery, Wh; red: after a sortie, dashed: reserve",
        settings.energy.capacity.wh(),
        &[
            Series { points: charge, colour: rgb(40, 40, 160), line: true },
            Series { points: after, colour: rgb(230, 20, 20), line: false },
        ],
        &[(settings.energy.reserve.wh(), rgb(200, 0, 0))],
    );
    let omega = state.track.omega(setup.cost.weight());
    let jmax =
        state.records.iter().map(|r| r.j_planned).fold(state.j_initial.unwrap_or(0.0).max(omega), f64::max)
            * 1.1;
    let mut so_far = vec![(0.0, setup.cost.trace_wp0())];
    so_far.extend(state.records.iter().enumerate().map(|(k, r)| (k as f64 + 1.0, r.omega_true_so_far)));
    let planned: Vec<(f64, f64)> =
        state.records.iter().enumerate().map(|(k, r)| (k as f64 + 0.5, r.j_planned)).collect();
    let _ = chart(
        &mut cv,
        ly,
        "green: Omega so far; orange: J planned that sol",
        jmax,
        &[
            Series { points: so_far, colour: rgb(0, 130, 0), line: true },
            Series { points: planned, colour: rgb(220, 110, 0), line: false },
        ],
        &[(omega, rgb(0, 130, 0))],
    );
    cv.pixmap.encode_png().map_err(|e| RenderError::Write { path: String::new(), reason: e.to_string() })
}

/// Draws the campaign picture into a PNG file.
pub fn write_campaign_png(
    path: &std::path::Path,
    setup: &MissionSetup,
    settings: &CampaignSettings,
    state: &CampaignState,
    mask: &[u8],
) -> Result<(), RenderError> {
    let bytes = render_campaign_png(setup, settings, state, mask)?;
    std::fs::write(path, bytes)
        .map_err(|e| RenderError::Write { path: path.display().to_string(), reason: e.to_string() })
}
