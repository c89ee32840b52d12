//! The six 90° pinhole faces, their rotations and intrinsics, METHOD.md §1.

use glam::{Mat3, Vec3};

use super::GeometryError;

/// One cube face, in METHOD.md order (the discriminant is the face index c).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Face {
    /// c = 0: looks toward +x (right of the panorama's centre).
    PosX = 0,
    /// c = 1: looks toward −x.
    NegX = 1,
    /// c = 2: looks up (+y).
    PosY = 2,
    /// c = 3: looks down (−y).
    NegY = 3,
    /// c = 4: looks forward (+z, the centre of the panorama).
    PosZ = 4,
    /// c = 5: looks back (−z, the left/right edge of the panorama).
    NegZ = 5,
}

impl Face {
    /// All faces in index order.
    pub const ALL: [Face; 6] = [Face::PosX, Face::NegX, Face::PosY, Face::NegY, Face::PosZ, Face::NegZ];

    /// The face index c (0..6).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The face with index c, if c < 6.
    pub fn from_index(c: usize) -> Option<Face> {
        Face::ALL.get(c).copied()
    }

    /// Short name as in METHOD.md (`+x`, `-y`, …).
    pub fn name(self) -> &'static str {
        ["+x", "-x", "+y", "-y", "+z", "-z"][self.index()]
    }

    /// R_c: columns are the face camera's image right, image down and forward axes in world
    /// coordinates, so `world_from_cam * v_cam = v_world`.
    pub fn world_from_cam(self) -> Mat3 {
        let (right, down, forward) = match self {
            Face::PosX => (-Vec3::Z, -Vec3::Y, Vec3::X),
            Face::NegX => (Vec3::Z, -Vec3::Y, -Vec3::X),
            Face::PosY => (Vec3::X, Vec3::Z, Vec3::Y),
            Face::NegY => (Vec3::X, -Vec3::Z, -Vec3::Y),
            Face::PosZ => (Vec3::X, -Vec3::Y, Vec3::Z),
            Face::NegZ => (-Vec3::X, -Vec3::Y, -Vec3::Z),
        };
        Mat3::from_cols(right, down, forward)
    }

    /// R_cᵀ (R_c is orthonormal).
    pub fn cam_from_world(self) -> Mat3 {
        self.world_from_cam().transpose()
    }

    /// The face a direction belongs to: its largest-magnitude component (ties go to x, then y).
    pub fn from_dir(dir: Vec3) -> Face {
        let a = dir.abs();
        if a.x >= a.y && a.x >= a.z {
            if dir.x >= 0.0 {
                Face::PosX
            } else {
                Face::NegX
            }
        } else if a.y >= a.z {
            if dir.y >= 0.0 {
                Face::PosY
            } else {
                Face::NegY
            }
        } else if dir.z >= 0.0 {
            Face::PosZ
        } else {
            Face::NegZ
        }
    }
}

/// The pinhole camera shared by all six faces: F×F pixels, 90° field of view.
///
/// "Face xy" means continuous face image coordinates: pixel (i, j) covers [i, i+1)×[j, j+1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CubeFace {
    size: usize,
}

impl CubeFace {
    /// A face camera of `size`×`size` pixels (2..=8192).
    pub fn new(size: usize) -> Result<Self, GeometryError> {
        if !(2..=8192).contains(&size) {
            return Err(GeometryError::BadFaceSize(size));
        }
        Ok(Self { size })
    }

    /// F, the face size in pixels.
    pub fn size(&self) -> usize {
        self.size
    }

    /// The intrinsics K = [[F/2, 0, F/2], [0, F/2, F/2], [0, 0, 1]].
    pub fn intrinsics(&self) -> Mat3 {
        let h = self.size as f32 / 2.0;
        Mat3::from_cols(Vec3::new(h, 0.0, 0.0), Vec3::new(0.0, h, 0.0), Vec3::new(h, h, 1.0))
    }

    /// K⁻¹ (x, y, 1)ᵀ: the camera-frame ray with unit z through face xy.
    #[inline]
    pub fn cam_ray_from_xy(&self, x: f64, y: f64) -> Vec3 {
        let h = self.size as f64 / 2.0;
        Vec3::new(((x - h) / h) as f32, ((y - h) / h) as f32, 1.0)
    }

    /// ρ = ‖K⁻¹ p̃‖ at the centre of face pixel (i, j): radial distance = ρ · z-depth there.
    #[inline]
    pub fn rho_at_pixel(&self, i: usize, j: usize) -> f32 {
        self.cam_ray_from_xy(i as f64 + 0.5, j as f64 + 0.5).length()
    }

    /// Unit world direction through face xy of `face`.
    #[inline]
    pub fn dir_from_face_xy(&self, face: Face, x: f64, y: f64) -> Vec3 {
        (face.world_from_cam() * self.cam_ray_from_xy(x, y)).normalize()
    }

    /// Unit world direction through the centre of face pixel (i, j).
    #[inline]
    pub fn dir_from_face_pixel(&self, face: Face, i: usize, j: usize) -> Vec3 {
        self.dir_from_face_xy(face, i as f64 + 0.5, j as f64 + 0.5)
    }

    /// Face xy where a world direction meets `face`'s image plane (p̃ = K R_cᵀ S), or `None` when
    /// the direction points away from the face. The result may lie outside [0, F]² for
    /// directions that belong to another face.
    #[inline]
    pub fn face_xy_from_dir(&self, face: Face, dir: Vec3) -> Option<(f64, f64)> {
        let cam = face.cam_from_world() * dir;
        if cam.z <= 0.0 {
            return None;
        }
        let h = self.size as f64 / 2.0;
        Some((h * (cam.x as f64 / cam.z as f64) + h, h * (cam.y as f64 / cam.z as f64) + h))
    }

    /// The face pixel (i, j) whose square holds face xy, clamped to the face.
    #[inline]
    pub fn pixel_from_xy(&self, x: f64, y: f64) -> (usize, usize) {
        let max = (self.size - 1) as f64;
        (x.floor().clamp(0.0, max) as usize, y.floor().clamp(0.0, max) as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_are_orthonormal_with_det_minus_one() {
        for f in Face::ALL {
            let r = f.world_from_cam();
            assert!((r * r.transpose()).abs_diff_eq(Mat3::IDENTITY, 1e-6), "{f:?}");
            assert!((r.determinant() + 1.0).abs() < 1e-6, "{f:?}: det {}", r.determinant());
            assert_eq!(Face::from_dir(r.z_axis), f, "forward axis belongs to its own face");
        }
    }

    #[test]
    fn intrinsics_match_the_ray_helper() {
        let cam = CubeFace::new(64).unwrap();
        let k = cam.intrinsics();
        let ray = cam.cam_ray_from_xy(10.5, 50.5);
        let p = k * ray;
        assert!((p.x - 10.5).abs() < 1e-4 && (p.y - 50.5).abs() < 1e-4 && (p.z - 1.0).abs() < 1e-6);
        // Corner pixel ρ ≈ √3, centre pixel ρ ≈ 1.
        assert!((cam.rho_at_pixel(0, 0) - 3f32.sqrt()).abs() < 0.05);
        assert!((cam.rho_at_pixel(32, 32) - 1.0).abs() < 1e-3);
        assert!(CubeFace::new(0).is_err() && CubeFace::new(1).is_err());
    }
}
