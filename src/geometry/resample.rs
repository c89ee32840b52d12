//! ERP ↔ cubemap resampling: colour both ways (bilinear), depth and normals from faces to ERP
//! (nearest, z-depth × ρ), and the face-index map.

use glam::Vec3;

use super::{CubeFace, CubeView, ErpGrid, Face, GeometryError, Image};

/// Six face images in [`Face::ALL`] order.
pub type FaceSet<T> = [Image<T>; 6];

/// Checks that six faces are square and of one size; returns that size F.
pub fn face_size_of<T>(faces: &FaceSet<T>) -> Result<usize, GeometryError> {
    let expected = faces[0].width;
    for (face, img) in faces.iter().enumerate() {
        if img.width != expected || img.height != expected {
            return Err(GeometryError::FaceSizeMismatch { face, width: img.width, height: img.height, expected });
        }
        if img.pixels.len() != expected * expected {
            return Err(GeometryError::BufferSize {
                what: "a cube face",
                len: img.pixels.len(),
                width: expected,
                height: expected,
                expected: expected * expected,
            });
        }
    }
    CubeFace::new(expected)?;
    Ok(expected)
}

fn check_erp<T>(erp: &Image<T>) -> Result<ErpGrid, GeometryError> {
    let grid = ErpGrid::new(erp.width, erp.height)?;
    if erp.pixels.len() != grid.len() {
        return Err(GeometryError::BufferSize {
            what: "the panorama",
            len: erp.pixels.len(),
            width: erp.width,
            height: erp.height,
            expected: grid.len(),
        });
    }
    Ok(grid)
}

#[inline]
fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// Bilinear colour at continuous ERP xy; columns wrap, rows clamp.
fn sample_erp_bilinear(erp: &Image<[f32; 3]>, x: f64, y: f64) -> [f32; 3] {
    let (w, h) = (erp.width as i64, erp.height as i64);
    let xs = x - 0.5;
    let ys = (y - 0.5).clamp(0.0, (h - 1) as f64);
    let x0 = xs.floor();
    let y0 = ys.floor();
    let (fx, fy) = ((xs - x0) as f32, (ys - y0) as f32);
    let xa = (x0 as i64).rem_euclid(w) as usize;
    let xb = (x0 as i64 + 1).rem_euclid(w) as usize;
    let ya = y0 as usize;
    let yb = (ya + 1).min(h as usize - 1);
    let top = lerp3(*erp.at(xa, ya), *erp.at(xb, ya), fx);
    let bottom = lerp3(*erp.at(xa, yb), *erp.at(xb, yb), fx);
    lerp3(top, bottom, fy)
}

/// Bilinear colour at continuous face xy, clamped to the face.
fn sample_face_bilinear(face: &Image<[f32; 3]>, x: f64, y: f64) -> [f32; 3] {
    let max = (face.width - 1) as f64;
    let xs = (x - 0.5).clamp(0.0, max);
    let ys = (y - 0.5).clamp(0.0, max);
    let (x0, y0) = (xs.floor() as usize, ys.floor() as usize);
    let (fx, fy) = ((xs - x0 as f64) as f32, (ys - y0 as f64) as f32);
    let (x1, y1) = ((x0 + 1).min(face.width - 1), (y0 + 1).min(face.width - 1));
    let top = lerp3(*face.at(x0, y0), *face.at(x1, y0), fx);
    let bottom = lerp3(*face.at(x0, y1), *face.at(x1, y1), fx);
    lerp3(top, bottom, fy)
}

/// ERP colour → six faces of `face_size`² pixels, bilinear (METHOD.md §2 step 1).
pub fn faces_from_erp_colour(erp: &Image<[f32; 3]>, face_size: usize) -> Result<FaceSet<[f32; 3]>, GeometryError> {
    faces_from_erp_colour_in_view(erp, face_size, &CubeView::FRONT)
}

/// ERP colour → the six faces of the cubemap `view` (issue 15), bilinear.
pub fn faces_from_erp_colour_in_view(
    erp: &Image<[f32; 3]>,
    face_size: usize,
    view: &CubeView,
) -> Result<FaceSet<[f32; 3]>, GeometryError> {
    let grid = check_erp(erp)?;
    let cam = CubeFace::new(face_size)?;
    Ok(Face::ALL.map(|face| {
        Image::from_fn_par(face_size, face_size, |i, j| {
            let dir = view.dir_from_face_pixel(&cam, face, i, j);
            let (x, y) = super::erp_xy_from_dir(dir, grid.width(), grid.height());
            sample_erp_bilinear(erp, x, y)
        })
    }))
}

/// ERP radial depth → six faces of z-depth (nearest ERP pixel, divided by ρ). Used to simulate
/// a perspective model from a ground-truth panorama and to measure the depth round trip.
pub fn faces_from_erp_depth(erp_radial: &Image<f32>, face_size: usize) -> Result<FaceSet<f32>, GeometryError> {
    faces_from_erp_depth_in_view(erp_radial, face_size, &CubeView::FRONT)
}

/// [`faces_from_erp_depth`] for the cubemap `view`.
pub fn faces_from_erp_depth_in_view(
    erp_radial: &Image<f32>,
    face_size: usize,
    view: &CubeView,
) -> Result<FaceSet<f32>, GeometryError> {
    let grid = check_erp(erp_radial)?;
    let cam = CubeFace::new(face_size)?;
    Ok(Face::ALL.map(|face| {
        Image::from_fn(face_size, face_size, |i, j| {
            let dir = view.dir_from_face_pixel(&cam, face, i, j);
            let (x, y) = super::erp_xy_from_dir(dir, grid.width(), grid.height());
            let u = (x.floor() as usize).min(grid.width() - 1);
            let v = (y.floor() as usize).min(grid.height() - 1);
            *erp_radial.at(u, v) / cam.rho_at_pixel(i, j)
        })
    }))
}

/// Six faces → ERP colour, bilinear within the face each ERP ray belongs to.
pub fn erp_from_faces_colour(faces: &FaceSet<[f32; 3]>, grid: ErpGrid) -> Result<Image<[f32; 3]>, GeometryError> {
    let cam = CubeFace::new(face_size_of(faces)?)?;
    let mut out = Vec::with_capacity(grid.len());
    for v in 0..grid.height() {
        for u in 0..grid.width() {
            let dir = grid.dir_from_pixel(u, v);
            let face = Face::from_dir(dir);
            // The owning face always sees the ray (cam z = largest component > 0).
            let (x, y) = cam.face_xy_from_dir(face, dir).unwrap_or((0.0, 0.0));
            out.push(sample_face_bilinear(&faces[face.index()], x, y));
        }
    }
    Ok(Image { width: grid.width(), height: grid.height(), pixels: out })
}

/// For each ERP pixel: the face it belongs to, the nearest face pixel and ρ there. Built once per
/// (ERP size, face size) and reused for depth, normals and the face-index map.
#[derive(Clone, Debug)]
pub struct ErpFaceMap {
    grid: ErpGrid,
    cam: CubeFace,
    /// The cubemap the faces belong to.
    view: CubeView,
    /// Face index c per ERP pixel (which λ_c the pixel uses).
    face_index: Vec<u8>,
    /// Linear face pixel index j·F + i per ERP pixel.
    face_pixel: Vec<u32>,
    /// ρ at that face pixel.
    rho: Vec<f32>,
}

/// Faces merged onto the ERP grid (METHOD.md §2 step 3).
#[derive(Clone, Debug)]
pub struct MergedFaces {
    /// D̄: radial distance in metres (ρ · z-depth of the nearest face pixel).
    pub radial_depth_m: Image<f32>,
    /// n̄: unit normals in the world frame pointing toward the camera, when the faces had them.
    pub normals_world: Option<Image<Vec3>>,
    /// Which face (0..6) each pixel came from.
    pub face_index: Image<u8>,
}

impl ErpFaceMap {
    /// Builds the lookup for an ERP grid and a face size.
    pub fn new(grid: ErpGrid, face_size: usize) -> Result<Self, GeometryError> {
        Self::new_in_view(grid, face_size, CubeView::FRONT)
    }

    /// Builds the lookup for the faces of the cubemap `view` (issue 15).
    pub fn new_in_view(grid: ErpGrid, face_size: usize, view: CubeView) -> Result<Self, GeometryError> {
        let cam = CubeFace::new(face_size)?;
        let (w, rays) = (grid.width(), grid.rays());
        let sources = crate::par::map_range(grid.len(), |k| {
            let dir = view.dir_in_view(rays.dir(k % w, k / w));
            let face = Face::from_dir(dir);
            let (x, y) = cam.face_xy_from_dir(face, dir).unwrap_or((0.0, 0.0));
            let (i, j) = cam.pixel_from_xy(x, y);
            (face.index() as u8, (j * face_size + i) as u32, cam.rho_at_pixel(i, j))
        });
        let face_index = sources.iter().map(|s| s.0).collect();
        let face_pixel = sources.iter().map(|s| s.1).collect();
        let rho = sources.iter().map(|s| s.2).collect();
        Ok(Self { grid, cam, view, face_index, face_pixel, rho })
    }

    /// The ERP grid this map was built for.
    pub fn grid(&self) -> ErpGrid {
        self.grid
    }

    /// The cubemap this map was built for.
    pub fn view(&self) -> CubeView {
        self.view
    }

    /// ρ of the face pixel each ERP pixel uses: 1/ρ is the cosine between the ray and its face's
    /// optical axis (1 at the face centre, 1/√3 at its corners).
    pub fn rho(&self) -> &[f32] {
        &self.rho
    }

    /// The face size F this map was built for.
    pub fn face_size(&self) -> usize {
        self.cam.size()
    }

    /// The face-index map (0..6 per ERP pixel).
    pub fn face_index(&self) -> Image<u8> {
        Image { width: self.grid.width(), height: self.grid.height(), pixels: self.face_index.clone() }
    }

    /// (face, face pixel (i, j), ρ) used by ERP pixel (u, v).
    pub fn source_of(&self, u: usize, v: usize) -> (Face, usize, usize, f32) {
        let k = v * self.grid.width() + u;
        let f = self.face_size();
        let p = self.face_pixel[k] as usize;
        let face = Face::from_index(self.face_index[k] as usize).unwrap_or(Face::PosZ);
        (face, p % f, p / f, self.rho[k])
    }

    fn check<T>(&self, faces: &FaceSet<T>) -> Result<(), GeometryError> {
        let f = face_size_of(faces)?;
        if f != self.face_size() {
            return Err(GeometryError::FaceSizeMismatch { face: 0, width: f, height: f, expected: self.face_size() });
        }
        Ok(())
    }

    /// Face z-depth → ERP radial depth (nearest face pixel, × ρ). Invalid values stay invalid
    /// (NaN, ≤ 0 and ∞ are carried through unchanged for the caller's mask).
    pub fn radial_depth_from_faces(&self, z_depth: &FaceSet<f32>) -> Result<Image<f32>, GeometryError> {
        self.check(z_depth)?;
        let w = self.grid.width();
        Ok(Image::from_fn_par(w, self.grid.height(), |u, v| {
            let k = v * w + u;
            let z = z_depth[self.face_index[k] as usize].pixels[self.face_pixel[k] as usize];
            if z.is_finite() && z > 0.0 {
                z * self.rho[k]
            } else {
                z
            }
        }))
    }

    /// Face-camera normals (x right, y down, z forward) → unit world normals pointing toward the
    /// camera. A zero or non-finite normal becomes the zero vector (the caller treats it as missing).
    pub fn normals_from_faces(&self, normals_cam: &FaceSet<Vec3>) -> Result<Image<Vec3>, GeometryError> {
        self.check(normals_cam)?;
        let (w, rays) = (self.grid.width(), self.grid.rays());
        Ok(Image::from_fn_par(w, self.grid.height(), |u, v| {
            let k = v * w + u;
            let c = self.face_index[k] as usize;
            let n_cam = normals_cam[c].pixels[self.face_pixel[k] as usize];
            let n = self.view.world_from_cam(Face::ALL[c]) * n_cam;
            let len = n.length();
            if len.is_finite() && len > 1e-12 {
                let n = n / len;
                if n.dot(rays.dir(u, v)) > 0.0 {
                    -n
                } else {
                    n
                }
            } else {
                Vec3::ZERO
            }
        }))
    }

    /// Merges face depth (and normals, if given) onto the ERP grid.
    pub fn merge(
        &self,
        z_depth: &FaceSet<f32>,
        normals_cam: Option<&FaceSet<Vec3>>,
    ) -> Result<MergedFaces, GeometryError> {
        Ok(MergedFaces {
            radial_depth_m: self.radial_depth_from_faces(z_depth)?,
            normals_world: normals_cam.map(|n| self.normals_from_faces(n)).transpose()?,
            face_index: self.face_index(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker_erp(w: usize) -> Image<[f32; 3]> {
        let grid = ErpGrid::from_width(w).unwrap();
        Image::from_fn(w, w / 2, |u, v| {
            let d = grid.dir_from_pixel(u, v);
            [0.5 + 0.5 * d.x, 0.5 + 0.5 * d.y, 0.5 + 0.5 * d.z]
        })
    }

    #[test]
    fn colour_round_trip_of_a_smooth_panorama_is_close() {
        let erp = checker_erp(256);
        let faces = faces_from_erp_colour(&erp, 64).unwrap();
        let back = erp_from_faces_colour(&faces, ErpGrid::from_width(256).unwrap()).unwrap();
        let max_err = erp
            .pixels
            .iter()
            .zip(&back.pixels)
            .flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs()))
            .fold(0.0f32, f32::max);
        assert!(max_err < 0.03, "max colour error {max_err}");
    }

    #[test]
    fn face_colour_matches_direction_encoding() {
        // The centre pixel of each face shows the colour of its forward axis.
        let faces = faces_from_erp_colour(&checker_erp(512), 64).unwrap();
        for face in Face::ALL {
            let c = faces[face.index()].at(32, 32);
            let fwd = face.world_from_cam().z_axis;
            let expect = [0.5 + 0.5 * fwd.x, 0.5 + 0.5 * fwd.y, 0.5 + 0.5 * fwd.z];
            for k in 0..3 {
                assert!((c[k] - expect[k]).abs() < 0.05, "{face:?}: {c:?} vs {expect:?}");
            }
        }
    }

    #[test]
    fn a_turned_view_sees_the_same_depth_as_the_front_one() {
        // Constant radial depth 3 m everywhere: faces of any view hold 3/ρ and merge back to 3.
        let grid = ErpGrid::new(128, 64).unwrap();
        let erp = Image::filled(128, 64, 3.0f32);
        for view in CubeView::set(crate::geometry::MAX_VIEWS).unwrap() {
            let faces = faces_from_erp_depth_in_view(&erp, 32, &view).unwrap();
            let map = ErpFaceMap::new_in_view(grid, 32, view).unwrap();
            let back = map.radial_depth_from_faces(&faces).unwrap();
            assert!(back.pixels.iter().all(|d| (d - 3.0).abs() < 1e-4), "{view:?}");
            // Every face of the view owns some pixels; 1/ρ is a cosine.
            let fi = map.face_index();
            for c in 0..6u8 {
                assert!(fi.pixels.contains(&c), "{view:?}: face {c} owns nothing");
            }
            assert!(map.rho().iter().all(|r| (1.0..=3f32.sqrt() + 1e-4).contains(r)));
        }
    }

    #[test]
    fn a_view_turned_90_degrees_shows_the_front_faces_permuted() {
        // Yaw 90° maps the view's +z onto the world's +x: its +z face image is the front's +x one.
        let erp = checker_erp(256);
        let front = faces_from_erp_colour(&erp, 32).unwrap();
        let turned = faces_from_erp_colour_in_view(&erp, 32, &CubeView::yawed(90.0)).unwrap();
        let diff = front[Face::PosX.index()]
            .pixels
            .iter()
            .zip(&turned[Face::PosZ.index()].pixels)
            .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
            .fold(0.0f32, f32::max);
        assert!(diff < 1e-4, "max colour difference {diff}");
    }

    #[test]
    fn normals_of_a_turned_view_come_back_in_the_world_frame() {
        // Every face reports the normal (0, 0, −1) in its camera (facing the camera): in the world
        // that is minus the ray's face axis, whatever the view.
        let grid = ErpGrid::new(64, 32).unwrap();
        let view = CubeView::yawed(45.0);
        let normals: FaceSet<Vec3> = std::array::from_fn(|_| Image::filled(16, 16, Vec3::new(0.0, 0.0, -1.0)));
        let map = ErpFaceMap::new_in_view(grid, 16, view).unwrap();
        let n = map.normals_from_faces(&normals).unwrap();
        for v in 0..32 {
            for u in 0..64 {
                let dir = grid.dir_from_pixel(u, v);
                let axis = view.world_from_cam(view.face_of_dir(dir)).z_axis;
                assert!(n.at(u, v).abs_diff_eq(-axis, 1e-5), "({u}, {v})");
            }
        }
    }

    #[test]
    fn mismatched_faces_are_rejected() {
        let mut faces: FaceSet<f32> = std::array::from_fn(|_| Image::filled(8, 8, 1.0));
        faces[3] = Image::filled(8, 6, 1.0);
        let map = ErpFaceMap::new(ErpGrid::new(32, 16).unwrap(), 8).unwrap();
        let err = map.radial_depth_from_faces(&faces).unwrap_err();
        assert_eq!(err, GeometryError::FaceSizeMismatch { face: 3, width: 8, height: 6, expected: 8 });
        let faces: FaceSet<f32> = std::array::from_fn(|_| Image::filled(16, 16, 1.0));
        assert!(map.radial_depth_from_faces(&faces).is_err(), "wrong face size for the map");
    }

    #[test]
    fn invalid_depth_is_carried_not_scaled() {
        let mut faces: FaceSet<f32> = std::array::from_fn(|_| Image::filled(8, 8, 2.0));
        faces[4].pixels.iter_mut().for_each(|z| *z = f32::NAN);
        let map = ErpFaceMap::new(ErpGrid::new(32, 16).unwrap(), 8).unwrap();
        let d = map.radial_depth_from_faces(&faces).unwrap();
        let front = d.at(16, 8);
        assert!(front.is_nan());
        assert!(*d.at(0, 8) >= 2.0);
    }
}
