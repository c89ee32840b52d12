//! Ground-truth scenes: an analytic ray tracer for synthetic rooms (pure: std + glam).
//!
//! A seeded random box room (camera at the origin, frame of [`crate::geometry`]) with boxes on
//! the floor (some rotated about the vertical axis), a vertical cylinder, and textured surfaces
//! whose colour edges occur both at geometry edges and inside flat walls (wainscot bands,
//! posters, floor tiles, ceiling panels). Every pixel is traced through its centre, so depth
//! and normals are exact for that ray; the same scene renders as an ERP panorama or as the six
//! perspective faces a perfect depth model would see.

use glam::{Mat3, Vec3};

use crate::geometry::{CubeFace, CubeView, ErpGrid, Face, FaceSet, Image};

/// Deterministic SplitMix64: the same seed gives the same room on every platform.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x05EE_D0FA_11C0_FFEE)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next_f32()
    }

    /// A standard normal sample (Box–Muller).
    pub fn gaussian(&mut self) -> f32 {
        let u1 = self.next_f32().max(1e-7);
        let u2 = self.next_f32();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f32::consts::PI * u2).cos()
    }
}

/// A box standing on the floor, rotated by `yaw_rad` about the vertical axis.
#[derive(Clone, Debug)]
pub struct SceneBox {
    /// Centre in the world frame (metres).
    pub centre: glam::Vec3,
    /// Half extents along the box's own axes (metres).
    pub half_extent: glam::Vec3,
    /// Rotation about +y (radians).
    pub yaw_rad: f32,
    /// Surface colour (linear, 0..1).
    pub albedo: [f32; 3],
}

/// A vertical cylinder standing on the floor.
#[derive(Clone, Debug)]
pub struct SceneCylinder {
    /// Axis position (x, z) in metres.
    pub axis_xz: [f32; 2],
    /// Radius in metres.
    pub radius: f32,
    /// Bottom and top heights (world y, metres).
    pub y_range: [f32; 2],
    /// Surface colour.
    pub albedo: [f32; 3],
}

/// A synthetic room around a camera at the origin.
#[derive(Clone, Debug)]
pub struct RoomScene {
    /// Minimum corner of the room (metres, world frame); the floor is at `room_min.y`.
    pub room_min: Vec3,
    /// Maximum corner; the ceiling is at `room_max.y`.
    pub room_max: Vec3,
    /// Boxes on the floor.
    pub boxes: Vec<SceneBox>,
    /// Cylinders on the floor.
    pub cylinders: Vec<SceneCylinder>,
    wall_colours: [[f32; 3]; 6],
    posters: Vec<Poster>,
}

#[derive(Clone, Debug)]
struct Poster {
    wall: usize,
    // Rectangle in the wall's (s, t) coordinates: s along the wall, t = height above floor.
    s_range: [f32; 2],
    t_range: [f32; 2],
    colour: [f32; 3],
}

/// What a ray hit: radial distance, unit normal toward the camera, shaded colour.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Distance along the unit ray (metres) = radial depth.
    pub distance_m: f32,
    /// Unit surface normal in the world frame, facing the camera (n · ray < 0).
    pub normal_world: Vec3,
    /// Shaded colour in [0, 1].
    pub colour: [f32; 3],
}

/// A rendered ERP panorama with its exact ground truth.
#[derive(Clone, Debug)]
pub struct RenderedErp {
    /// Colour in [0, 1].
    pub rgb: Image<[f32; 3]>,
    /// Radial depth in metres.
    pub radial_depth_m: Image<f32>,
    /// Unit normals, world frame, toward the camera.
    pub normals_world: Image<Vec3>,
}

/// Six rendered faces: what a perfect perspective model would output.
#[derive(Clone, Debug)]
pub struct RenderedFaces {
    /// Colour per face.
    pub rgb: FaceSet<[f32; 3]>,
    /// z-depth (along the face's forward axis) in metres.
    pub z_depth_m: FaceSet<f32>,
    /// Unit normals in the face camera frame (x right, y down, z forward), toward the camera.
    pub normals_cam: FaceSet<Vec3>,
}

fn random_colour(rng: &mut SplitMix64, lo: f32, hi: f32) -> [f32; 3] {
    [rng.range(lo, hi), rng.range(lo, hi), rng.range(lo, hi)]
}

impl RoomScene {
    /// A random room from a seed: 3–8 m wide and deep, 2.5–3.2 m high, camera 1.2–1.7 m above the
    /// floor and at least 1.3 m from every wall, 2–4 boxes (about half rotated), one cylinder.
    /// The farthest surface stays within about 7 m, inside the default 10 m evaluation range.
    pub fn random(seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let cam_height = rng.range(1.2, 1.7);
        let ceiling = rng.range(2.5, 3.2);
        let room_min = Vec3::new(-rng.range(1.3, 4.0), -cam_height, -rng.range(1.3, 4.0));
        let room_max = Vec3::new(rng.range(1.3, 4.0), ceiling - cam_height, rng.range(1.3, 4.0));
        let floor = room_min.y;

        // Footprints already used, as (x, z, radius) circles; the camera keeps a clear circle.
        let mut used: Vec<(f32, f32, f32)> = vec![(0.0, 0.0, 0.6)];
        let mut place = |rng: &mut SplitMix64, radius: f32| -> Option<(f32, f32)> {
            for _ in 0..64 {
                let x = rng.range(room_min.x + radius + 0.1, room_max.x - radius - 0.1);
                let z = rng.range(room_min.z + radius + 0.1, room_max.z - radius - 0.1);
                if used.iter().all(|&(ux, uz, ur)| (x - ux).hypot(z - uz) > radius + ur + 0.15) {
                    used.push((x, z, radius));
                    return Some((x, z));
                }
            }
            None
        };

        let mut boxes = Vec::new();
        let n_boxes = 2 + (rng.next_u64() % 3) as usize;
        for k in 0..n_boxes {
            let half_extent = Vec3::new(rng.range(0.2, 0.55), rng.range(0.2, 0.6), rng.range(0.2, 0.55));
            let yaw_rad = if k % 2 == 1 { rng.range(0.2, 1.3) } else { 0.0 };
            let radius = (half_extent.x * half_extent.x + half_extent.z * half_extent.z).sqrt();
            if let Some((x, z)) = place(&mut rng, radius) {
                let centre = Vec3::new(x, floor + half_extent.y, z);
                boxes.push(SceneBox { centre, half_extent, yaw_rad, albedo: random_colour(&mut rng, 0.15, 0.9) });
            }
        }
        let mut cylinders = Vec::new();
        let radius = rng.range(0.15, 0.4);
        let height = rng.range(0.6, 2.2);
        if let Some((x, z)) = place(&mut rng, radius) {
            cylinders.push(SceneCylinder {
                axis_xz: [x, z],
                radius,
                y_range: [floor, floor + height],
                albedo: random_colour(&mut rng, 0.15, 0.9),
            });
        }

        let wall_colours = std::array::from_fn(|_| random_colour(&mut rng, 0.35, 0.95));
        let mut posters = Vec::new();
        for wall in 0..4 {
            let (s_lo, s_hi) = Self::wall_s_extent(wall, room_min, room_max);
            for _ in 0..1 + rng.next_u64() % 2 {
                let w = rng.range(0.4, 1.0).min((s_hi - s_lo) * 0.4);
                let s0 = rng.range(s_lo + 0.1, s_hi - w - 0.1);
                let t0 = rng.range(1.1, 1.6);
                let h = rng.range(0.3, 0.7);
                posters.push(Poster {
                    wall,
                    s_range: [s0, s0 + w],
                    t_range: [t0, t0 + h],
                    colour: random_colour(&mut rng, 0.05, 0.95),
                });
            }
        }
        Self { room_min, room_max, boxes, cylinders, wall_colours, posters }
    }

    // Walls 0..4 are +x, −x, +z, −z; their texture coordinate s runs along the other horizontal axis.
    fn wall_s_extent(wall: usize, room_min: Vec3, room_max: Vec3) -> (f32, f32) {
        if wall < 2 {
            (room_min.z, room_max.z)
        } else {
            (room_min.x, room_max.x)
        }
    }

    /// Traces a ray from the camera (origin) along unit `dir`.
    pub fn trace(&self, dir: Vec3) -> Hit {
        let mut best_t = f32::INFINITY;
        let mut best_n = Vec3::Y;
        let mut surface = Surface::Room(0);

        // Room interior: the nearest wall plane in the ray's direction on each axis.
        for axis in 0..3 {
            let d = dir[axis];
            if d.abs() < 1e-12 {
                continue;
            }
            let (plane, wall) =
                if d > 0.0 { (self.room_max[axis], 2 * axis) } else { (self.room_min[axis], 2 * axis + 1) };
            let t = plane / d;
            if t > 0.0 && t < best_t {
                best_t = t;
                let mut n = Vec3::ZERO;
                n[axis] = -d.signum();
                best_n = n;
                surface = Surface::Room(wall);
            }
        }
        for (k, b) in self.boxes.iter().enumerate() {
            if let Some((t, n)) = intersect_box(b, dir) {
                if t < best_t {
                    (best_t, best_n, surface) = (t, n, Surface::Box(k));
                }
            }
        }
        for (k, c) in self.cylinders.iter().enumerate() {
            if let Some((t, n)) = intersect_cylinder(c, dir) {
                if t < best_t {
                    (best_t, best_n, surface) = (t, n, Surface::Cylinder(k));
                }
            }
        }
        let normal = if best_n.dot(dir) > 0.0 { -best_n } else { best_n };
        let point = dir * best_t;
        let albedo = self.albedo(surface, point);
        let light = Vec3::new(0.45, 0.8, -0.35).normalize();
        let shade = 0.55 + 0.3 * normal.dot(light).max(0.0) + 0.15 * (-normal.dot(dir)).max(0.0);
        Hit { distance_m: best_t, normal_world: normal, colour: albedo.map(|a| (a * shade).clamp(0.0, 1.0)) }
    }

    fn albedo(&self, surface: Surface, p: Vec3) -> [f32; 3] {
        match surface {
            Surface::Box(k) => self.boxes[k].albedo,
            Surface::Cylinder(k) => self.cylinders[k].albedo,
            // Axis 1 walls: floor (3 = −y) and ceiling (2 = +y).
            Surface::Room(3) => {
                let tile = ((p.x / 0.5).floor() as i64 + (p.z / 0.5).floor() as i64).rem_euclid(2);
                let c = self.wall_colours[3];
                if tile == 0 {
                    c
                } else {
                    c.map(|v| v * 0.55)
                }
            }
            Surface::Room(2) => {
                let c = self.wall_colours[2];
                let fx = (p.x / 1.2).rem_euclid(1.0);
                let fz = (p.z / 1.2).rem_euclid(1.0);
                if fx < 0.04 || fz < 0.04 {
                    c.map(|v| v * 0.5)
                } else {
                    c
                }
            }
            Surface::Room(wall_code) => {
                // wall_code: 0 = +x, 1 = −x, 4 = +z, 5 = −z → walls 0..4 as +x, −x, +z, −z.
                let wall = if wall_code < 2 { wall_code } else { wall_code - 2 };
                let s = if wall < 2 { p.z } else { p.x };
                let t = p.y - self.room_min.y;
                for poster in self.posters.iter().filter(|q| q.wall == wall) {
                    if (poster.s_range[0]..poster.s_range[1]).contains(&s)
                        && (poster.t_range[0]..poster.t_range[1]).contains(&t)
                    {
                        return poster.colour;
                    }
                }
                let c = self.wall_colours[if wall < 2 { 0 } else { 1 }];
                if t < 0.9 {
                    [c[2] * 0.6, c[0] * 0.6, c[1] * 0.6]
                } else if (s / 0.6).floor() as i64 % 2 == 0 {
                    c
                } else {
                    c.map(|v| v * 0.88)
                }
            }
        }
    }

    /// Renders the ERP panorama with its ground truth.
    pub fn render_erp(&self, grid: ErpGrid) -> RenderedErp {
        let n = grid.len();
        let (mut rgb, mut depth, mut normals) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        for v in 0..grid.height() {
            for u in 0..grid.width() {
                let hit = self.trace(grid.dir_from_pixel(u, v));
                rgb.push(hit.colour);
                depth.push(hit.distance_m);
                normals.push(hit.normal_world);
            }
        }
        let (w, h) = (grid.width(), grid.height());
        RenderedErp {
            rgb: Image { width: w, height: h, pixels: rgb },
            radial_depth_m: Image { width: w, height: h, pixels: depth },
            normals_world: Image { width: w, height: h, pixels: normals },
        }
    }

    /// Renders the six perspective faces (colour, z-depth, camera-frame normals).
    pub fn render_faces(&self, cam: CubeFace) -> RenderedFaces {
        self.render_faces_in_view(cam, &CubeView::FRONT)
    }

    /// Renders the six faces of the cubemap `view` (issue 15).
    pub fn render_faces_in_view(&self, cam: CubeFace, view: &CubeView) -> RenderedFaces {
        let f = cam.size();
        let per_face = Face::ALL.map(|face| {
            let cam_from_world = view.world_from_cam(face).transpose();
            let forward = view.world_from_cam(face).z_axis;
            let (mut rgb, mut z, mut nrm) =
                (Vec::with_capacity(f * f), Vec::with_capacity(f * f), Vec::with_capacity(f * f));
            for j in 0..f {
                for i in 0..f {
                    let dir = view.dir_from_face_pixel(&cam, face, i, j);
                    let hit = self.trace(dir);
                    rgb.push(hit.colour);
                    z.push(hit.distance_m * dir.dot(forward));
                    nrm.push(cam_from_world * hit.normal_world);
                }
            }
            (
                Image { width: f, height: f, pixels: rgb },
                Image { width: f, height: f, pixels: z },
                Image { width: f, height: f, pixels: nrm },
            )
        });
        let [a, b, c, d, e, g] = per_face;
        RenderedFaces {
            rgb: [a.0, b.0, c.0, d.0, e.0, g.0],
            z_depth_m: [a.1, b.1, c.1, d.1, e.1, g.1],
            normals_cam: [a.2, b.2, c.2, d.2, e.2, g.2],
        }
    }
}

/// Errors of a simulated perspective depth model (issue 3's benchmark setting by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelErrors {
    /// Per-face scale drawn uniformly from this range.
    pub scale_range: [f32; 2],
    /// Amplitude of a smooth, low-frequency multiplicative warp per face (0.05 = ±5 %).
    pub warp: f32,
    /// Multiplicative Gaussian pixel noise (σ, 0.02 = 2 %).
    pub pixel_noise: f32,
    /// Normal noise (σ per tangent axis, degrees).
    pub normal_noise_deg: f32,
    /// Per-face additive depth offset, U[−o, o] times the face's median depth (a model that is
    /// not purely multiplicative).
    pub offset_rel: f32,
    /// Amplitude of spatially correlated multiplicative noise (a random field with structure a few
    /// pixels to a tenth of a face wide), the kind a network's blotchy errors have.
    pub correlated_noise: f32,
    /// Radius (pixels) of a box blur of the face depth: a model that smooths across edges.
    pub blur_px: usize,
}

impl Default for ModelErrors {
    fn default() -> Self {
        Self {
            scale_range: [0.6, 1.6],
            warp: 0.05,
            pixel_noise: 0.02,
            normal_noise_deg: 3.0,
            offset_rel: 0.0,
            correlated_noise: 0.0,
            blur_px: 0,
        }
    }
}

impl ModelErrors {
    /// The named error models of the benches and tests: `default` (issue 3's), `noisy` (5 % pixel
    /// noise), `smooth` (edges blurred over 3 px, 1 % noise), `offset` (±10 % per-face offset),
    /// `correlated` (3 % correlated noise and ±5 % offset).
    pub fn preset(name: &str) -> Option<Self> {
        let d = Self::default();
        Some(match name {
            "default" => d,
            "noisy" => Self { pixel_noise: 0.05, ..d },
            "smooth" => Self { pixel_noise: 0.01, blur_px: 3, ..d },
            "offset" => Self { offset_rel: 0.1, ..d },
            "correlated" => Self { correlated_noise: 0.03, offset_rel: 0.05, ..d },
            _ => return None,
        })
    }

    /// Every preset's name.
    pub const PRESETS: [&'static str; 5] = ["default", "noisy", "smooth", "offset", "correlated"];
}

/// Box blur of a face image (radius r, clamped at the border), separable.
fn box_blur(img: &Image<f32>, r: usize) -> Image<f32> {
    if r == 0 {
        return img.clone();
    }
    let (w, h) = (img.width, img.height);
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                let (mut acc, mut n) = (0.0, 0.0);
                for k in -(r as i64)..=(r as i64) {
                    let (xx, yy) = if horizontal {
                        ((x as i64 + k).clamp(0, w as i64 - 1) as usize, y)
                    } else {
                        (x, (y as i64 + k).clamp(0, h as i64 - 1) as usize)
                    };
                    acc += src[yy * w + xx];
                    n += 1.0;
                }
                out[y * w + x] = acc / n;
            }
        }
        out
    };
    let tmp = pass(&img.pixels, true);
    Image { width: w, height: h, pixels: pass(&tmp, false) }
}

/// Face predictions with simulated model errors, and the per-face scales that were applied.
#[derive(Clone, Debug)]
pub struct SimulatedModel {
    /// z-depth per face (metres).
    pub z_depth_m: FaceSet<f32>,
    /// Unit normals per face (camera frame), toward the camera.
    pub normals_cam: FaceSet<Vec3>,
    /// The per-face scale errors.
    pub scales: [f32; 6],
}

/// Applies [`ModelErrors`] to exact faces, deterministically from a seed.
pub fn simulate_model(faces: &RenderedFaces, errors: &ModelErrors, seed: u64) -> SimulatedModel {
    let mut rng = SplitMix64::new(seed.wrapping_mul(0x9E37_79B9).wrapping_add(17));
    let f = faces.z_depth_m[0].width as f32;
    let sigma = errors.normal_noise_deg.to_radians();
    let mut scales = [1.0; 6];
    let mut z_out = Vec::with_capacity(6);
    let mut n_out = Vec::with_capacity(6);
    for c in 0..6 {
        let s = rng.range(errors.scale_range[0], errors.scale_range[1]);
        scales[c] = s;
        let (fx, fy) = (rng.range(0.5, 1.5), rng.range(0.5, 1.5));
        let (px, py) = (rng.range(0.0, std::f32::consts::TAU), rng.range(0.0, std::f32::consts::TAU));
        let z = box_blur(&faces.z_depth_m[c], errors.blur_px);
        let offset = if errors.offset_rel > 0.0 {
            let mut sorted = z.pixels.clone();
            let mid = sorted.len() / 2;
            let median = *sorted.select_nth_unstable_by(mid, f32::total_cmp).1;
            rng.range(-errors.offset_rel, errors.offset_rel) * median
        } else {
            0.0
        };
        // Correlated noise: eight random plane waves of 3–12 cycles per face, normalised to unit σ.
        let n_waves = if errors.correlated_noise > 0.0 { 8 } else { 0 };
        let waves: Vec<[f32; 4]> = (0..n_waves)
            .map(|_| {
                let freq = rng.range(3.0, 12.0) * std::f32::consts::TAU;
                let ang = rng.range(0.0, std::f32::consts::TAU);
                [freq * ang.cos(), freq * ang.sin(), rng.range(0.0, std::f32::consts::TAU), 0.5]
            })
            .collect();
        let mut pixels = Vec::with_capacity(z.pixels.len());
        for (k, &d) in z.pixels.iter().enumerate() {
            let (x, y) = ((k % z.width) as f32 / f, (k / z.width) as f32 / f);
            let warp = 1.0
                + errors.warp * (std::f32::consts::PI * fx * x + px).sin() * (std::f32::consts::PI * fy * y + py).cos();
            let field: f32 = waves.iter().map(|w| (w[0] * x + w[1] * y + w[2]).sin() * w[3]).sum::<f32>();
            let corr = 1.0 + errors.correlated_noise * field;
            let noisy = (d + offset) * s * warp * corr * (1.0 + errors.pixel_noise * rng.gaussian());
            pixels.push(if errors.offset_rel > 0.0 || errors.correlated_noise > 0.0 { noisy.max(1e-3) } else { noisy });
        }
        z_out.push(Image { width: z.width, height: z.height, pixels });
        let normals = faces.normals_cam[c].map(|&n| {
            let t = Vec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()) * sigma;
            let t = t - n * n.dot(t);
            (n + t).normalize()
        });
        n_out.push(normals);
    }
    let to_set = |v: Vec<Image<f32>>| -> FaceSet<f32> {
        let mut it = v.into_iter();
        std::array::from_fn(|_| it.next().unwrap_or_else(|| Image::filled(0, 0, 0.0)))
    };
    let mut it = n_out.into_iter();
    let normals_cam: FaceSet<Vec3> =
        std::array::from_fn(|_| it.next().unwrap_or_else(|| Image::filled(0, 0, Vec3::ZERO)));
    SimulatedModel { z_depth_m: to_set(z_out), normals_cam, scales }
}

#[derive(Clone, Copy, Debug)]
enum Surface {
    Room(usize),
    Box(usize),
    Cylinder(usize),
}

fn yaw_matrix(yaw_rad: f32) -> Mat3 {
    Mat3::from_rotation_y(yaw_rad)
}

/// Ray (from the origin along `dir`) against a yawed box; the camera is outside every box.
fn intersect_box(b: &SceneBox, dir: Vec3) -> Option<(f32, Vec3)> {
    let world_from_local = yaw_matrix(b.yaw_rad);
    let local_from_world = world_from_local.transpose();
    let o = local_from_world * (-b.centre);
    let d = local_from_world * dir;
    let (mut t_near, mut t_far) = (f32::NEG_INFINITY, f32::INFINITY);
    let mut near_axis = 0;
    let mut near_sign = 1.0;
    for axis in 0..3 {
        let (oa, da, h) = (o[axis], d[axis], b.half_extent[axis]);
        if da.abs() < 1e-12 {
            if oa.abs() > h {
                return None;
            }
            continue;
        }
        let (mut t0, mut t1) = ((-h - oa) / da, (h - oa) / da);
        let mut sign = -1.0;
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
            sign = 1.0;
        }
        if t0 > t_near {
            t_near = t0;
            near_axis = axis;
            near_sign = sign;
        }
        t_far = t_far.min(t1);
    }
    if t_near > t_far || t_near <= 1e-6 {
        return None;
    }
    let mut n_local = Vec3::ZERO;
    n_local[near_axis] = near_sign;
    Some((t_near, world_from_local * n_local))
}

/// Ray against a vertical cylinder with caps.
fn intersect_cylinder(c: &SceneCylinder, dir: Vec3) -> Option<(f32, Vec3)> {
    let (cx, cz, r) = (c.axis_xz[0], c.axis_xz[1], c.radius);
    let mut best: Option<(f32, Vec3)> = None;
    let a = dir.x * dir.x + dir.z * dir.z;
    if a > 1e-12 {
        let b = -2.0 * (dir.x * cx + dir.z * cz);
        let cc = cx * cx + cz * cz - r * r;
        let disc = b * b - 4.0 * a * cc;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / (2.0 * a);
            let y = dir.y * t;
            if t > 1e-6 && y >= c.y_range[0] && y <= c.y_range[1] {
                let p = dir * t;
                best = Some((t, Vec3::new(p.x - cx, 0.0, p.z - cz).normalize()));
            }
        }
    }
    for cap_y in c.y_range {
        if dir.y.abs() < 1e-12 {
            continue;
        }
        let t = cap_y / dir.y;
        if t > 1e-6 && best.is_none_or(|(bt, _)| t < bt) {
            let p = dir * t;
            if (p.x - cx).hypot(p.z - cz) <= r {
                best = Some((t, Vec3::Y));
            }
        }
    }
    best
}

/// Turns metric z-depth faces into what an affine-invariant model of `kind` gives: per face
/// y = s_c·x/median(x) + t_c, x = z (relative) or 1/z (disparity), s_c ∈ U[0.5, 2],
/// t_c ∈ U[−0.5, 0.5]. Returns the faces and the (s_c, t_c). Metric faces come back unchanged.
pub fn faces_of_kind(
    z_depth_m: &FaceSet<f32>,
    kind: crate::optim::affine::FaceKind,
    seed: u64,
) -> (FaceSet<f32>, [(f32, f32); 6]) {
    use crate::optim::affine::FaceKind;
    if kind == FaceKind::Metric {
        return (z_depth_m.clone(), [(1.0, 0.0); 6]);
    }
    let x_of = |z: f32| if kind == FaceKind::Relative { z } else { 1.0 / z };
    let mut all: Vec<f32> = z_depth_m
        .iter()
        .flat_map(|f| f.pixels.iter().copied())
        .filter(|z| z.is_finite() && *z > 0.0)
        .map(x_of)
        .collect();
    let mid = all.len() / 2;
    let median = if all.is_empty() { 1.0 } else { *all.select_nth_unstable_by(mid, f32::total_cmp).1 };
    let mut rng = SplitMix64::new(seed.wrapping_mul(0x2545_F491).wrapping_add(99));
    let affine: [(f32, f32); 6] = std::array::from_fn(|_| (rng.range(0.5, 2.0), rng.range(-0.5, 0.5)));
    let faces = std::array::from_fn(|c| {
        let (s, t) = affine[c];
        z_depth_m[c].map(|&z| if z.is_finite() && z > 0.0 { s * x_of(z) / median + t } else { f32::NAN })
    });
    (faces, affine)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_room_and_rooms_differ() {
        let a = RoomScene::random(7);
        let b = RoomScene::random(7);
        let c = RoomScene::random(8);
        assert_eq!(a.room_min, b.room_min);
        assert_ne!(a.room_min, c.room_min);
        assert!(a.boxes.len() >= 2 && !a.cylinders.is_empty() || a.boxes.len() >= 2);
    }

    #[test]
    fn floor_straight_down_is_at_camera_height() {
        let scene = RoomScene::random(3);
        let hit = scene.trace(-Vec3::Y);
        // Straight down hits the floor (nothing is placed under the camera).
        assert!((hit.distance_m + scene.room_min.y).abs() < 1e-5, "{hit:?} vs {}", scene.room_min.y);
        assert!((hit.normal_world - Vec3::Y).length() < 1e-6);
    }

    #[test]
    fn depth_is_consistent_with_the_hit_plane() {
        // Every ERP pixel's point lies inside the room and its normal faces the camera.
        let scene = RoomScene::random(11);
        let grid = ErpGrid::new(128, 64).unwrap();
        let r = scene.render_erp(grid);
        for (k, (&d, n)) in r.radial_depth_m.pixels.iter().zip(&r.normals_world.pixels).enumerate() {
            let dir = grid.dir_from_pixel(k % 128, k / 128);
            let p = dir * d;
            assert!(d > 0.1 && d < 10.0, "depth {d}");
            assert!(p.cmpge(scene.room_min - 1e-3).all() && p.cmple(scene.room_max + 1e-3).all());
            assert!(n.dot(dir) < 0.0 && (n.length() - 1.0).abs() < 1e-4);
        }
    }

    #[test]
    fn rotated_box_hit_is_on_its_surface() {
        let b = SceneBox {
            centre: Vec3::new(0.0, 0.0, 3.0),
            half_extent: Vec3::new(0.5, 0.5, 0.5),
            yaw_rad: 0.5,
            albedo: [1.0; 3],
        };
        let (t, n) = intersect_box(&b, Vec3::Z).unwrap();
        // Facing corner region of a yawed cube: distance between 3 − 0.5·√2 and 3 − 0.5.
        assert!(t > 3.0 - 0.5 * 2f32.sqrt() - 1e-4 && t < 2.5 + 1e-4, "t {t}");
        assert!(n.z < 0.0 && n.y.abs() < 1e-6);
        assert!(intersect_box(&b, -Vec3::Z).is_none());
    }
}
