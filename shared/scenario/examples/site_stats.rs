//! Builds a scenario's site and prints its class table, proportions and build time;
//! optionally draws the class map (north up) as an RGB PNG.
//!
//! `cargo run --release -p wtm-scenario --example site_stats -- config/jezero.toml [out.png] [seed]`

use std::path::Path;

use wtm_scenario::{Scenario, Site};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = Path::new(args.first().map_or("config/jezero.toml", String::as_str));
    let mut scenario = Scenario::load(path)?;
    if let Some(seed) = args.get(2) {
        scenario = scenario.with_seed(seed.parse()?);
    }
    let t = std::time::Instant::now();
    let site = Site::build(&scenario, Scenario::base_dir(path))?;
    let elapsed = t.elapsed();
    println!(
        "{}: {} x {} cells at {} m, seed {}, built in {:.1} ms",
        scenario.site.name,
        site.grid.width,
        site.grid.height,
        site.grid.resolution_m,
        scenario.site.seed,
        elapsed.as_secs_f64() * 1e3
    );
    for (c, f) in site.classes.iter().zip(site.class_fractions()) {
        println!(
            "  {:>13}  mean {:4.2}  var {:5.3}  texture {:3.1}  passable {:5}  {:6.2} %",
            c.name,
            c.prior_mean,
            c.prior_var,
            c.texture,
            c.passable,
            100.0 * f
        );
    }
    if let Some(out) = args.get(1) {
        let (w, h) = (site.grid.width as usize, site.grid.height as usize);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for iy in (0..h).rev() {
            for ix in 0..w {
                let i = iy * w + ix;
                let colour = site.classes.get(site.class_map[i] as usize).map_or([255, 0, 255], |c| c.colour);
                // Shade by texture so the ripples show.
                let shade = (1.15
                    - 0.15 * site.texture[i]
                        / site.classes.get(site.class_map[i] as usize).map_or(1.0, |c| c.texture as f32))
                .clamp(0.6, 1.2);
                rgb.extend(colour.iter().map(|&v| (v as f32 * shade).min(255.0) as u8));
            }
        }
        let file = std::io::BufWriter::new(std::fs::File::create(out)?);
        let mut enc = png::Encoder::new(file, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&rgb)?;
        writer.finish()?;
        println!("class map written to {out}");
    }
    Ok(())
}
