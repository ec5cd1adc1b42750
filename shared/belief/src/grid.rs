//! The regular grid: size, resolution and the cell <-> metre conventions of docs/model.md.

use serde::{Deserialize, Serialize};

/// A `width x height` grid of square cells of `resolution_m` metres, origin at the
/// south-west corner of the map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Cells along x (east).
    pub width: u32,
    /// Cells along y (north).
    pub height: u32,
    /// Side of one cell, metres.
    pub resolution_m: f64,
}

/// Why a grid or a position was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// Zero width or height.
    #[error("grid must have at least one cell in each direction (got {width} x {height})")]
    Empty {
        /// Width given.
        width: u32,
        /// Height given.
        height: u32,
    },
    /// More cells than a `u32` index can address.
    #[error("grid {width} x {height} has more cells than a 32-bit index can address")]
    TooLarge {
        /// Width given.
        width: u32,
        /// Height given.
        height: u32,
    },
    /// Resolution not positive and finite.
    #[error("grid resolution {0} m must be positive and finite")]
    BadResolution(f64),
    /// A position outside the map.
    #[error("position ({x} m, {y} m) is outside the {w} m x {h} m map")]
    OutOfMap {
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// Map width, metres.
        w: f64,
        /// Map height, metres.
        h: f64,
    },
}

impl Grid {
    /// A validated grid.
    pub fn new(width: u32, height: u32, resolution_m: f64) -> Result<Self, GridError> {
        if width == 0 || height == 0 {
            return Err(GridError::Empty { width, height });
        }
        if (width as u64) * (height as u64) > u32::MAX as u64 {
            return Err(GridError::TooLarge { width, height });
        }
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(GridError::BadResolution(resolution_m));
        }
        Ok(Self { width, height, resolution_m })
    }

    /// Number of cells.
    #[inline]
    pub fn cells(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Index of cell `(ix, iy)`: `iy * width + ix`.
    #[inline]
    pub fn index(&self, ix: u32, iy: u32) -> u32 {
        iy * self.width + ix
    }

    /// `(ix, iy)` of an index.
    #[inline]
    pub fn coords(&self, index: u32) -> (u32, u32) {
        (index % self.width, index / self.width)
    }

    /// Centre of cell `(ix, iy)` in metres: `((ix + 0.5) res, (iy + 0.5) res)`.
    #[inline]
    pub fn centre(&self, ix: u32, iy: u32) -> (f64, f64) {
        let r = self.resolution_m;
        ((ix as f64 + 0.5) * r, (iy as f64 + 0.5) * r)
    }

    /// Centre of the cell with this index, metres.
    #[inline]
    pub fn centre_of(&self, index: u32) -> (f64, f64) {
        let (ix, iy) = self.coords(index);
        self.centre(ix, iy)
    }

    /// Map extent in metres `(width, height)`.
    pub fn extent_m(&self) -> (f64, f64) {
        let r = self.resolution_m;
        (self.width as f64 * r, self.height as f64 * r)
    }

    /// The cell that contains a position in metres (docs/model.md: a position belongs to the cell
    /// that contains it; the north and east map edges belong to the last row and column).
    pub fn cell_at(&self, x: f64, y: f64) -> Result<(u32, u32), GridError> {
        let (w, h) = self.extent_m();
        if !(x.is_finite() && y.is_finite() && (0.0..=w).contains(&x) && (0.0..=h).contains(&y)) {
            return Err(GridError::OutOfMap { x, y, w, h });
        }
        let r = self.resolution_m;
        // A point on a cell boundary (up to rounding of `x / r`) belongs to the cell to its
        // north-east, so (20 m, 20 m) at 0.2 m is cell (100, 100) whatever the rounding.
        let floor = |q: f64| {
            let nearest = q.round();
            if (q - nearest).abs() < 1e-9 { nearest } else { q.floor() }
        };
        let ix = (floor(x / r) as u32).min(self.width - 1);
        let iy = (floor(y / r) as u32).min(self.height - 1);
        Ok((ix, iy))
    }

    /// Index of the cell containing a position in metres.
    pub fn index_at(&self, x: f64, y: f64) -> Result<u32, GridError> {
        let (ix, iy) = self.cell_at(x, y)?;
        Ok(self.index(ix, iy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conventions() {
        let g = Grid::new(800, 800, 0.2).expect("valid");
        assert_eq!(g.cells(), 640_000);
        assert_eq!(g.index(3, 2), 2 * 800 + 3);
        assert_eq!(g.coords(g.index(3, 2)), (3, 2));
        let (x, y) = g.centre(0, 0);
        assert!((x - 0.1).abs() < 1e-9 && (y - 0.1).abs() < 1e-9);
        assert_eq!(g.cell_at(20.0, 20.0), Ok((100, 100)));
        assert_eq!(g.cell_at(160.0, 160.0), Ok((799, 799)));
        assert!(g.cell_at(-0.01, 5.0).is_err());
        assert!(g.cell_at(f64::NAN, 5.0).is_err());
        assert!(Grid::new(0, 5, 1.0).is_err());
        assert!(Grid::new(5, 5, -1.0).is_err());
        assert!(Grid::new(70_000, 70_000, 1.0).is_err());
    }
}
