//! A plain row-major image of any pixel type (colour `[f32; 3]`, depth `f32`, normals `Vec3`, …).

use super::GeometryError;

/// Row-major image: pixel (x, y) is `pixels[y * width + x]`, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` pixels, row-major.
    pub pixels: Vec<T>,
}

impl<T: Clone> Image<T> {
    /// An image filled with one value.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Self { width, height, pixels: vec![value; width * height] }
    }
}

impl<T: Copy> Image<T> {
    /// The panorama turned about the vertical by `shift` columns: column u of the result is
    /// column (u + shift) mod W of `self` (a yaw of shift · 360°/W).
    pub fn roll_columns(&self, shift: usize) -> Self {
        let w = self.width.max(1);
        Image::from_fn(self.width, self.height, |u, v| *self.at((u + shift) % w, v))
    }
}

impl<T> Image<T> {
    /// Wraps a buffer, checking that it holds exactly `width * height` pixels.
    pub fn from_vec(what: &'static str, width: usize, height: usize, pixels: Vec<T>) -> Result<Self, GeometryError> {
        let expected = width * height;
        if pixels.len() != expected {
            return Err(GeometryError::BufferSize { what, len: pixels.len(), width, height, expected });
        }
        Ok(Self { width, height, pixels })
    }

    /// An image whose pixel (x, y) is `f(x, y)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut pixels = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                pixels.push(f(x, y));
            }
        }
        Self { width, height, pixels }
    }

    /// [`Image::from_fn`] with the pixels computed in parallel (`crate::par`; serially in the
    /// plain wasm build): the same image, as `f` sees one pixel at a time.
    pub fn from_fn_par(width: usize, height: usize, f: impl Fn(usize, usize) -> T + Sync + Send) -> Self
    where
        T: Send,
    {
        let pixels = crate::par::map_range(width * height, |k| f(k % width, k / width));
        Self { width, height, pixels }
    }

    /// The pixel at (x, y). Panics when out of range, like slice indexing.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> &T {
        &self.pixels[y * self.width + x]
    }

    /// A new image with `f` applied to every pixel.
    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> Image<U> {
        Image { width: self.width, height: self.height, pixels: self.pixels.iter().map(f).collect() }
    }
}
