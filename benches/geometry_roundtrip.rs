//! Measures the geometry round trips at 1024×512 (issue 2): colour PSNR of ERP → faces → ERP on a
//! real panorama and on synthetic rooms, and depth round-trip error (ERP → faces → ERP, and
//! ray-traced faces → ERP against the ray-traced panorama). Prints a markdown table.
//!
//! Run: `cargo bench --bench geometry_roundtrip`

use std::path::Path;
use std::time::Instant;

use rpg360::geometry::{
    erp_from_faces_colour, faces_from_erp_colour, faces_from_erp_depth, CubeFace, ErpFaceMap, ErpGrid, Image,
};
use rpg360::metrics::{evaluate_depth, EvalOptions};
use rpg360::synth::RoomScene;

fn psnr_8bit(a: &Image<[f32; 3]>, b: &Image<[f32; 3]>) -> f64 {
    let q = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as f64;
    let mse =
        a.pixels.iter().zip(&b.pixels).flat_map(|(x, y)| (0..3).map(move |c| (q(x[c]) - q(y[c])).powi(2))).sum::<f64>()
            / (a.pixels.len() * 3) as f64;
    10.0 * (255.0 * 255.0 / mse).log10()
}

fn rel_errors(a: &Image<f32>, b: &Image<f32>) -> (f64, f64, f64) {
    let mut e: Vec<f64> = a.pixels.iter().zip(&b.pixels).map(|(&x, &y)| ((x - y).abs() / y) as f64).collect();
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    let exact = e.iter().filter(|&&x| x < 1e-6).count() as f64 / e.len() as f64;
    e.sort_by(f64::total_cmp);
    (mean, e[e.len() * 99 / 100], exact)
}

fn main() {
    let grid = ErpGrid::new(1024, 512).unwrap();
    println!("# Geometry round trips at 1024×512\n");
    println!("| input | face size | colour PSNR (dB, 8-bit) | split ms | merge ms |");
    println!("|---|---|---|---|---|");

    let pano_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/assets/panoramas/da2_a0.png");
    let mut inputs: Vec<(String, Image<[f32; 3]>)> = Vec::new();
    if let Ok(bytes) = std::fs::read(&pano_path) {
        let img = image::load_from_memory(&bytes).unwrap().to_rgb8();
        let img = image::imageops::resize(&img, 1024, 512, image::imageops::FilterType::Triangle);
        let pixels = img.pixels().map(|p| p.0.map(|c| c as f32 / 255.0)).collect();
        inputs.push(("da2_a0.png (real)".into(), Image { width: 1024, height: 512, pixels }));
    }
    for seed in [0u64, 1, 2] {
        inputs.push((format!("synthetic room {seed}"), RoomScene::random(seed).render_erp(grid).rgb));
    }
    for (name, erp) in &inputs {
        for face_size in [256usize, 512] {
            let t0 = Instant::now();
            let faces = faces_from_erp_colour(erp, face_size).unwrap();
            let t1 = Instant::now();
            let back = erp_from_faces_colour(&faces, grid).unwrap();
            let t2 = Instant::now();
            println!(
                "| {name} | {face_size} | {:.2} | {:.1} | {:.1} |",
                psnr_8bit(erp, &back),
                (t1 - t0).as_secs_f64() * 1e3,
                (t2 - t1).as_secs_f64() * 1e3
            );
        }
    }

    println!("\n| depth round trip (synthetic rooms 0–3, F = 256) | mean rel. error | p99 rel. error | exact pixels | AbsRel | RMSE (m) | Chamfer (m) | F@0.1 |");
    println!("|---|---|---|---|---|---|---|---|");
    let opts = EvalOptions { median_align: false, ..Default::default() };
    let map = ErpFaceMap::new(grid, 256).unwrap();
    for seed in 0u64..4 {
        let scene = RoomScene::random(seed);
        let gt = scene.render_erp(grid);
        // (a) ERP radial → face z-depth (nearest, /ρ) → ERP (nearest, ×ρ).
        let faces = faces_from_erp_depth(&gt.radial_depth_m, 256).unwrap();
        let back = map.radial_depth_from_faces(&faces).unwrap();
        let (mean, p99, exact) = rel_errors(&back, &gt.radial_depth_m);
        let m = evaluate_depth(&back, &gt.radial_depth_m, &opts).unwrap();
        println!(
            "| room {seed}: ERP → faces → ERP | {mean:.2e} | {p99:.2e} | {:.1}% | {:.5} | {:.4} | {:.4} | {:.2} |",
            exact * 100.0,
            m.abs_rel,
            m.rmse,
            m.chamfer,
            m.f_score
        );
        // (b) exact face z-depth (a perfect perspective model) → ERP.
        let traced = scene.render_faces(CubeFace::new(256).unwrap());
        let merged = map.radial_depth_from_faces(&traced.z_depth_m).unwrap();
        let (mean, p99, exact) = rel_errors(&merged, &gt.radial_depth_m);
        let m = evaluate_depth(&merged, &gt.radial_depth_m, &opts).unwrap();
        println!(
            "| room {seed}: traced faces → ERP | {mean:.2e} | {p99:.2e} | {:.1}% | {:.5} | {:.4} | {:.4} | {:.2} |",
            exact * 100.0,
            m.abs_rel,
            m.rmse,
            m.chamfer,
            m.f_score
        );
    }
}
