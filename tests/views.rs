//! Several cubemaps fused into one optimisation (issue 15): exact faces of every view fuse back
//! to the truth, each view's own errors are no worse fused than one view alone, a real panorama
//! turned 45° gives a more consistent depth with two cubemaps than with one, and the CLI writes
//! and reads every view's faces.
#![cfg(not(target_arch = "wasm32"))]

use std::path::Path;

use rpg360::geometry::{CubeFace, CubeView, ErpGrid, Image};
use rpg360::metrics::{evaluate_depth, EvalOptions};
use rpg360::optim::views::ViewFaces;
use rpg360::optim::{
    cpu::CpuSolver, refine_views_with, FacePredictions, Method, RefineParams, RefineResult, SolveError,
};
use rpg360::progress::run_ready;
use rpg360::synth::{simulate_model, ModelErrors, RoomScene};

#[cfg(feature = "onnx")]
#[path = "common/cli.rs"]
mod cli;
#[cfg(feature = "onnx")]
#[path = "common/model_cache.rs"]
mod model_cache;
#[cfg(feature = "onnx")]
use cli::{bin, s};

#[cfg(feature = "onnx")]
fn tmp(name: &str) -> std::path::PathBuf {
    cli::tmp("views", name)
}

fn refine_views(
    rgb: &Image<[f32; 3]>,
    faces: &[FacePredictions],
    method: Method,
    params: &RefineParams,
) -> Result<RefineResult, SolveError> {
    let views = CubeView::set(faces.len()).unwrap();
    let vf = ViewFaces::pair(&views, faces);
    run_ready(refine_views_with(&CpuSolver, rgb, &vf, method, params, &mut |_| {})).unwrap()
}

/// Each view's faces with their own simulated model errors (view 0 keeps the one-view seed).
fn simulated(
    scene: &RoomScene,
    cam: CubeFace,
    views: usize,
    normals: bool,
    errors: &ModelErrors,
    seed: u64,
) -> Vec<FacePredictions> {
    CubeView::set(views)
        .unwrap()
        .iter()
        .enumerate()
        .map(|(v, view)| {
            let sim = simulate_model(&scene.render_faces_in_view(cam, view), errors, seed + 1000 * v as u64);
            FacePredictions {
                z_depth_m: sim.z_depth_m,
                normals_cam: normals.then_some(sim.normals_cam),
                per_face_affine: false,
            }
        })
        .collect()
}

#[test]
fn exact_faces_of_every_view_fuse_back_to_the_truth() {
    let scene = RoomScene::random(4);
    let gt = scene.render_erp(ErpGrid::from_width(256).unwrap());
    let cam = CubeFace::new(64).unwrap();
    for views in 1..=3 {
        // Exact faces, each view's faces scaled by its own per-face error.
        let faces: Vec<FacePredictions> = CubeView::set(views)
            .unwrap()
            .iter()
            .enumerate()
            .map(|(v, view)| {
                let r = scene.render_faces_in_view(cam, view);
                let z =
                    std::array::from_fn(|c| r.z_depth_m[c].map(|z| z * (1.0 + 0.1 * ((c + 2 * v) % 5) as f32 - 0.2)));
                FacePredictions { z_depth_m: z, normals_cam: None, per_face_affine: false }
            })
            .collect();
        let params = RefineParams { views, ..RefineParams::default() };
        let r = refine_views(&gt.rgb, &faces, Method::Seam, &params).unwrap();
        assert_eq!(r.view_scales.len(), if views > 1 { views } else { 0 });
        let m = evaluate_depth(&r.radial_depth_m, &gt.radial_depth_m, &EvalOptions::default()).unwrap();
        assert!(m.abs_rel < 0.01, "views {views}: AbsRel {} after the seam/joint alignment of exact faces", m.abs_rel);
        // "Before alignment" is view 0's merge with its face errors still in (the page shows it).
        let before = evaluate_depth(&r.merged_depth_m, &gt.radial_depth_m, &EvalOptions::default()).unwrap();
        assert!(before.abs_rel > 0.03, "views {views}: merged_depth_m AbsRel {} (already aligned?)", before.abs_rel);
    }
}

#[test]
fn two_views_with_their_own_errors_are_no_worse_than_one() {
    // Mean over four rooms: single rooms go either way by up to a point of F with model normals
    // (`cargo bench --bench views` has the table), the mean must not.
    let cam = CubeFace::new(64).unwrap();
    let opts = EvalOptions::default();
    let rooms: Vec<_> = (0..4u64).map(|seed| (seed, RoomScene::random(seed))).collect();
    let truths: Vec<_> = rooms.iter().map(|(_, scene)| scene.render_erp(ErpGrid::from_width(256).unwrap())).collect();
    for normals in [false, true] {
        for method in [Method::Seam, Method::Rpg360] {
            let score = |views: usize| {
                let mut sum = [0.0f64; 3];
                for ((seed, scene), gt) in rooms.iter().zip(&truths) {
                    let faces = simulated(scene, cam, views, normals, &ModelErrors::default(), *seed);
                    let params = RefineParams { views, ..RefineParams::default() };
                    let r = refine_views(&gt.rgb, &faces, method, &params).unwrap();
                    let m = evaluate_depth(&r.radial_depth_m, &gt.radial_depth_m, &opts).unwrap();
                    sum = [sum[0] + m.chamfer as f64, sum[1] + m.f_score as f64, sum[2] + m.iou as f64];
                }
                sum.map(|x| x / rooms.len() as f64)
            };
            let (one, two) = (score(1), score(2));
            eprintln!(
                "{method} normals {normals}, mean of {} rooms: views 1 Chamfer {:.4} F {:.2} IoU {:.2}; views 2 Chamfer {:.4} F {:.2} IoU {:.2}",
                rooms.len(), one[0], one[1], one[2], two[0], two[1], two[2]
            );
            assert!(two[1] >= one[1] - 0.3, "{method} normals {normals}: F {} → {}", one[1], two[1]);
            assert!(two[2] >= one[2] - 0.5, "{method} normals {normals}: IoU {} → {}", one[2], two[2]);
            assert!(two[0] <= one[0] * 1.03, "{method} normals {normals}: Chamfer {} → {}", one[0], two[0]);
        }
    }
}

#[test]
fn the_view_count_must_match_the_faces_given() {
    let scene = RoomScene::random(1);
    let gt = scene.render_erp(ErpGrid::from_width(128).unwrap());
    let faces = simulated(&scene, CubeFace::new(32).unwrap(), 2, false, &ModelErrors::default(), 1);
    let params = RefineParams { views: 3, ..RefineParams::default() };
    let e = refine_views(&gt.rgb, &faces, Method::Seam, &params).unwrap_err();
    assert!(e.to_string().contains("views = 3"), "{e}");
    let params = RefineParams { views: 4, ..RefineParams::default() };
    let e = refine_views(&gt.rgb, &faces, Method::Seam, &params).unwrap_err();
    assert!(e.to_string().contains("must be 1, 2 or 3"), "{e}");
    // Faces of different sizes in two views are refused by name.
    let mut odd = faces.clone();
    odd[1] = simulated(&scene, CubeFace::new(16).unwrap(), 1, false, &ModelErrors::default(), 1).remove(0);
    let params = RefineParams { views: 2, ..RefineParams::default() };
    let e = refine_views(&gt.rgb, &odd, Method::Seam, &params).unwrap_err();
    assert!(e.to_string().contains("cube face 6"), "{e}");
}

#[cfg(feature = "onnx")]
#[test]
fn two_cubemaps_are_more_consistent_than_one_on_a_real_panorama_turned_45_degrees() {
    use rpg360::model::{resolve_spec, DepthModel, Manifest, ModelFacts};
    let (_, bytes) = model_cache::fastdepth();
    let width = 256;
    let file = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/assets/panoramas/da2_a0.png")).unwrap();
    let rgb = rpg360::io::decode_panorama_working(&file, width).unwrap().working;
    let (spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).unwrap();
    let model = DepthModel::load(&bytes, spec, sha, width / 4).unwrap();
    let shift = width / 8; // 45°
    let inconsistency = |views: usize| {
        let params = RefineParams { views, iterations: [100, 50, 10], ..RefineParams::default() };
        let run = |img: &Image<[f32; 3]>| {
            rpg360::pipeline::run_pipeline(img, &model, width / 4, Method::Rpg360, &params, &mut |_| {})
                .unwrap()
                .refined
        };
        let (base, turned) = (run(&rgb), run(&rgb.roll_columns(shift)));
        let back = turned.radial_depth_m.roll_columns(width - shift);
        rpg360::metrics::median_scaled_rel_difference(&back.pixels, &base.radial_depth_m.pixels).unwrap()
    };
    let (one, two) = (inconsistency(1), inconsistency(2));
    eprintln!("da2_a0 at {width}, yaw 45°: median relative difference views 1 {one:.4}, views 2 {two:.4}");
    assert!(two < 0.8 * one, "views 2 ({two:.4}) is not clearly more consistent than views 1 ({one:.4})");
}

#[cfg(feature = "onnx")]
#[test]
fn run_and_refine_take_views_and_name_a_missing_views_faces() {
    let pano = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/assets/panoramas/da2_b0.png");
    let out = tmp("run");
    model_cache::fastdepth();
    let common = ["--working-width", "256", "--iterations", "30,15,5", "--views", "2"];
    let o = bin()
        .args(["run", "--image", s(&pano), "--model-id", "fastdepth", "--out", s(&out)])
        .args(common)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let faces = out.join("faces");
    for c in 0..6 {
        assert!(faces.join(format!("depth_{c}.npy")).exists() && faces.join(format!("depth_1_{c}.npy")).exists());
    }
    let run: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["views"], 2);
    let scales: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("scales.json")).unwrap()).unwrap();
    assert_eq!(scales["view_scales"].as_array().map(|v| v.len()), Some(2), "{scales}");
    // refine reads both views back (the faces run wrote are metric z-depth).
    let again = tmp("refine");
    let o = bin()
        .args(["refine", "--rgb", s(&pano), "--faces", s(&faces), "--out", s(&again)])
        .args(common)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(again.join("depth.npy").exists());
    // Without view 1's faces, or with a view count that does not exist, a clear error.
    std::fs::remove_file(faces.join("depth_1_3.npy")).unwrap();
    let o = bin()
        .args(["refine", "--rgb", s(&pano), "--faces", s(&faces), "--out", s(&again)])
        .args(common)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("missing face 3 of view 1") && err.contains("depth_1_3.npy"), "{err}");
    let o = bin()
        .args(["refine", "--rgb", s(&pano), "--faces", s(&faces), "--out", s(&again), "--views", "4"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("views = 4"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&again);
}
