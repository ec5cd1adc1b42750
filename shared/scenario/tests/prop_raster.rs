//! Property tests of the raster loaders `read_npy_f32`, `read_npy_u8` and `read_class_png`
//! (README, "Faults and bad input": bad input gets a clear error, never a panic).
//!
//! What is checked, and why:
//! - Valid files written by the crate's writers (and RGB PNGs by the png crate) round-trip
//!   exactly, for random small grids and values.
//! - Random bytes, valid files truncated at a random byte, valid files with random bits
//!   flipped or random bytes overwritten, and `.npy` files with forged headers never make a
//!   loader panic: each returns `Ok` (then with exactly one value per cell, finite for
//!   `f32`) or an error with a message.
//! - No loader allocates absurd memory because a header lies: this test binary counts the
//!   largest single allocation made by each thread (a wrapping global allocator), and
//!   every load of a file for a grid of at most 32 x 32 cells must stay below 16 MiB. A
//!   header claiming shape (1e9, 1e9), or a PNG claiming 2^31 x 2^31 pixels, must be
//!   refused by the grid check before any data is read, and an `.npy` header-length field
//!   of 4 GiB in a tiny file must not be trusted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use wtm_belief::Grid;
use wtm_scenario::{
    ScenarioError, TerrainClass, read_class_png, read_npy_f32, read_npy_u8, write_class_png, write_npy_f32,
    write_npy_u8,
};

/// The system allocator, recording the largest single request per thread.
struct Tracking;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards every call to `System` unchanged; the bookkeeping neither allocates nor
// panics (`try_with` fails quietly while a thread's locals are torn down).
unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = LARGEST.try_with(|m| m.set(m.get().max(layout.size())));
        // SAFETY: the caller's contract is passed through.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let _ = LARGEST.try_with(|m| m.set(m.get().max(layout.size())));
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = LARGEST.try_with(|m| m.set(m.get().max(new_size)));
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Tracking = Tracking;

/// The most one load of a small file may allocate at once.
const ALLOCATION_CAP: usize = 16 << 20;

/// Runs `f`, failing the case if it allocated more than `ALLOCATION_CAP` in one request.
fn bounded<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, TestCaseError> {
    LARGEST.with(|m| m.set(0));
    let out = f();
    let largest = LARGEST.with(Cell::get);
    prop_assert!(largest <= ALLOCATION_CAP, "{} allocated {} bytes at once", what, largest);
    Ok(out)
}

/// A fresh directory per test case (unique across threads and processes), removed on drop.
struct TempDir(PathBuf);
impl TempDir {
    fn new() -> Self {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("wtm-prop-raster-{}-{n}", std::process::id()));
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

fn classes() -> Vec<TerrainClass> {
    (0..4u8)
        .map(|k| TerrainClass {
            name: format!("c{k}"),
            id: k * 10 + 1,
            colour: [k * 60, 255 - k * 60, k],
            prior_mean: 1.0,
            prior_var: 0.1,
            passable: true,
            texture: 1.0,
            role: None,
        })
        .collect()
}

/// A small grid.
fn grid() -> impl Strategy<Value = Grid> {
    (1u32..=32, 1u32..=32).prop_map(|(w, h)| Grid::new(w, h, 0.2).expect("valid grid"))
}

/// How a valid file is damaged.
#[derive(Debug, Clone)]
enum Damage {
    Truncate(usize),
    FlipBits(Vec<(usize, u8)>),
    Overwrite(usize, Vec<u8>),
    Append(Vec<u8>),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        any::<usize>().prop_map(Damage::Truncate),
        prop::collection::vec((any::<usize>(), 0u8..8), 1..6).prop_map(Damage::FlipBits),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(k, b)| Damage::Overwrite(k, b)),
        prop::collection::vec(any::<u8>(), 1..64).prop_map(Damage::Append),
    ]
}

fn apply(bytes: &mut Vec<u8>, d: &Damage) {
    let n = bytes.len().max(1);
    match d {
        Damage::Truncate(k) => bytes.truncate(k % n),
        Damage::FlipBits(flips) => {
            for &(k, bit) in flips {
                if let Some(b) = bytes.get_mut(k % n) {
                    *b ^= 1 << bit;
                }
            }
        }
        Damage::Overwrite(k, new) => {
            for (i, &b) in new.iter().enumerate() {
                if let Some(dst) = bytes.get_mut((k % n + i) % n) {
                    *dst = b;
                }
            }
        }
        Damage::Append(more) => bytes.extend_from_slice(more),
    }
}

/// Loads `path` with all three loaders: no panic, bounded allocations, and a sane result.
fn load_all(path: &Path, grid: &Grid) -> Result<(), TestCaseError> {
    let classes = classes();
    let msg_ok = |e: &ScenarioError| !e.to_string().trim().is_empty();
    match bounded("read_npy_f32", || read_npy_f32(path, grid))? {
        Ok(v) => {
            prop_assert_eq!(v.len(), grid.cells());
            prop_assert!(v.iter().all(|x| x.is_finite()), "a non-finite value was loaded");
        }
        Err(e) => prop_assert!(msg_ok(&e)),
    }
    match bounded("read_npy_u8", || read_npy_u8(path, grid))? {
        Ok(v) => prop_assert_eq!(v.len(), grid.cells()),
        Err(e) => prop_assert!(msg_ok(&e)),
    }
    match bounded("read_class_png", || read_class_png(path, grid, &classes))? {
        Ok(v) => {
            prop_assert_eq!(v.len(), grid.cells());
            prop_assert!(v.iter().all(|&c| (c as usize) < classes.len()), "class index out of the table");
        }
        Err(e) => prop_assert!(msg_ok(&e)),
    }
    Ok(())
}

/// An `.npy` v1 file with a hand-written header and `data` after it.
fn npy_v1(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.to_string();
    // Pad so that magic (6) + version (2) + length (2) + header is a multiple of 64.
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(data);
    out
}

/// A size refusal: the grid check, made before any data is read.
fn refused_early<T>(r: &Result<T, ScenarioError>) -> bool {
    matches!(r, Err(ScenarioError::RasterSize { .. }))
}

/// Writes an RGB PNG (image row 0 = north) with the png crate.
fn write_rgb_png(path: &Path, grid: &Grid, classes_top_first: &[u8]) {
    let cls = classes();
    let file = std::io::BufWriter::new(std::fs::File::create(path).expect("create"));
    let mut enc = png::Encoder::new(file, grid.width, grid.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().expect("header");
    let data: Vec<u8> = classes_top_first.iter().flat_map(|&k| cls[k as usize].colour).collect();
    w.write_image_data(&data).expect("data");
    w.finish().expect("finish");
}

/// Grid, f32 values (finite, any magnitude), u8 values and class indices, one per cell.
#[allow(clippy::type_complexity)]
fn grid_and_data() -> impl Strategy<Value = (Grid, Vec<f32>, Vec<u8>, Vec<u8>)> {
    grid().prop_flat_map(|g| {
        let n = g.cells();
        let finite = prop::num::f32::NORMAL | prop::num::f32::SUBNORMAL | prop::num::f32::ZERO;
        (
            Just(g),
            prop::collection::vec(finite, n),
            prop::collection::vec(any::<u8>(), n),
            prop::collection::vec(0u8..4, n),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 384, failure_persistence: None, ..ProptestConfig::default() })]

    /// Valid files round-trip exactly, then survive any damage.
    #[test]
    fn valid_files_round_trip_and_damaged_ones_never_panic(
        (grid, f, u, k) in grid_and_data(),
        damages in prop::collection::vec(damage(), 1..4),
        other in grid(),
    ) {
        let dir = TempDir::new();
        let cls = classes();
        let ids: Vec<u8> = k.iter().map(|&c| cls[c as usize].id).collect();
        let (pf, pu, pg, pc) = (dir.path("f.npy"), dir.path("u.npy"), dir.path("g.png"), dir.path("c.png"));
        write_npy_f32(&pf, &grid, &f).expect("write f32");
        write_npy_u8(&pu, &grid, &u).expect("write u8");
        write_class_png(&pg, &grid, &ids).expect("write png");
        // The RGB PNG is given top row first: grid row iy is image row height - 1 - iy.
        let w = grid.width as usize;
        let top_first: Vec<u8> = k.chunks_exact(w).rev().flatten().copied().collect();
        write_rgb_png(&pc, &grid, &top_first);
        let got_f = bounded("read_npy_f32", || read_npy_f32(&pf, &grid))?.expect("read f32");
        prop_assert!(got_f.iter().zip(&f).all(|(a, b)| a.to_bits() == b.to_bits()), "f32 round trip");
        prop_assert_eq!(bounded("read_npy_u8", || read_npy_u8(&pu, &grid))?.expect("read u8"), u.clone());
        prop_assert_eq!(bounded("png", || read_class_png(&pg, &grid, &cls))?.expect("read grey"), k.clone());
        prop_assert_eq!(bounded("png", || read_class_png(&pc, &grid, &cls))?.expect("read rgb"), k.clone());
        // Every file against every loader and a possibly different grid.
        for p in [&pf, &pu, &pg, &pc] {
            load_all(p, &grid)?;
            load_all(p, &other)?;
        }
        // Damaged copies.
        for (i, p) in [&pf, &pu, &pg, &pc].into_iter().enumerate() {
            let mut bytes = std::fs::read(p).expect("read back");
            for d in &damages {
                apply(&mut bytes, d);
            }
            let q = dir.path(&format!("damaged{i}"));
            std::fs::write(&q, &bytes).expect("write damaged");
            load_all(&q, &grid)?;
        }
    }

    /// Random bytes, with and without a valid-looking magic.
    #[test]
    fn random_bytes_never_panic(
        grid in grid(),
        prefix in prop::sample::select(vec![&b""[..], b"\x93NUMPY\x01\x00", b"\x93NUMPY\x02\x00", b"\x93NUMPY\x03\x00",
            b"\x89PNG\r\n\x1a\n", b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR"]),
        body in prop::collection::vec(any::<u8>(), 0..512),
    ) {
        let dir = TempDir::new();
        let p = dir.path("r");
        let mut bytes = prefix.to_vec();
        bytes.extend_from_slice(&body);
        std::fs::write(&p, &bytes).expect("write");
        load_all(&p, &grid)?;
    }

    /// Forged `.npy` headers: any shape, dtype and order, with too little data, and
    /// header-length fields that lie.
    #[test]
    fn forged_npy_headers_are_refused_without_reading(
        grid in grid(),
        shape in prop_oneof![
            Just(vec![1_000_000_000u64, 1_000_000_000]),
            Just(vec![u64::MAX, u64::MAX]),
            Just(vec![u64::MAX, 1]),
            prop::collection::vec(0u64..40, 0..4),
            prop::collection::vec(any::<u64>(), 2..=2),
        ],
        descr in prop::sample::select(vec!["<f4", ">f4", "|u1", "<u1", "<f8", "<i4", "|b1", "<c8", "O", "zz"]),
        fortran in any::<bool>(),
        data_len in 0usize..2048,
        fill in any::<u8>(),
    ) {
        let dir = TempDir::new();
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let shape_text = match dims.len() {
            1 => format!("({},)", dims[0]),
            _ => format!("({})", dims.join(", ")),
        };
        let header = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape_text}, }}",
            if fortran { "True" } else { "False" }
        );
        let p = dir.path("forged.npy");
        std::fs::write(&p, npy_v1(&header, &vec![fill; data_len])).expect("write");
        load_all(&p, &grid)?;
        // The shape claims are checked against the grid before any data is read.
        if shape.len() == 2 && (shape[0] != grid.height as u64 || shape[1] != grid.width as u64) {
            if descr == "<f4" || descr == ">f4" {
                let err = read_npy_f32(&p, &grid);
                let is_size = refused_early(&err);
                prop_assert!(is_size, "{:?}", err.map(|v| v.len()));
            }
            if descr == "|u1" || descr == "<u1" {
                let err = read_npy_u8(&p, &grid);
                let is_size = refused_early(&err);
                prop_assert!(is_size, "{:?}", err.map(|v| v.len()));
            }
        }
        // Version 2 and 3 headers with a 32-bit length field that claims up to 4 GiB.
        for (version, len) in [(2u8, u32::MAX), (3, u32::MAX), (2, 1 << 30), (3, 100_000)] {
            let mut bytes = b"\x93NUMPY".to_vec();
            bytes.extend_from_slice(&[version, 0]);
            bytes.extend_from_slice(&len.to_le_bytes());
            bytes.extend_from_slice(header.as_bytes());
            let q = dir.path(&format!("liar{version}-{len}.npy"));
            std::fs::write(&q, &bytes).expect("write");
            load_all(&q, &grid)?;
        }
    }
}

/// An `.npy` header that nests brackets is refused at the first bracket where a plain
/// array's header has none, whatever the depth: the parser reads the header once from left
/// to right, so even the longest header accepted (64 KiB of brackets) is refused at once.
/// The raster_npy fuzz target keeps such headers as seeds
/// (fuzz/seeds/raster_npy/regression-nested-*.npy). A plain header still loads.
#[test]
fn nested_npy_headers_are_refused_with_their_reason() {
    let dir = TempDir::new();
    let grid = Grid::new(8, 6, 1.0).expect("grid");
    let plain = "{'descr': '<f4', 'fortran_order': False, 'shape': (6, 8), }";
    let nested = format!("{}{plain}", "[".repeat(20));
    let longest = "[".repeat(65536 - 11);
    let record = "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (6, 8), }";
    let dims = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {}6, 8), }}", "(".repeat(30));
    let cases = [
        ("nested", nested.as_str(), "where it needs '{'"),
        ("longest", longest.as_str(), "where it needs '{'"),
        ("record", record, "dtype is structured"),
        ("dims", dims.as_str(), "a non-negative integer in 'shape'"),
    ];
    for (name, header, wanted) in cases {
        let p = dir.path(&format!("{name}.npy"));
        std::fs::write(&p, npy_v1(header, &[0; 192])).expect("write");
        for r in [read_npy_f32(&p, &grid).map(|_| ()), read_npy_u8(&p, &grid).map(|_| ())] {
            let m = r.expect_err("must be refused").to_string();
            assert!(m.contains(wanted), "{name}: {m}");
        }
    }
    let p = dir.path("plain.npy");
    std::fs::write(&p, npy_v1(plain, &[0; 192])).expect("write");
    assert_eq!(read_npy_f32(&p, &grid).expect("a plain header loads"), vec![0.0; 48]);
}

/// A PNG header that claims 2^31 - 1 x 2^31 - 1 pixels is refused without allocating the
/// image.
#[test]
fn huge_png_header_is_refused_before_decoding() {
    let dir = TempDir::new();
    let p = dir.path("huge.png");
    let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&0x7fff_ffffu32.to_be_bytes());
    ihdr.extend_from_slice(&0x7fff_ffffu32.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit greyscale
    bytes.extend_from_slice(&13u32.to_be_bytes());
    bytes.extend_from_slice(&ihdr);
    bytes.extend_from_slice(&crc32(&ihdr).to_be_bytes());
    // The start of an IDAT chunk, so that the decoder reaches the image data.
    let idat = b"IDAT\x78\x9c\x03\x00";
    bytes.extend_from_slice(&4u32.to_be_bytes());
    bytes.extend_from_slice(idat);
    bytes.extend_from_slice(&crc32(idat).to_be_bytes());
    std::fs::write(&p, &bytes).expect("write");
    let grid = Grid::new(4, 4, 1.0).expect("grid");
    let r = bounded("huge png", || read_class_png(&p, &grid, &classes())).expect("bounded");
    let m = r.expect_err("must be refused").to_string();
    // The png crate's own memory limits refuse it even before our size check would.
    assert!(m.contains("2147483647 x 2147483647") || m.contains("limits are exceeded"), "{m}");
}

/// CRC-32 (IEEE), for the hand-made PNG chunk.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}
