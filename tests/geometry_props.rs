//! Property tests of the ERP/cubemap geometry (METHOD.md §1): round trips, the u-wrap seam, the
//! poles, every face's orientation and edge against the table, and depth round trips.
#![cfg(not(target_arch = "wasm32"))]

use glam::Vec3;
use proptest::prelude::*;
use rpg360::geometry::{dir_from_erp_xy, erp_xy_from_dir, CubeFace, ErpFaceMap, ErpGrid, Face, FaceSet, Image};

fn any_dir() -> impl Strategy<Value = Vec3> {
    (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)
        .prop_filter("not too short", |(x, y, z)| x * x + y * y + z * z > 0.01)
        .prop_map(|(x, y, z)| Vec3::new(x, y, z).normalize())
}

fn any_face() -> impl Strategy<Value = Face> {
    (0usize..6).prop_map(|c| Face::from_index(c).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn erp_xy_dir_round_trip(x in 0.0f64..2048.0, y in 0.5f64..1023.5) {
        let d = dir_from_erp_xy(x, y, 2048, 1024);
        prop_assert!((d.length() - 1.0).abs() < 1e-6);
        let (x2, y2) = erp_xy_from_dir(d, 2048, 1024);
        let dx = (x2 - x).abs();
        let dx = dx.min(2048.0 - dx); // wrap
        // Near the poles longitude is ill-conditioned; compare directions there instead.
        if (y - 512.0).abs() < 500.0 {
            prop_assert!(dx < 2e-2, "x {x} → {x2}");
        }
        prop_assert!((y2 - y).abs() < 2e-2, "y {y} → {y2}");
        prop_assert!((dir_from_erp_xy(x2, y2, 2048, 1024) - d).length() < 1e-5);
    }

    #[test]
    fn dir_erp_dir_round_trip(d in any_dir()) {
        let (x, y) = erp_xy_from_dir(d, 1024, 512);
        prop_assert!((0.0..1024.0).contains(&x) && (0.0..=512.0).contains(&y));
        prop_assert!((dir_from_erp_xy(x, y, 1024, 512) - d).length() < 1e-5);
    }

    #[test]
    fn dir_face_dir_round_trip(d in any_dir(), size in 2usize..600) {
        let cam = CubeFace::new(size).unwrap();
        let face = Face::from_dir(d);
        let (x, y) = cam.face_xy_from_dir(face, d).unwrap();
        let f = size as f64;
        prop_assert!(x >= -1e-3 && x <= f + 1e-3 && y >= -1e-3 && y <= f + 1e-3, "({x}, {y}) outside face {face:?}");
        prop_assert!((cam.dir_from_face_xy(face, x, y) - d).length() < 1e-5);
        // The owning face is the one whose forward axis is closest to the direction.
        let best = Face::ALL.iter().map(|f| f.world_from_cam().z_axis.dot(d)).fold(f32::MIN, f32::max);
        prop_assert!((face.world_from_cam().z_axis.dot(d) - best).abs() < 1e-6);
    }

    #[test]
    fn face_pixels_map_back_to_themselves(face in any_face(), i in 0usize..64, j in 0usize..64) {
        let cam = CubeFace::new(64).unwrap();
        let d = cam.dir_from_face_pixel(face, i, j);
        prop_assert_eq!(Face::from_dir(d), face);
        let (x, y) = cam.face_xy_from_dir(face, d).unwrap();
        prop_assert_eq!(cam.pixel_from_xy(x, y), (i, j));
    }

    #[test]
    fn face_edges_meet_their_neighbours(face in any_face(), t in 0.01f64..0.99, edge in 0usize..4) {
        // A point on an edge of one face lies on an edge of the neighbour face and both faces
        // give the same direction there (no gap, no flip).
        let f = 32.0;
        let cam = CubeFace::new(32).unwrap();
        let (x, y) = match edge { 0 => (t * f, 0.0), 1 => (f, t * f), 2 => (t * f, f), _ => (0.0, t * f) };
        let d = cam.dir_from_face_xy(face, x, y);
        // Just across the edge belongs to exactly one other face.
        let (ox, oy) = match edge { 0 => (x, -0.01), 1 => (f + 0.01, y), 2 => (x, f + 0.01), _ => (-0.01, y) };
        let outside = cam.dir_from_face_xy(face, ox, oy);
        let neighbour = Face::from_dir(outside);
        prop_assert_ne!(neighbour, face);
        let (nx, ny) = cam.face_xy_from_dir(neighbour, d).unwrap();
        let on_edge = nx.abs() < 1e-3 || (nx - f).abs() < 1e-3 || ny.abs() < 1e-3 || (ny - f).abs() < 1e-3;
        prop_assert!(on_edge, "{face:?} edge {edge} → {neighbour:?} at ({nx}, {ny})");
        prop_assert!((cam.dir_from_face_xy(neighbour, nx, ny) - d).length() < 1e-5);
    }

    #[test]
    fn u_wrap_seam_is_continuous(v in 0usize..512) {
        // Column 0 and column W−1 are neighbours exactly like any two adjacent columns.
        let g = ErpGrid::new(1024, 512).unwrap();
        // Chord lengths (acos of nearly 1 is too coarse in f32).
        let across = (g.dir_from_pixel(1023, v) - g.dir_from_pixel(0, v)).length();
        let inside = (g.dir_from_pixel(0, v) - g.dir_from_pixel(1, v)).length();
        prop_assert!((across - inside).abs() < 1e-3 * inside + 1e-7, "{across} vs {inside}");
        let (x, _) = erp_xy_from_dir(g.dir_from_pixel(1023, v), 1024, 512);
        prop_assert!((x - 1023.5).abs() < 1e-2);
        let (x, _) = erp_xy_from_dir(g.dir_from_pixel(0, v), 1024, 512);
        prop_assert!((x - 0.5).abs() < 1e-2);
    }

    #[test]
    fn sphere_depth_round_trips_exactly(r in 0.2f32..20.0, size in 4usize..64) {
        // z-depth of a sphere of radius r around the camera, at each face pixel centre, is r/ρ.
        let cam = CubeFace::new(size).unwrap();
        let faces: FaceSet<f32> = std::array::from_fn(|_| Image::from_fn(size, size, |i, j| r / cam.rho_at_pixel(i, j)));
        let map = ErpFaceMap::new(ErpGrid::new(8 * size, 4 * size).unwrap(), size).unwrap();
        let d = map.radial_depth_from_faces(&faces).unwrap();
        for &x in &d.pixels {
            prop_assert!((x - r).abs() <= 1e-5 * r, "{x} vs {r}");
        }
    }
}

#[test]
fn poles_are_straight_up_and_down() {
    let (w, h) = (1024, 512);
    for x in [0.0, 100.0, 511.3, 1023.9] {
        assert!((dir_from_erp_xy(x, 0.0, w, h) - Vec3::Y).length() < 1e-6);
        assert!((dir_from_erp_xy(x, h as f64, w, h) + Vec3::Y).length() < 1e-6);
    }
    let g = ErpGrid::new(w, h).unwrap();
    for u in (0..w).step_by(37) {
        assert_eq!(Face::from_dir(g.dir_from_pixel(u, 0)), Face::PosY);
        assert_eq!(Face::from_dir(g.dir_from_pixel(u, h - 1)), Face::NegY);
    }
    let (_, y) = erp_xy_from_dir(Vec3::Y, w, h);
    assert_eq!(y, 0.0);
    let (_, y) = erp_xy_from_dir(-Vec3::Y, w, h);
    assert_eq!(y, h as f64);
}

#[test]
fn every_face_is_oriented_as_the_table_says() {
    // (face, forward, image right, image down) straight from METHOD.md §1.
    let table = [
        (Face::PosX, Vec3::X, -Vec3::Z, -Vec3::Y),
        (Face::NegX, -Vec3::X, Vec3::Z, -Vec3::Y),
        (Face::PosY, Vec3::Y, Vec3::X, Vec3::Z),
        (Face::NegY, -Vec3::Y, Vec3::X, -Vec3::Z),
        (Face::PosZ, Vec3::Z, Vec3::X, -Vec3::Y),
        (Face::NegZ, -Vec3::Z, -Vec3::X, -Vec3::Y),
    ];
    let cam = CubeFace::new(64).unwrap();
    for (c, (face, fwd, right, down)) in table.into_iter().enumerate() {
        assert_eq!(face.index(), c);
        let centre = cam.dir_from_face_xy(face, 32.0, 32.0);
        assert!((centre - fwd).length() < 1e-6, "{face:?} centre {centre}");
        // Right of centre leans toward "image right", below centre toward "image down".
        let r = cam.dir_from_face_xy(face, 48.0, 32.0);
        assert!(r.dot(right) > 0.4 && r.dot(down).abs() < 1e-6, "{face:?} right {r}");
        let d = cam.dir_from_face_xy(face, 32.0, 48.0);
        assert!(d.dot(down) > 0.4 && d.dot(right).abs() < 1e-6, "{face:?} down {d}");
    }
    // On face +z the pixel right of centre looks toward +x.
    assert!(cam.dir_from_face_pixel(Face::PosZ, 33, 32).x > 0.0);
    // The bottom edge of face +y meets the top edge of face +z, with x running the same way.
    for i in 0..=64 {
        let x = i as f64;
        let a = cam.dir_from_face_xy(Face::PosY, x, 64.0);
        let b = cam.dir_from_face_xy(Face::PosZ, x, 0.0);
        assert!((a - b).length() < 1e-6, "x {x}: {a} vs {b}");
    }
    // The top edge of face −y meets the bottom edge of face +z.
    for i in 0..=64 {
        let x = i as f64;
        assert!((cam.dir_from_face_xy(Face::NegY, x, 0.0) - cam.dir_from_face_xy(Face::PosZ, x, 64.0)).length() < 1e-6);
    }
    // The right edge of face +z meets the left edge of face +x.
    for j in 0..=64 {
        let y = j as f64;
        assert!((cam.dir_from_face_xy(Face::PosZ, 64.0, y) - cam.dir_from_face_xy(Face::PosX, 0.0, y)).length() < 1e-6);
    }
}

#[test]
fn plane_depth_round_trips_within_nearest_sampling_error() {
    // A floor plane 1.5 m below the camera: exact face z-depth at each face pixel centre, merged
    // to ERP, against the exact radial depth of each ERP ray.
    let h = 1.5f32;
    let size = 128;
    let cam = CubeFace::new(size).unwrap();
    let faces: FaceSet<f32> = Face::ALL.map(|face| {
        let fwd = face.world_from_cam().z_axis;
        Image::from_fn(size, size, |i, j| {
            let d = cam.dir_from_face_pixel(face, i, j);
            if d.y < -1e-3 {
                (h / -d.y) * d.dot(fwd)
            } else {
                f32::NAN
            }
        })
    });
    let grid = ErpGrid::new(512, 256).unwrap();
    let map = ErpFaceMap::new(grid, size).unwrap();
    let merged = map.radial_depth_from_faces(&faces).unwrap();
    let mut errs = Vec::new();
    for v in 0..256 {
        for u in 0..512 {
            let d = grid.dir_from_pixel(u, v);
            // Stay away from the horizon, where depth grows without bound.
            if d.y < -0.3 {
                let exact = h / -d.y;
                errs.push((merged.at(u, v) - exact).abs() / exact);
            }
        }
    }
    errs.sort_by(f32::total_cmp);
    let median = errs[errs.len() / 2];
    let max = *errs.last().unwrap();
    assert!(median < 0.01 && max < 0.05, "median {median}, max {max}");
}
