//! Exports re-read with independent parsers (ply-rs, gltf, image's EXR decoder), and the
//! handedness contract: what is on the right of the panorama is on the right in the export.
#![cfg(not(target_arch = "wasm32"))]

use glam::Vec3;
use rpg360::export::{depth_exr, normals_png, point_cloud_ply, scene_glb, MeshOptions};
use rpg360::geometry::{ErpGrid, Image};

/// A 3 m sphere with a 1 m object in the middle rows around u = 3W/4 (the panorama's right).
fn scene() -> (Image<f32>, Image<[f32; 3]>) {
    let (w, h) = (128, 64);
    let depth = Image::from_fn(w, h, |u, v| if (88..104).contains(&u) && (24..40).contains(&v) { 1.0 } else { 3.0 });
    let rgb = Image::from_fn(w, h, |u, _| if u < w / 2 { [1.0, 0.0, 0.0] } else { [0.0, 0.0, 1.0] });
    (depth, rgb)
}

#[test]
fn ply_is_right_handed_y_up_with_the_right_side_on_the_right() {
    let (depth, rgb) = scene();
    let grid = ErpGrid::new(128, 64).unwrap();
    let normals = Image::from_fn(128, 64, |u, v| -grid.dir_from_pixel(u, v));
    let bytes = point_cloud_ply(&depth, &rgb, Some(&normals)).unwrap();
    let parser = ply_rs::parser::Parser::<ply_rs::ply::DefaultElement>::new();
    let ply = parser.read_ply(&mut &bytes[..]).unwrap();
    let verts = &ply.payload["vertex"];
    assert_eq!(verts.len(), 128 * 64);
    let f = |e: &ply_rs::ply::DefaultElement, k: &str| match e[k] {
        ply_rs::ply::Property::Float(x) => x,
        _ => panic!("{k} is not a float"),
    };
    let mut near = 0;
    for e in verts {
        let p = Vec3::new(f(e, "x"), f(e, "y"), f(e, "z"));
        if (p.length() - 1.0).abs() < 1e-3 {
            near += 1;
            assert!(p.x > 0.5, "the object right of the panorama centre must be at +x: {p}");
        }
    }
    assert_eq!(near, 16 * 16);
    // The panorama centre (θ = 0, the method's +z) is straight ahead: −z in a right-handed y-up frame.
    let centre = &verts[32 * 128 + 64];
    assert!(f(centre, "z") < -2.9 && f(centre, "x").abs() < 0.1, "centre at z = {}", f(centre, "z"));
    // Row 0 is up: +y.
    assert!(f(&verts[0], "y") > 2.9);
    // Colour: left half red, right half blue.
    match (&verts[32 * 128 + 10]["red"], &verts[32 * 128 + 100]["blue"]) {
        (ply_rs::ply::Property::UChar(r), ply_rs::ply::Property::UChar(b)) => assert_eq!((*r, *b), (255, 255)),
        other => panic!("colour properties: {other:?}"),
    }
}

#[test]
fn glb_parses_drops_discontinuities_and_keeps_the_right_side() {
    let (depth, rgb) = scene();
    let png = rpg360::io::encode_png_rgb(&rgb).unwrap();
    let bytes = scene_glb(&depth, &png, &MeshOptions::default()).unwrap();
    let (doc, buffers, images) = gltf::import_slice(&bytes).unwrap();
    assert_eq!(images.len(), 1);
    assert_eq!((images[0].width, images[0].height), (128, 64));
    let mesh = doc.meshes().next().unwrap();
    let prim = mesh.primitives().next().unwrap();
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    let uvs: Vec<[f32; 2]> = reader.read_tex_coords(0).unwrap().into_f32().collect();
    let indices: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    assert_eq!(positions.len(), 129 * 64, "one vertex per pixel plus the closing seam column");
    assert_eq!(uvs.len(), positions.len());
    // The seam column is column 0 again (the same point) one turn on in u: the sphere is closed,
    // with no sliver open between the last column and the first.
    for r in 0..64 {
        let (first, seam) = (r * 129, r * 129 + 128);
        let gap = (Vec3::from(positions[first]) - Vec3::from(positions[seam])).length();
        assert!(gap < 1e-4, "row {r}: the seam vertex is {gap} m from column 0's");
        assert!(
            (uvs[seam][0] - uvs[first][0] - 1.0).abs() < 1e-6,
            "row {r}: seam u {:?} vs {:?}",
            uvs[seam],
            uvs[first]
        );
    }
    let full = 2 * 128 * 63;
    let tris = indices.len() / 3;
    assert!(tris < full && tris > full - 200, "{tris} of {full}: only triangles across the 1 m / 3 m edge are dropped");
    for t in indices.chunks(3) {
        let r: Vec<f32> = t.iter().map(|&i| Vec3::from(positions[i as usize]).length()).collect();
        let (lo, hi) = (r.iter().cloned().fold(f32::MAX, f32::min), r.iter().cloned().fold(0.0, f32::max));
        assert!(hi / lo < 1.2, "a kept triangle spans a depth edge: {r:?}");
    }
    for p in &positions {
        if (Vec3::from(*p).length() - 1.0).abs() < 1e-3 {
            assert!(p[0] > 0.5, "near object at +x in the GLB: {p:?}");
        }
    }
}

#[test]
fn exr_and_normals_png_re_read() {
    let (depth, _) = scene();
    let exr = depth_exr(&depth).unwrap();
    let img = image::load_from_memory_with_format(&exr, image::ImageFormat::OpenExr).unwrap().to_rgb32f();
    assert_eq!(img.dimensions(), (128, 64));
    assert_eq!(img.get_pixel(96, 30).0[0], 1.0);
    assert_eq!(img.get_pixel(0, 0).0[0], 3.0);
    // Every pixel, every channel: the depth, 0 where it is invalid (the writer is rpg360's own).
    for (k, &d) in depth.pixels.iter().enumerate() {
        let want = if d.is_finite() && d > 0.0 { d } else { 0.0 };
        assert_eq!(img.get_pixel((k % 128) as u32, (k / 128) as u32).0, [want; 3], "pixel {k}");
    }
    let mut holes = depth.clone();
    holes.pixels[5] = f32::NAN;
    holes.pixels[6] = -1.0;
    let img = image::load_from_memory_with_format(&depth_exr(&holes).unwrap(), image::ImageFormat::OpenExr)
        .unwrap()
        .to_rgb32f();
    assert_eq!((img.get_pixel(5, 0).0, img.get_pixel(6, 0).0), ([0.0; 3], [0.0; 3]));
    let odd = Image::from_fn(3, 1, |u, _| u as f32 + 0.5);
    let img = image::load_from_memory_with_format(&depth_exr(&odd).unwrap(), image::ImageFormat::OpenExr)
        .unwrap()
        .to_rgb32f();
    assert_eq!((img.dimensions(), img.get_pixel(2, 0).0[0]), ((3, 1), 2.5));
    assert!(depth_exr(&Image::filled(0, 0, 1.0)).is_err());
    let grid = ErpGrid::new(128, 64).unwrap();
    let normals = Image::from_fn(128, 64, |u, v| -grid.dir_from_pixel(u, v));
    let png = normals_png(&normals).unwrap();
    let n = image::load_from_memory(&png).unwrap().to_rgb8();
    // Facing the camera at the panorama centre: the method's −z, +z in the export frame → blue high.
    let c = n.get_pixel(64, 32).0;
    assert!(c[2] > 250 && (c[0] as i32 - 128).abs() < 8, "{c:?}");
    assert!(point_cloud_ply(&depth, &Image::filled(64, 32, [0.0; 3]), None).is_err());
}

/// A camera-size input: the GLB texture is the full-resolution colour as a JPEG, capped in width
/// (by area averaging) where it is wider than the cap; without a larger input it stays the PNG
/// of the working colour. Anything but a PNG or a JPEG is refused as a texture.
#[test]
fn glb_texture_keeps_the_full_resolution_colour_up_to_the_cap() {
    use rpg360::export::panorama_texture_at_most;
    use rpg360::geometry::scale::{downscale_area, ColourRgb8};
    let (depth, _) = scene();
    let (fw, fh) = (512, 256);
    let rgb: Vec<u8> = (0..fw * fh).flat_map(|k| if k % fw < fw / 2 { [250, 10, 10] } else { [10, 10, 250] }).collect();
    let full = ColourRgb8::new(fw, fh, rgb).unwrap();
    let working = downscale_area(&full, 128, 64);
    for (cap, want) in [(1024, (512u32, 256u32)), (256, (256, 128))] {
        let tex = panorama_texture_at_most(&working, Some(&full), cap).unwrap();
        assert_eq!(&tex[..3], &[0xFF, 0xD8, 0xFF], "a JPEG");
        let bytes = scene_glb(&depth, &tex, &MeshOptions::default()).unwrap();
        let (doc, _, images) = gltf::import_slice(&bytes).unwrap();
        assert_eq!((images[0].width, images[0].height), want);
        match doc.images().next().unwrap().source() {
            gltf::image::Source::View { mime_type, .. } => assert_eq!(mime_type, "image/jpeg"),
            other => panic!("{other:?}"),
        }
        // The colour survives: red on the left, blue on the right.
        let px = |x: usize, y: usize| &images[0].pixels[3 * (y * images[0].width as usize + x)..][..3];
        assert!(px(10, 10)[0] > 200 && px(want.0 as usize - 10, 10)[2] > 200);
    }
    let png = panorama_texture_at_most(&working, None, 1024).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert!(scene_glb(&depth, b"GIF89a....", &MeshOptions::default()).is_err());
}
