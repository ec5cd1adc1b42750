//! PNG and .npy loaders on files written in a temp dir and on `.npy` files NumPy wrote
//! (tests/data/numpy, made by its make_fixtures.py): every good and bad case; the `.npy`
//! site source; export round trip.

use std::path::{Path, PathBuf};

use wtm_belief::Grid;
use wtm_scenario::{
    NO_CLASS, Scenario, ScenarioError, Site, TerrainClass, read_class_png, read_npy_f32, read_npy_f32_from,
    read_npy_u8, write_class_png, write_npy_f32, write_npy_u8,
};

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);
impl TempDir {
    fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("wtm-scenario-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("temp dir");
        TempDir(p)
    }
    fn path(&self, f: &str) -> PathBuf {
        self.0.join(f)
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn class(name: &str, id: u8, colour: [u8; 3]) -> TerrainClass {
    TerrainClass {
        name: name.into(),
        id,
        colour,
        prior_mean: 1.0,
        prior_var: 0.1,
        passable: true,
        texture: 1.0,
        role: None,
    }
}

fn classes() -> Vec<TerrainClass> {
    vec![class("a", 10, [255, 0, 0]), class("b", 20, [0, 255, 0]), class("c", 1, [0, 0, 255])]
}

/// Writes a PNG image given top row first, with the png crate directly.
fn png(
    path: &Path,
    w: u32,
    h: u32,
    colour: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
    palette: bool,
) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).expect("create"));
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_color(colour);
    enc.set_depth(depth);
    if palette {
        enc.set_palette(vec![0u8; 3 * 256]);
    }
    let mut wr = enc.write_header().expect("header");
    wr.write_image_data(data).expect("data");
    wr.finish().expect("finish");
}

fn msg<T: std::fmt::Debug>(r: Result<T, ScenarioError>) -> String {
    r.expect_err("must be refused").to_string()
}

#[test]
fn class_png_good_cases_and_the_north_up_flip() {
    let dir = TempDir::new("png-good");
    let grid = Grid::new(3, 2, 1.0).expect("grid");
    let cls = classes();
    use png::{BitDepth::*, ColorType::*};
    // Image top row (north) = ids 10 20 1; bottom row = 1 1 10.
    let top_first = [10u8, 20, 1, 1, 1, 10];
    let want = vec![2u8, 2, 0, 0, 1, 2]; // grid row 0 is the south (bottom) row
    let p = dir.path("grey.png");
    png(&p, 3, 2, Grayscale, Eight, &top_first, false);
    assert_eq!(read_class_png(&p, &grid, &cls).expect("grey"), want);
    png(&p, 3, 2, Indexed, Eight, &top_first, true);
    assert_eq!(read_class_png(&p, &grid, &cls).expect("indexed"), want);
    let rgb: Vec<u8> =
        top_first.iter().flat_map(|&id| cls.iter().find(|c| c.id == id).expect("id").colour).collect();
    png(&p, 3, 2, Rgb, Eight, &rgb, false);
    assert_eq!(read_class_png(&p, &grid, &cls).expect("rgb"), want);
    let rgba: Vec<u8> = rgb.chunks(3).flat_map(|c| [c[0], c[1], c[2], 255]).collect();
    png(&p, 3, 2, Rgba, Eight, &rgba, false);
    assert_eq!(read_class_png(&p, &grid, &cls).expect("rgba"), want);
    // 4-bit greyscale: values 1 and 0 packed two per byte.
    let two = vec![class("zero", 0, [1, 1, 1]), class("one", 1, [2, 2, 2])];
    png(&p, 3, 2, Grayscale, Four, &[0x10, 0x10, 0x01, 0x00], false);
    assert_eq!(read_class_png(&p, &grid, &two).expect("4-bit"), vec![0, 1, 0, 1, 0, 1]);
    // Our own writer reads back.
    write_class_png(&p, &grid, &[1, 1, 10, 10, 20, 1]).expect("write");
    assert_eq!(read_class_png(&p, &grid, &cls).expect("round trip"), want);
    assert!(write_class_png(&p, &grid, &[1, 2]).is_err());
}

#[test]
fn class_png_bad_cases() {
    let dir = TempDir::new("png-bad");
    let grid = Grid::new(3, 2, 1.0).expect("grid");
    let cls = classes();
    let p = dir.path("bad.png");
    use png::{BitDepth::*, ColorType::*};
    png(&p, 3, 2, Grayscale, Eight, &[10, 20, 1, 1, 7, 10], false);
    let m = msg(read_class_png(&p, &grid, &cls));
    assert!(m.contains("pixel (x 1, y 1) (cell ix 1, iy 0): value 7 is not the id"), "{m}");
    png(&p, 3, 2, Rgb, Eight, &[255, 0, 0, 255, 0, 0, 255, 0, 0, 255, 0, 0, 255, 0, 0, 9, 9, 9], false);
    let m = msg(read_class_png(&p, &grid, &cls));
    assert!(m.contains("pixel (x 2, y 1)") && m.contains("#090909 is not the colour"), "{m}");
    png(&p, 3, 2, Rgba, Eight, &[255, 0, 0, 128].repeat(6), false);
    assert!(msg(read_class_png(&p, &grid, &cls)).contains("not opaque"));
    png(&p, 2, 2, Grayscale, Eight, &[10; 4], false);
    let m = msg(read_class_png(&p, &grid, &cls));
    assert!(m.contains("raster is 2 x 2 (width x height), the scenario's site is 3 x 2"), "{m}");
    png(&p, 3, 2, Grayscale, Sixteen, &[0u8; 12], false);
    assert!(msg(read_class_png(&p, &grid, &cls)).contains("16-bit PNGs are not supported"));
    png(&p, 3, 2, GrayscaleAlpha, Eight, &[10u8; 12], false);
    assert!(msg(read_class_png(&p, &grid, &cls)).contains("is not supported"));
    std::fs::write(&p, b"this is not a png").expect("write");
    assert!(msg(read_class_png(&p, &grid, &cls)).contains("not a readable PNG"));
    assert!(matches!(read_class_png(&dir.path("missing.png"), &grid, &cls), Err(ScenarioError::Io { .. })));
}

/// An `.npy` file NumPy wrote: a 3 x 4 array, values `0.25 + 0.5 i` in C order unless its
/// name says otherwise (tests/data/numpy/make_fixtures.py).
fn numpy_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/numpy").join(name)
}

#[test]
fn npy_good_and_bad_cases() {
    let dir = TempDir::new("npy");
    let grid = Grid::new(4, 3, 0.5).expect("grid");
    let data: Vec<f32> = (0..12).map(|i| i as f32 * 0.5 + 0.25).collect();
    let p = dir.path("a.npy");
    write_npy_f32(&p, &grid, &data).expect("write");
    assert_eq!(read_npy_f32(&p, &grid).expect("read"), data);
    let mask: Vec<u8> = (0..12).map(|i| (i % 2) as u8).collect();
    write_npy_u8(&p, &grid, &mask).expect("write u8");
    assert_eq!(read_npy_u8(&p, &grid).expect("read u8"), mask);
    assert!(msg(read_npy_f32(&p, &grid)).contains("dtype is '|u1', expected <f4 or >f4"));
    assert!(write_npy_f32(&p, &grid, &data[..5]).is_err());

    let mut bad = data.clone();
    bad[6] = f32::NAN; // row 1, col 2
    write_npy_f32(&p, &grid, &bad).expect("write");
    let m = msg(read_npy_f32(&p, &grid));
    assert!(m.contains("[1, 2] (cell ix 2, iy 1): value NaN is not finite"), "{m}");
    bad[6] = f32::INFINITY;
    write_npy_f32(&p, &grid, &bad).expect("write");
    assert!(msg(read_npy_f32(&p, &grid)).contains("value inf is not finite"));
    write_npy_f32(&p, &grid, &data).expect("write");
    let bytes = std::fs::read(&p).expect("read");
    std::fs::write(&p, &bytes[..bytes.len() - 10]).expect("truncate");
    assert!(msg(read_npy_f32(&p, &grid)).contains("data ends after 9 of 12 values"));
    std::fs::write(&p, b"\x93NUMPY garbage").expect("write");
    assert!(msg(read_npy_f32(&p, &grid)).contains("not a readable .npy"));
    assert!(matches!(read_npy_f32(&dir.path("none.npy"), &grid), Err(ScenarioError::Io { .. })));
    // The same reader on bytes in memory names the path it is given.
    let e =
        read_npy_f32_from(&mut &b"not an npy file"[..], Path::new("memory.npy"), &grid).expect_err("not npy");
    assert!(e.to_string().contains("memory.npy") && e.to_string().contains("magic"), "{e}");
}

#[test]
fn npy_files_numpy_wrote() {
    let grid = Grid::new(4, 3, 0.5).expect("grid");
    let data: Vec<f32> = (0..12).map(|i| i as f32 * 0.5 + 0.25).collect();
    for name in ["f4.npy", "f4_big_endian.npy", "f4_v2.npy", "f4_v3.npy"] {
        assert_eq!(read_npy_f32(&numpy_file(name), &grid).expect(name), data, "{name}");
    }
    assert_eq!(read_npy_u8(&numpy_file("u1.npy"), &grid).expect("u1"), (0..12).collect::<Vec<u8>>());
    let refusals = [
        ("f8.npy", "dtype is '<f8', expected <f4 or >f4"),
        ("f4_fortran.npy", "Fortran order"),
        ("f4_shape_12.npy", "shape is [12], expected 2 dimensions"),
        ("structured.npy", "dtype is structured"),
    ];
    for (name, wanted) in refusals {
        let m = msg(read_npy_f32(&numpy_file(name), &grid));
        assert!(m.contains(wanted) && m.contains(name), "{name}: {m}");
    }
    let m = msg(read_npy_f32(&numpy_file("f4.npy"), &Grid::new(3, 4, 0.5).expect("grid")));
    assert!(m.contains("raster is 4 x 3 (width x height), the scenario's site is 3 x 4"), "{m}");
    // What the writers write is byte for byte what NumPy wrote for the same array.
    let dir = TempDir::new("npy-numpy");
    let (f, u) = (dir.path("f4.npy"), dir.path("u1.npy"));
    write_npy_f32(&f, &grid, &data).expect("write f32");
    write_npy_u8(&u, &grid, &(0..12).collect::<Vec<u8>>()).expect("write u8");
    for (ours, numpys) in [(f, "f4.npy"), (u, "u1.npy")] {
        let theirs = std::fs::read(numpy_file(numpys)).expect("fixture");
        assert!(std::fs::read(&ours).expect("ours") == theirs, "{numpys}: the bytes differ from NumPy's");
    }
}

fn npy_scenario(dir: &TempDir, extra: &str) -> Scenario {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml"))
        .expect("small.toml");
    let text = text
        .replacen(
            "source = \"synthetic\"",
            &format!("source = \"npy\"\nmean_npy = \"mean.npy\"\nvar_npy = \"var.npy\"\n{extra}"),
            1,
        )
        .replacen("keep_clear_m = [[4.0, 4.0], [36.0, 36.0], [6.0, 22.0], [30.0, 36.0]]", "", 1);
    let _ = dir;
    Scenario::from_toml_str(&text, "npy scenario").expect("valid npy scenario")
}

#[test]
fn npy_site_source() {
    let dir = TempDir::new("npy-site");
    let grid = Grid::new(200, 200, 0.2).expect("grid");
    let n = grid.cells();
    let mean: Vec<f32> = (0..n).map(|i| 0.5 + (i % 7) as f32 * 0.25).collect();
    // sd from 0.1 to 0.3 of the mean.
    let var: Vec<f32> = (0..n).map(|i| ((0.1 + (i % 5) as f32 * 0.05) * mean[i]).powi(2)).collect();
    write_npy_f32(&dir.path("mean.npy"), &grid, &mean).expect("mean");
    write_npy_f32(&dir.path("var.npy"), &grid, &var).expect("var");
    let s = npy_scenario(&dir, "");
    let site = Site::build(&s, &dir.0).expect("npy site");
    assert_eq!(site.prior_mean(), mean);
    assert_eq!(site.prior_var(), var);
    // The prior's whole error is the correlated field's.
    assert!(site.prior.cells().iter().all(|c| c.corr_sd == (c.var as f64).sqrt() as f32));
    assert!(site.truth_clamped_fraction < 0.001, "{}", site.truth_clamped_fraction);

    // A prior so wide that the clamp would raise much of the drawn truth is refused,
    // naming the raster; with the truth given, it is accepted.
    let wide: Vec<f32> = mean.iter().map(|m| m * m).collect();
    write_npy_f32(&dir.path("wide.npy"), &grid, &wide).expect("wide");
    let mut s_wide = npy_scenario(&dir, "");
    s_wide.site.var_npy = Some("wide.npy".into());
    let err = Site::build(&s_wide, &dir.0).expect_err("too wide").to_string();
    assert!(err.contains("wide.npy") && err.contains("below the floor"), "{err}");
    assert!(site.class_map.iter().all(|&c| c == NO_CLASS));
    assert!(site.passable.iter().all(|&p| p == 1) && site.texture.iter().all(|&t| t == 1.0));
    assert!(site.truth.iter().all(|&t| t > 0.0));

    // Optional rasters.
    let mut mask = vec![1u8; n];
    mask[5] = 0;
    write_npy_u8(&dir.path("pass.npy"), &grid, &mask).expect("pass");
    let truth: Vec<f32> = (0..n).map(|i| 1.0 + (i % 3) as f32).collect();
    write_npy_f32(&dir.path("truth.npy"), &grid, &truth).expect("truth");
    write_npy_f32(&dir.path("tex.npy"), &grid, &vec![2.0; n]).expect("tex");
    let s2 = npy_scenario(
        &dir,
        "passable_npy = \"pass.npy\"\ntruth_npy = \"truth.npy\"\ntexture_npy = \"tex.npy\"",
    );
    let site = Site::build(&s2, &dir.0).expect("with optional rasters");
    assert_eq!(site.passable, mask);
    assert_eq!(site.truth, truth);
    assert!(site.texture.iter().all(|&t| t == 2.0));

    // Bad values, each named with file, position and value.
    let mut bad = var.clone();
    bad[201] = -0.5; // iy 1, ix 1
    write_npy_f32(&dir.path("var.npy"), &grid, &bad).expect("var");
    let m = msg(Site::build(&s, &dir.0));
    assert!(
        m.contains("var.npy") && m.contains("[1, 1]") && m.contains("-0.5 is a negative variance"),
        "{m}"
    );
    bad[201] = 0.0;
    write_npy_f32(&dir.path("var.npy"), &grid, &bad).expect("var");
    assert!(msg(Site::build(&s, &dir.0)).contains("zero variance"));
    write_npy_f32(&dir.path("var.npy"), &grid, &var).expect("var");
    let mut badm = mean.clone();
    badm[0] = 0.0;
    write_npy_f32(&dir.path("mean.npy"), &grid, &badm).expect("mean");
    assert!(msg(Site::build(&s, &dir.0)).contains("mean.npy: [0, 0] (cell ix 0, iy 0): value 0 must be > 0"));
    write_npy_f32(&dir.path("mean.npy"), &grid, &mean).expect("mean");
    mask[7] = 2;
    write_npy_u8(&dir.path("pass.npy"), &grid, &mask).expect("pass");
    assert!(msg(Site::build(&s2, &dir.0)).contains("value 2 must be 0 (impassable) or 1 (passable)"));
    std::fs::remove_file(dir.path("mean.npy")).expect("rm");
    assert!(matches!(Site::build(&s, &dir.0), Err(ScenarioError::Io { .. })));
}

#[test]
fn class_png_site_and_export_round_trip() {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/examples");
    let s = Scenario::load(&base.join("byo_class_png.toml")).expect("example");
    let site = Site::build(&s, &base).expect("the example PNG loads");
    assert!(site.class_fractions().iter().all(|&f| f > 0.0), "every class drawn in the example");
    // The example draws rocks (impassable) and the bedrock outcrop in the south-west.
    assert!(site.passable.contains(&0));
    let bedrock = site.classes.iter().position(|c| c.name == "bedrock").expect("bedrock") as u8;
    let sw = site.grid.index_at(20.0, 18.0).expect("in map");
    assert_eq!(site.class_map[sw as usize], bedrock);

    let dir = TempDir::new("export");
    let g = site.grid;
    write_npy_f32(&dir.path("prior_mean.npy"), &g, &site.prior_mean()).expect("mean");
    write_npy_f32(&dir.path("prior_var.npy"), &g, &site.prior_var()).expect("var");
    write_npy_u8(&dir.path("passable.npy"), &g, &site.passable).expect("passable");
    assert_eq!(read_npy_f32(&dir.path("prior_mean.npy"), &g).expect("read"), site.prior_mean());
    assert_eq!(read_npy_f32(&dir.path("prior_var.npy"), &g).expect("read"), site.prior_var());
    assert_eq!(read_npy_u8(&dir.path("passable.npy"), &g).expect("read"), site.passable);
    // The exported rasters reload as an npy site with the same prior.
    let ids: Vec<u8> = site.class_map.iter().map(|&c| site.classes[c as usize].id).collect();
    write_class_png(&dir.path("classes.png"), &g, &ids).expect("png");
    let mut again = s.clone();
    again.site.class_png = Some("classes.png".into());
    let back = Site::build(&again, &dir.0).expect("reload");
    assert_eq!(back.class_map, site.class_map);
    assert_eq!(back.prior.fingerprint(), site.prior.fingerprint());
    let mut npy = s.clone();
    npy.site.source = wtm_scenario::SiteSource::Npy;
    npy.site.class_png = None;
    npy.site.mean_npy = Some("prior_mean.npy".into());
    npy.site.var_npy = Some("prior_var.npy".into());
    npy.site.passable_npy = Some("passable.npy".into());
    let from_npy = Site::build(&npy, &dir.0).expect("npy reload");
    assert_eq!(from_npy.prior.fingerprint(), site.prior.fingerprint());
    assert_eq!(from_npy.passable, site.passable);
    // A PNG of the wrong size for the scenario.
    let small = Grid::new(10, 10, 0.25).expect("grid");
    write_class_png(&dir.path("classes.png"), &small, &[2; 100]).expect("png");
    assert!(matches!(Site::build(&again, &dir.0), Err(ScenarioError::RasterSize { .. })));
}
