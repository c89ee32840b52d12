//! Exact ERP and cubemap geometry of RPG360 (METHOD.md §1). Pure: std + glam only.
//!
//! # Conventions (stated once here, and atop every shader)
//! - World frame: y up, z forward (the centre column of the ERP image), x to the right of z. As seen
//!   by a viewer this frame is left-handed; exporters convert with `(x, y, z) → (x, y, −z)`.
//! - ERP image H×W with W = 2H. The centre of pixel (u, v) has longitude
//!   θ = (u + 0.5)/W·2π − π and latitude φ = π/2 − (v + 0.5)/H·π (row 0 is up). Its unit ray is
//!   S = (sin θ cos φ, sin φ, cos θ cos φ). Columns wrap (u ≡ u mod W); rows do not.
//!   "ERP xy" below means continuous image coordinates in which pixel (u, v) covers
//!   [u, u+1)×[v, v+1), so its centre is (u + 0.5, v + 0.5).
//! - Cubemap: six 90° pinhole faces of F×F pixels in the order of [`Face::ALL`]; each face's
//!   rotation R_c = `world_from_cam` has columns (image right, image down, forward) in world
//!   coordinates (det R_c = −1, expected). K = [[F/2, 0, F/2], [0, F/2, F/2], [0, 0, 1]]; face pixel
//!   (i, j) has its centre at (i + 0.5, j + 0.5). A ray belongs to the face of its
//!   largest-magnitude component.
//! - Depth: a perspective model gives z-depth along the face's forward axis; ERP depth is radial
//!   distance, `radial = ρ · z` with ρ = ‖K⁻¹ (i + 0.5, j + 0.5, 1)ᵀ‖ at the face pixel used.
//!   Normals rotate with R_c into the world frame and point toward the camera (n · S < 0).

mod cubemap;
mod erp;
mod image;
mod resample;
pub mod scale;
mod views;

pub use cubemap::{CubeFace, Face};
pub use erp::{dir_from_erp_xy, erp_xy_from_dir, ErpGrid, ErpRays, MAX_ERP_HEIGHT, MIN_ERP_HEIGHT};
pub use image::Image;
pub use resample::{
    erp_from_faces_colour, face_size_of, faces_from_erp_colour, faces_from_erp_colour_in_view, faces_from_erp_depth,
    faces_from_erp_depth_in_view, ErpFaceMap, FaceSet, MergedFaces,
};
pub use views::{CubeView, MAX_VIEWS, SECOND_VIEW_YAW_DEG, THIRD_VIEW_PITCH_DEG};

/// Errors of the geometry module: sizes that the ERP or cubemap conventions cannot accept.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum GeometryError {
    /// The panorama is not equirectangular (W = 2H).
    #[error("the panorama is {width}×{height} pixels, but an equirectangular panorama must be exactly twice as wide as it is high (e.g. 2048×1024)")]
    NotTwoToOne { width: usize, height: usize },
    /// Too small to be useful (and to have six faces of at least a few pixels).
    #[error("the panorama is {width}×{height} pixels; the smallest accepted is {min_w}×{min_h}", min_w = 2 * MIN_ERP_HEIGHT, min_h = MIN_ERP_HEIGHT)]
    TooSmall { width: usize, height: usize },
    /// Too large for the memory a browser tab can give.
    #[error("the panorama is {width}×{height} pixels; the largest accepted is {max_w}×{max_h}", max_w = 2 * MAX_ERP_HEIGHT, max_h = MAX_ERP_HEIGHT)]
    TooLarge { width: usize, height: usize },
    /// A working width that is not an even number of at least 16 pixels.
    #[error("working width {0} is not usable: it must be an even number of pixels, at least 16 (e.g. 2048)")]
    BadWorkingWidth(usize),
    /// A face size of zero or an absurd size.
    #[error("face size {0} is not usable: it must be between 2 and 8192 pixels")]
    BadFaceSize(usize),
    /// The six faces do not all have the same square size.
    #[error("cube face {face} is {width}×{height} pixels, but every face must be {expected}×{expected}")]
    FaceSizeMismatch { face: usize, width: usize, height: usize, expected: usize },
    /// A number of cubemaps (views) outside 1..=3.
    #[error(
        "views = {0} is not supported: use 1 (the paper's cubemap), 2 (plus one turned 45°) or 3 (plus one tilted)"
    )]
    BadViewCount(usize),
    /// A buffer does not hold width × height elements.
    #[error("{what} holds {len} values, but {width}×{height} needs {expected}")]
    BufferSize { what: &'static str, len: usize, width: usize, height: usize, expected: usize },
}
