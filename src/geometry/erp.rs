//! ERP (equirectangular) pixel ↔ direction, METHOD.md §1.

use glam::Vec3;
use std::f64::consts::PI;

use super::GeometryError;

/// Smallest accepted ERP height (width 16): six faces of at least 4 pixels.
pub const MIN_ERP_HEIGHT: usize = 8;
/// Largest accepted ERP height (width 16384): beyond this a browser tab runs out of memory.
pub const MAX_ERP_HEIGHT: usize = 8192;

/// A validated ERP size: W = 2H within [`MIN_ERP_HEIGHT`, `MAX_ERP_HEIGHT`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ErpGrid {
    width: usize,
    height: usize,
}

impl ErpGrid {
    /// Checks that `width × height` is a usable equirectangular size.
    pub fn new(width: usize, height: usize) -> Result<Self, GeometryError> {
        if width != 2 * height {
            return Err(GeometryError::NotTwoToOne { width, height });
        }
        if height < MIN_ERP_HEIGHT {
            return Err(GeometryError::TooSmall { width, height });
        }
        if height > MAX_ERP_HEIGHT {
            return Err(GeometryError::TooLarge { width, height });
        }
        Ok(Self { width, height })
    }

    /// The ERP grid of a given width (height = width / 2).
    pub fn from_width(width: usize) -> Result<Self, GeometryError> {
        if width % 2 != 0 {
            return Err(GeometryError::NotTwoToOne { width, height: width / 2 });
        }
        Self::new(width, width / 2)
    }

    /// Width W in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height H in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of pixels W·H.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Always false: a valid grid has pixels (kept for clippy's `len_without_is_empty`).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The default cube face size W/4 (90° faces at about the ERP's angular resolution).
    pub fn default_face_size(&self) -> usize {
        self.width / 4
    }

    /// Unit ray through the centre of ERP pixel (u, v).
    #[inline]
    pub fn dir_from_pixel(&self, u: usize, v: usize) -> Vec3 {
        dir_from_erp_xy(u as f64 + 0.5, v as f64 + 0.5, self.width, self.height)
    }

    /// The unit rays of every pixel, row-major.
    pub fn dirs(&self) -> Vec<Vec3> {
        let rays = self.rays();
        let w = self.width;
        crate::par::map_range(self.len(), |k| rays.dir(k % w, k / w))
    }

    /// The sines and cosines of every column's longitude and every row's latitude, so that a
    /// pass over all pixels takes W + H `sin_cos` instead of W·H: [`ErpRays::dir`] is
    /// [`ErpGrid::dir_from_pixel`], the same bits.
    pub fn rays(&self) -> ErpRays {
        let theta = |u: usize| (u as f64 + 0.5) / self.width as f64 * 2.0 * PI - PI;
        let phi = |v: usize| PI / 2.0 - (v as f64 + 0.5) / self.height as f64 * PI;
        ErpRays {
            width: self.width,
            height: self.height,
            columns: (0..self.width).map(|u| theta(u).sin_cos()).collect(),
            rows: (0..self.height).map(|v| phi(v).sin_cos()).collect(),
        }
    }
}

/// Per-column (sin θ, cos θ) and per-row (sin φ, cos φ) of an [`ErpGrid`] ([`ErpGrid::rays`]).
#[derive(Clone, Debug)]
pub struct ErpRays {
    width: usize,
    height: usize,
    columns: Vec<(f64, f64)>,
    rows: Vec<(f64, f64)>,
}

impl ErpRays {
    /// Unit ray through the centre of pixel (u, v): [`ErpGrid::dir_from_pixel`]'s value.
    #[inline]
    pub fn dir(&self, u: usize, v: usize) -> Vec3 {
        let ((st, ct), (sp, cp)) = (self.columns[u], self.rows[v]);
        Vec3::new((st * cp) as f32, sp as f32, (ct * cp) as f32)
    }

    /// The grid's width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The grid's height.
    pub fn height(&self) -> usize {
        self.height
    }
}

/// Unit ray at continuous ERP image coordinates (x, y); pixel (u, v) has its centre at
/// (u + 0.5, v + 0.5). Computed in f64 so that round trips are exact to f32 precision.
#[inline]
pub fn dir_from_erp_xy(x: f64, y: f64, width: usize, height: usize) -> Vec3 {
    let theta = x / width as f64 * 2.0 * PI - PI;
    let phi = PI / 2.0 - y / height as f64 * PI;
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    Vec3::new((st * cp) as f32, sp as f32, (ct * cp) as f32)
}

/// Continuous ERP image coordinates (x in [0, W), y in [0, H]) of a direction (need not be unit).
#[inline]
pub fn erp_xy_from_dir(dir: Vec3, width: usize, height: usize) -> (f64, f64) {
    let (dx, dy, dz) = (dir.x as f64, dir.y as f64, dir.z as f64);
    let theta = dx.atan2(dz); // (−π, π]
    let phi = dy.atan2((dx * dx + dz * dz).sqrt()); // [−π/2, π/2]
    let mut x = (theta + PI) / (2.0 * PI) * width as f64;
    if x >= width as f64 {
        x -= width as f64;
    }
    let y = (PI / 2.0 - phi) / PI * height as f64;
    (x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_column_looks_forward_and_right_is_plus_x() {
        let g = ErpGrid::new(64, 32).unwrap();
        // x = W/2 is θ = 0, the boundary between columns 31 and 32.
        let d = dir_from_erp_xy(32.0, 16.0, 64, 32);
        assert!((d - Vec3::Z).length() < 1e-6, "{d}");
        let right = g.dir_from_pixel(48, 16);
        assert!(right.x > 0.99, "3/4 of the width looks toward +x: {right}");
        let top = g.dir_from_pixel(10, 0);
        assert!(top.y > 0.99, "row 0 looks up: {top}");
    }

    #[test]
    fn the_ray_table_gives_dir_from_pixel_bit_for_bit() {
        for (w, h) in [(16, 8), (1024, 512), (1092, 546), (2018, 1009)] {
            let g = ErpGrid::new(w, h).unwrap();
            let rays = g.rays();
            assert_eq!((rays.width(), rays.height()), (w, h));
            for v in 0..h {
                for u in 0..w {
                    let (a, b) = (rays.dir(u, v), g.dir_from_pixel(u, v));
                    assert_eq!(a.to_array().map(f32::to_bits), b.to_array().map(f32::to_bits), "{w}×{h} ({u}, {v})");
                }
            }
            assert_eq!(g.dirs().len(), w * h);
        }
    }

    #[test]
    fn rejects_bad_sizes() {
        assert_eq!(ErpGrid::new(100, 40), Err(GeometryError::NotTwoToOne { width: 100, height: 40 }));
        assert_eq!(ErpGrid::new(8, 4), Err(GeometryError::TooSmall { width: 8, height: 4 }));
        assert!(matches!(ErpGrid::new(40000, 20000), Err(GeometryError::TooLarge { .. })));
        assert!(ErpGrid::from_width(17).is_err());
        let msg = ErpGrid::new(100, 40).unwrap_err().to_string();
        assert!(msg.contains("100×40") && msg.contains("twice as wide"), "{msg}");
    }
}
