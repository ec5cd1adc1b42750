//! Raster import and export: terrain-class PNGs and `.npy` arrays.
//!
//! Row conventions: our arrays have row `iy`, row 0 south. A PNG's row 0 is the top of the
//! image (north), so PNG row `r` is grid row `iy = height - 1 - r`, on read and on write.
//! `.npy` arrays have shape `(height, width)`, C order, row = `iy` (row 0 south), not
//! flipped.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Read, Seek, Write};
use std::path::Path;

use wtm_belief::Grid;

use crate::ScenarioError;
use crate::npy;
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
    read_class_png_from(open_file(path)?, path, grid, classes)
}

/// [`read_class_png`] of a file's bytes from `reader`; `path` names it in errors.
pub fn read_class_png_from(
    reader: impl BufRead + Seek,
    path: &Path,
    grid: &Grid,
    classes: &[TerrainClass],
) -> Result<Vec<u8>> {
    let mut decoder = png::Decoder::new(reader);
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

/// Reads an `.npy` header from `reader` and checks its dtype (one of `dtypes`), shape
/// `(height, width)` and C order, leaving `reader` at the data, and returns the dtype.
/// `path` names the file in errors.
fn open_npy(path: &Path, reader: &mut impl Read, grid: &Grid, dtypes: &[&str], hint: &str) -> Result<String> {
    let header = npy::read_header(reader)
        .map_err(|e| ScenarioError::format(path, format!("not a readable .npy file: {e}")))?;
    if !dtypes.contains(&header.descr.as_str()) {
        return Err(ScenarioError::format(
            path,
            format!("dtype is '{}', expected {} ({hint})", header.descr, dtypes.join(" or ")),
        ));
    }
    let shape = header.shape;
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
    // A Fortran-ordered array with one row or one column holds its values in C order too.
    if header.fortran_order && grid.width > 1 && grid.height > 1 {
        return Err(ScenarioError::format(
            path,
            "array is in Fortran order; save a C-ordered array (np.ascontiguousarray) with row = iy (row 0 south)",
        ));
    }
    Ok(header.descr)
}

/// Reads the grid's `width x height` values of `size` bytes each: as many bytes as the grid
/// needs, whatever the file holds.
fn read_data(path: &Path, reader: &mut impl Read, grid: &Grid, size: usize) -> Result<Vec<u8>> {
    let n = grid.cells();
    let mut bytes = Vec::with_capacity(n * size);
    reader
        .take((n * size) as u64)
        .read_to_end(&mut bytes)
        .map_err(|e| ScenarioError::format(path, format!("cannot read data: {e}")))?;
    if bytes.len() != n * size {
        return Err(ScenarioError::format(
            path,
            format!("data ends after {} of {n} values", bytes.len() / size),
        ));
    }
    Ok(bytes)
}

fn open_file(path: &Path) -> Result<BufReader<File>> {
    Ok(BufReader::new(File::open(path).map_err(|e| ScenarioError::io(path, e))?))
}

/// Reads an `f32` raster of shape `(height, width)`, C order, row = `iy` (row 0 south).
/// Every value must be finite; an error names the `[row, col]` and the value.
pub fn read_npy_f32(path: &Path, grid: &Grid) -> Result<Vec<f32>> {
    read_npy_f32_from(&mut open_file(path)?, path, grid)
}

/// [`read_npy_f32`] of a file's bytes from `reader`; `path` names it in errors.
pub fn read_npy_f32_from(reader: &mut impl Read, path: &Path, grid: &Grid) -> Result<Vec<f32>> {
    let descr = open_npy(path, reader, grid, &["<f4", ">f4"], "float32: save with arr.astype(np.float32)")?;
    let decode = if descr.starts_with('>') { f32::from_be_bytes } else { f32::from_le_bytes };
    let data: Vec<f32> =
        read_data(path, reader, grid, 4)?.chunks_exact(4).map(|b| decode([b[0], b[1], b[2], b[3]])).collect();
    check_values(path, grid, &data, |v| (!v.is_finite()).then_some("is not finite"))?;
    Ok(data)
}

/// Reads a `u8` raster of shape `(height, width)`, C order, row = `iy` (row 0 south).
pub fn read_npy_u8(path: &Path, grid: &Grid) -> Result<Vec<u8>> {
    read_npy_u8_from(&mut open_file(path)?, path, grid)
}

/// [`read_npy_u8`] of a file's bytes from `reader`; `path` names it in errors.
pub fn read_npy_u8_from(reader: &mut impl Read, path: &Path, grid: &Grid) -> Result<Vec<u8>> {
    open_npy(path, reader, grid, &["|u1", "<u1", ">u1"], "uint8: save with arr.astype(np.uint8)")?;
    read_data(path, reader, grid, 1)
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

/// Writes the grid's `values`, each as `encode` gives its bytes in dtype `descr`, as a
/// `(height, width)` `.npy` file.
fn write_npy<T: Copy, const SIZE: usize>(
    path: &Path,
    grid: &Grid,
    values: &[T],
    descr: &str,
    encode: impl Fn(T) -> [u8; SIZE],
) -> Result<()> {
    if values.len() != grid.cells() {
        return Err(ScenarioError::WrongLength {
            path: path.to_path_buf(),
            got: values.len(),
            expected: grid.cells(),
        });
    }
    let io = |e| ScenarioError::io(path, e);
    let mut out = BufWriter::new(File::create(path).map_err(io)?);
    npy::write_header(&mut out, descr, &[grid.height as u64, grid.width as u64]).map_err(io)?;
    for &v in values {
        out.write_all(&encode(v)).map_err(io)?;
    }
    out.flush().map_err(io)
}

/// Writes an `f32` raster as `.npy`: dtype `<f4`, shape `(height, width)`, C order,
/// row = `iy` (row 0 south; `np.flipud` shows it north-up).
pub fn write_npy_f32(path: &Path, grid: &Grid, data: &[f32]) -> Result<()> {
    write_npy(path, grid, data, "<f4", f32::to_le_bytes)
}

/// Writes a `u8` raster as `.npy`: dtype `|u1`, shape `(height, width)`, C order,
/// row = `iy` (row 0 south).
pub fn write_npy_u8(path: &Path, grid: &Grid, data: &[u8]) -> Result<()> {
    write_npy(path, grid, data, "|u1", |b| [b])
}
