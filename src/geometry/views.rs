//! Several cubemaps of one panorama (issue 15): each is the paper's six-face cubemap turned by a
//! rotation, so that the face boundaries of one fall near the face centres of another.
//!
//! A view's frame is the world frame turned by `world_from_view`; inside it the six faces are
//! exactly those of [`Face`] (so face pixel (i, j) of face c of view v looks along
//! `world_from_view · R_c · K⁻¹ (i + ½, j + ½, 1)ᵀ`). View 0 is always the paper's cubemap.

use glam::{Mat3, Vec3};

use super::{CubeFace, Face, GeometryError};

/// The largest number of cubemaps accepted.
pub const MAX_VIEWS: usize = 3;

/// The yaw of the second cubemap: 45° about the vertical axis, so its side faces' centres look
/// at the first one's vertical seams.
pub const SECOND_VIEW_YAW_DEG: f32 = 45.0;

/// The third cubemap: pitched by this angle about the horizontal x axis (after a yaw of half
/// [`SECOND_VIEW_YAW_DEG`]), so that its faces look across the seams around the poles, which the
/// first two share in latitude.
pub const THIRD_VIEW_PITCH_DEG: f32 = 45.0;

/// One cubemap's orientation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CubeView {
    /// Rotation from the view frame to the world frame (identity for the paper's cubemap).
    pub world_from_view: Mat3,
}

impl Default for CubeView {
    fn default() -> Self {
        Self::FRONT
    }
}

impl CubeView {
    /// The paper's cubemap.
    pub const FRONT: CubeView = CubeView { world_from_view: Mat3::IDENTITY };

    /// A cubemap turned by `yaw_deg` about the vertical (+y) axis: a positive yaw moves its front
    /// face toward +x (to the right in the panorama).
    pub fn yawed(yaw_deg: f32) -> Self {
        Self { world_from_view: Mat3::from_rotation_y(yaw_deg.to_radians()) }
    }

    /// The cubemaps used for `count` views (1 ..= [`MAX_VIEWS`]), view 0 first.
    pub fn set(count: usize) -> Result<Vec<CubeView>, GeometryError> {
        if !(1..=MAX_VIEWS).contains(&count) {
            return Err(GeometryError::BadViewCount(count));
        }
        let tilted = Mat3::from_rotation_y((0.5 * SECOND_VIEW_YAW_DEG).to_radians())
            * Mat3::from_rotation_x(THIRD_VIEW_PITCH_DEG.to_radians());
        let all = [Self::FRONT, Self::yawed(SECOND_VIEW_YAW_DEG), CubeView { world_from_view: tilted }];
        Ok(all[..count].to_vec())
    }

    /// The inverse rotation.
    #[inline]
    pub fn view_from_world(&self) -> Mat3 {
        self.world_from_view.transpose()
    }

    /// World direction → the same direction in this view's frame.
    #[inline]
    pub fn dir_in_view(&self, dir_world: Vec3) -> Vec3 {
        self.view_from_world() * dir_world
    }

    /// R_c of face `face` of this view: camera frame (right, down, forward) → world.
    #[inline]
    pub fn world_from_cam(&self, face: Face) -> Mat3 {
        self.world_from_view * face.world_from_cam()
    }

    /// Unit world direction through the centre of face pixel (i, j) of `face` of this view.
    #[inline]
    pub fn dir_from_face_pixel(&self, cam: &CubeFace, face: Face, i: usize, j: usize) -> Vec3 {
        self.world_from_view * cam.dir_from_face_pixel(face, i, j)
    }

    /// The face of this view that a world direction belongs to.
    #[inline]
    pub fn face_of_dir(&self, dir_world: Vec3) -> Face {
        Face::from_dir(self.dir_in_view(dir_world))
    }

    /// Whether this is the paper's cubemap (no rotation).
    pub fn is_front(&self) -> bool {
        self.world_from_view == Mat3::IDENTITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_view_set_starts_with_the_papers_cubemap_and_refuses_bad_counts() {
        for n in 1..=MAX_VIEWS {
            let set = CubeView::set(n).unwrap();
            assert_eq!(set.len(), n);
            assert!(set[0].is_front());
            for v in &set {
                let r = v.world_from_view;
                assert!((r * r.transpose() - Mat3::IDENTITY).abs_diff_eq(Mat3::ZERO, 1e-6), "orthonormal");
                assert!((r.determinant() - 1.0).abs() < 1e-6, "a rotation, not a reflection");
            }
        }
        assert_eq!(CubeView::set(0).unwrap_err(), GeometryError::BadViewCount(0));
        assert_eq!(CubeView::set(4).unwrap_err(), GeometryError::BadViewCount(4));
    }

    #[test]
    fn the_second_views_front_face_looks_at_the_first_views_seam() {
        // +z of view 1 points at 45° yaw: halfway between +z and +x of view 0, on their seam.
        let v1 = CubeView::set(2).unwrap()[1];
        let forward = v1.world_from_cam(Face::PosZ).z_axis;
        let expect = Vec3::new(1.0, 0.0, 1.0).normalize();
        assert!(forward.abs_diff_eq(expect, 1e-6), "{forward:?}");
        assert_eq!(v1.face_of_dir(expect), Face::PosZ);
        // A yaw of 90° is the same cube with its side faces permuted.
        let v90 = CubeView::yawed(90.0);
        assert_eq!(v90.face_of_dir(Vec3::X * 0.9 + Vec3::Y * 0.1), Face::PosZ);
    }
}
