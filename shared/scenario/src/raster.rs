//! Raster import and export: terrain-class PNGs and `.npy` arrays.
//!
//! Row conventions: our arrays have row `iy`, row 0 south. A PNG's row 0 is the top of the
//! image (north), so PNG row `r` is grid row `iy = height - 1 - r`, on read and on write.
//! `.npy` arrays have shape `(height, width)`, C order, row = `iy` (row 0 south), not
//! flipped.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use npyz::WriterBuilder;
use wtm_belief::Grid;

use crate::ScenarioError;
use crate::schema::TerrainClass;

type Result<T> = std::result::Result<T, ScenarioError>;

fn size_check(path: &Path, grid: &Grid, got_width: u64, got_height: u64) -> Result<()> {
    if got_width != grid.width as u64 || got_height != grid.height as u64 {
        return Err(ScenarioError::RasterSize {
            path: path.to_path_buf(),
            got_width,
            got_height,
            width: grid.width,
            height: grid.height,
        });
    }
    Ok(())
}

/// Reads a terrain-class PNG and returns, per cell (index `iy * width + ix`), the index of
/// its class in `classes`.
///
/// Accepted: 8-bit (or 1/2/4-bit) greyscale or indexed images, whose pixel value (the
/// palette index for indexed images) is a class `id`; 8-bit RGB images, whose colour must
/// equal a class `colour`; 8-bit RGBA images likewise, with every pixel opaque. The image
/// must be exactly `grid.width x grid.height`. Row 0 of the image is the north edge.
pub fn read_class_png(path: &Path, grid: &Grid, classes: &[TerrainClass]) -> Result<Vec<u8>> {
    let file = File::open(path).map_err(|e| ScenarioError::io(path, e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader =
        decoder.read_info().map_err(|e| ScenarioError::format(path, format!("not a readable PNG: {e}")))?;
    let (width, height, colour, depth) = {
        let info = reader.info();
        (info.width, info.height, info.color_type, info.bit_depth)
    };
    size_check(path, grid, width as u64, height as u64)?;
    use png::{BitDepth, ColorType};
    enum Mode {
        Id(u8),
        Rgb(usize),
    }
    let mode = match (colour, depth) {
        (_, BitDepth::Sixteen) => {
            return Err(ScenarioError::format(
                path,
                "16-bit PNGs are not supported: save the class raster as 8-bit greyscale, indexed or RGB",
            ));
        }
        (ColorType::Grayscale | ColorType::Indexed, d) => Mode::Id(d as u8),
        (ColorType::Rgb, BitDepth::Eight) => Mode::Rgb(3),
        (ColorType::Rgba, BitDepth::Eight) => Mode::Rgb(4),
        (c, d) => {
            return Err(ScenarioError::format(
                path,
                format!(
                    "colour type {c:?} at {} bits is not supported: use 8-bit greyscale/indexed (value = class id) or RGB (colour = class colour)",
                    d as u8
                ),
            ));
        }
    };
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| ScenarioError::format(path, "image too large for this machine"))?;
    let mut buf = vec![0u8; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| ScenarioError::format(path, format!("cannot decode PNG: {e}")))?;
    let line = frame.line_size;

    let mut by_id = [None::<u8>; 256];
    let mut by_colour = HashMap::new();
    for (k, c) in classes.iter().enumerate().take(255) {
        by_id[c.id as usize] = Some(k as u8);
        by_colour.insert(c.colour, k as u8);
    }
    let (w, h) = (width as usize, height as usize);
    let mut out = vec![0u8; w * h];
    for r in 0..h {
        let row = buf.get(r * line..(r + 1) * line).unwrap_or(&[]);
        let iy = h - 1 - r;
        for x in 0..w {
            let bad = |value: String, problem: &str| ScenarioError::RasterValue {
                path: path.to_path_buf(),
                position: format!("pixel (x {x}, y {r})"),
                ix: x as u32,
                iy: iy as u32,
                value,
                problem: problem.into(),
            };
            let class = match mode {
                Mode::Id(bits) => {
                    let bits = bits as usize;
                    let bit = x * bits;
                    let byte = row.get(bit / 8).copied().unwrap_or(0);
                    let shift = 8 - bits - bit % 8;
                    let v = (byte >> shift) & ((1u16 << bits) - 1) as u8;
                    by_id[v as usize]
                        .ok_or_else(|| bad(v.to_string(), "is not the id of any [[terrain.classes]] entry"))?
                }
                Mode::Rgb(stride) => {
                    let px = row.get(x * stride..x * stride + stride).unwrap_or(&[0, 0, 0, 0]);
                    let rgb = [px[0], px[1], px[2]];
                    let hex = format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2]);
                    if stride == 4 && px[3] != 255 {
                        return Err(bad(
                            format!("{hex} alpha {}", px[3]),
                            "is not opaque (alpha must be 255)",
                        ));
                    }
                    *by_colour
                        .get(&rgb)
                        .ok_or_else(|| bad(hex, "is not the colour of any [[terrain.classes]] entry"))?
                }
            };
            out[iy * w + x] = class;
        }
    }
    Ok(out)
}

/// Writes `values` (one per cell, index `iy * width + ix`) as an 8-bit greyscale PNG,
/// north up (image row 0 = grid row `height - 1`): e.g. a class raster of class ids that
/// [`read_class_png`] reads back.
pub fn write_class_png(path: &Path, grid: &Grid, values: &[u8]) -> Result<()> {
    if values.len() != grid.cells() {
        return Err(ScenarioError::WrongLength {
            path: path.to_path_buf(),
            got: values.len(),
            expected: grid.cells(),
        });
    }
    let file = File::create(path).map_err(|e| ScenarioError::io(path, e))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), grid.width, grid.height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let encode_err = |e: png::EncodingError| ScenarioError::format(path, format!("cannot write PNG: {e}"));
    let mut writer = enc.write_header().map_err(encode_err)?;
    let w = grid.width as usize;
    let mut flipped = Vec::with_capacity(values.len());
    for row in values.chunks_exact(w).rev() {
        flipped.extend_from_slice(row);
    }
    writer.write_image_data(&flipped).map_err(encode_err)?;
    writer.finish().map_err(encode_err)
}

/// Longest `.npy` header accepted, bytes (NumPy itself refuses more than 10 000 by default).
const MAX_NPY_HEADER: u64 = 1 << 16;

/// Deepest nesting of brackets (`[`, `(`, `{`) accepted in an `.npy` header: a plain array's
/// header nests 2 deep (`{'shape': (h, w)}`); only structured dtypes, which no raster has,
/// nest deeper.
const MAX_NPY_HEADER_DEPTH: usize = 2;

/// Checks the claims of an `.npy` header that npyz trusts, then rewinds the file.
///
/// npyz allocates as many bytes as the header-length field says before reading them (a
/// 4 GiB claim in a 100-byte file allocates 4 GiB), and multiplies the shape without an
/// overflow check (a header with shape `(2^63, 4)` panics in debug builds and wraps in
/// release). So: the header must fit in the file and in [`MAX_NPY_HEADER`], and the
/// product of every integer written in it (shape and sub-array dimensions among them) must
/// fit in 64 bits; a valid raster's header, at most `4 x (u32::MAX cells)`, always does.
/// Checked by tests/prop_raster.rs. And the header may nest brackets at most
/// [`MAX_NPY_HEADER_DEPTH`] deep: npyz's header parser (py_literal, a PEG grammar) parses
/// a bracket's contents again for each alternative that fails, so its time doubles or
/// quadruples per level (a short header with a dozen nested `[` takes seconds, a few more
/// levels days; `{` grows faster still; the raster_npy fuzz target exercises this).
/// Anything else about the format is left to npyz.
fn precheck_npy_header(path: &Path, file: &mut File) -> Result<()> {
    use std::io::{Read, Seek};
    let io = |e| ScenarioError::io(path, e);
    let file_len = file.metadata().map_err(io)?.len();
    let mut pre = Vec::with_capacity(12);
    file.by_ref().take(12).read_to_end(&mut pre).map_err(io)?;
    let claimed = match (pre.get(..6), pre.get(6), pre.get(8..12)) {
        (Some(b"\x93NUMPY"), Some(1), _) => {
            pre.get(8..10).map(|l| (u16::from_le_bytes([l[0], l[1]]) as u64, 10))
        }
        (Some(b"\x93NUMPY"), Some(2 | 3), Some(l)) => {
            Some((u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as u64, 12))
        }
        _ => None,
    };
    if let Some((header_len, start)) = claimed {
        if header_len > MAX_NPY_HEADER || start + header_len > file_len {
            return Err(ScenarioError::format(
                path,
                format!(
                    "not a readable .npy file: the header claims {header_len} bytes, the file has {file_len} (at most {MAX_NPY_HEADER} accepted)"
                ),
            ));
        }
        file.seek(std::io::SeekFrom::Start(start)).map_err(io)?;
        let mut header = Vec::with_capacity(header_len as usize);
        file.by_ref().take(header_len).read_to_end(&mut header).map_err(io)?;
        let mut depth = 0usize;
        for &b in &header {
            match b {
                b'[' | b'(' | b'{' => depth += 1,
                b']' | b')' | b'}' => depth = depth.saturating_sub(1),
                _ => {}
            }
            if depth > MAX_NPY_HEADER_DEPTH {
                return Err(ScenarioError::format(
                    path,
                    format!(
                        "not a readable .npy file: the header nests brackets more than {MAX_NPY_HEADER_DEPTH} deep (a plain float32 or uint8 array's header nests 2; structured dtypes are not supported)"
                    ),
                ));
            }
        }
        let mut product = 1u64;
        for digits in header.split(|b| !b.is_ascii_digit()).filter(|d| !d.is_empty()) {
            let value = std::str::from_utf8(digits).ok().and_then(|d| d.parse::<u64>().ok());
            product = match value {
                Some(0) => product,
                Some(v) => product.checked_mul(v).unwrap_or(0),
                None => 0,
            };
            if product == 0 {
                return Err(ScenarioError::format(
                    path,
                    "not a readable .npy file: the header's shape overflows 64 bits",
                ));
            }
        }
    }
    file.rewind().map_err(io)
}

/// Opens an `.npy` file and checks its dtype (one of `dtypes`), shape `(height, width)` and
/// C order.
fn open_npy(path: &Path, grid: &Grid, dtypes: &[&str], hint: &str) -> Result<npyz::NpyFile<BufReader<File>>> {
    let mut file = File::open(path).map_err(|e| ScenarioError::io(path, e))?;
    precheck_npy_header(path, &mut file)?;
    let npy = npyz::NpyFile::new(BufReader::new(file))
        .map_err(|e| ScenarioError::format(path, format!("not a readable .npy file: {e}")))?;
    let dtype = match npy.dtype() {
        npyz::DType::Plain(ts) => ts.to_string(),
        other => other.descr(),
    };
    if !dtypes.contains(&dtype.as_str()) {
        return Err(ScenarioError::format(
            path,
            format!("dtype is '{dtype}', expected {} ({hint})", dtypes.join(" or ")),
        ));
    }
    let shape = npy.shape().to_vec();
    if shape.len() != 2 {
        return Err(ScenarioError::format(
            path,
            format!(
                "shape is {shape:?}, expected 2 dimensions (height, width) = ({}, {})",
                grid.height, grid.width
            ),
        ));
    }
    size_check(path, grid, shape[1], shape[0])?;
    if npy.order() == npyz::Order::Fortran && grid.width > 1 && grid.height > 1 {
        return Err(ScenarioError::format(
            path,
            "array is in Fortran order; save a C-ordered array (np.ascontiguousarray) with row = iy (row 0 south)",
        ));
    }
    Ok(npy)
}

fn read_all<T: npyz::Deserialize>(
    path: &Path,
    grid: &Grid,
    npy: npyz::NpyFile<BufReader<File>>,
) -> Result<Vec<T>> {
    let n = grid.cells();
    let reader =
        npy.data::<T>().map_err(|e| ScenarioError::format(path, format!("cannot read data: {e}")))?;
    let mut out = Vec::with_capacity(n);
    for (k, v) in reader.enumerate().take(n) {
        out.push(v.map_err(|e| {
            ScenarioError::format(path, format!("data ends or is unreadable at value {k} of {n}: {e}"))
        })?);
    }
    if out.len() != n {
        return Err(ScenarioError::format(path, format!("data ends after {} of {n} values", out.len())));
    }
    Ok(out)
}

/// Reads an `f32` raster of shape `(height, width)`, C order, row = `iy` (row 0 south).
/// Every value must be finite; an error names the `[row, col]` and the value.
pub fn read_npy_f32(path: &Path, grid: &Grid) -> Result<Vec<f32>> {
    let npy = open_npy(path, grid, &["<f4", ">f4"], "float32: save with arr.astype(np.float32)")?;
    let data: Vec<f32> = read_all(path, grid, npy)?;
    check_values(path, grid, &data, |v| (!v.is_finite()).then_some("is not finite"))?;
    Ok(data)
}

/// Reads a `u8` raster of shape `(height, width)`, C order, row = `iy` (row 0 south).
pub fn read_npy_u8(path: &Path, grid: &Grid) -> Result<Vec<u8>> {
    let npy = open_npy(path, grid, &["|u1", "<u1", ">u1"], "uint8: save with arr.astype(np.uint8)")?;
    read_all(path, grid, npy)
}

/// Returns the first value `problem` objects to, as a [`ScenarioError::RasterValue`].
pub(crate) fn check_values<T: Copy + std::fmt::Display>(
    path: &Path,
    grid: &Grid,
    data: &[T],
    problem: impl Fn(T) -> Option<&'static str>,
) -> Result<()> {
    for (i, &v) in data.iter().enumerate() {
        if let Some(p) = problem(v) {
            let (ix, iy) = grid.coords(i as u32);
            return Err(ScenarioError::RasterValue {
                path: path.to_path_buf(),
                position: format!("[{iy}, {ix}]"),
                ix,
                iy,
                value: v.to_string(),
                problem: p.into(),
            });
        }
    }
    Ok(())
}

fn write_npy<T: npyz::Serialize + npyz::AutoSerialize + Copy>(
    path: &Path,
    grid: &Grid,
    data: &[T],
) -> Result<()> {
    if data.len() != grid.cells() {
        return Err(ScenarioError::WrongLength {
            path: path.to_path_buf(),
            got: data.len(),
            expected: grid.cells(),
        });
    }
    let io = |e| ScenarioError::io(path, e);
    let file = File::create(path).map_err(io)?;
    let mut writer = npyz::WriteOptions::<T>::new()
        .default_dtype()
        .shape(&[grid.height as u64, grid.width as u64])
        .writer(BufWriter::new(file))
        .begin_nd()
        .map_err(io)?;
    writer.extend(data.iter().copied()).map_err(io)?;
    writer.finish().map_err(io)
}

/// Writes an `f32` raster as `.npy`: dtype `<f4`, shape `(height, width)`, C order,
/// row = `iy` (row 0 south; `np.flipud` shows it north-up).
pub fn write_npy_f32(path: &Path, grid: &Grid, data: &[f32]) -> Result<()> {
    write_npy(path, grid, data)
}

/// Writes a `u8` raster as `.npy`: dtype `|u1`, shape `(height, width)`, C order,
/// row = `iy` (row 0 south).
pub fn write_npy_u8(path: &Path, grid: &Grid, data: &[u8]) -> Result<()> {
    write_npy(path, grid, data)
}
