//! The CPU solver end to end on small synthetic rooms (accuracy claims are the bench's; these
//! tests pin the properties that must always hold), and the `refine` CLI with its bad inputs.
#![cfg(not(target_arch = "wasm32"))]

use std::path::{Path, PathBuf};
use std::process::Command;

use rpg360::geometry::{CubeFace, ErpGrid, FaceSet, Image};
use rpg360::metrics::{evaluate_depth, EvalOptions};
use rpg360::optim::{refine, FacePredictions, Method, RefineParams, SolveError};
use rpg360::synth::{simulate_model, ModelErrors, RoomScene};

struct Case {
    rgb: Image<[f32; 3]>,
    gt: Image<f32>,
    exact: FacePredictions,
}

fn case(seed: u64, width: usize) -> Case {
    let scene = RoomScene::random(seed);
    let r = scene.render_erp(ErpGrid::from_width(width).unwrap());
    let faces = scene.render_faces(CubeFace::new(width / 4).unwrap());
    Case {
        rgb: r.rgb,
        gt: r.radial_depth_m,
        exact: FacePredictions {
            z_depth_m: faces.z_depth_m.clone(),
            normals_cam: Some(faces.normals_cam.clone()),
            per_face_affine: false,
        },
    }
}

fn scaled(faces: &FaceSet<f32>, s: &[f32; 6]) -> FaceSet<f32> {
    std::array::from_fn(|c| faces[c].map(|z| z * s[c]))
}

#[test]
fn seam_alignment_recovers_a_scale_only_perturbation_to_one_percent() {
    let c = case(3, 256);
    let truth = [1.4f32, 0.65, 1.2, 0.8, 1.55, 0.9];
    let preds =
        FacePredictions { z_depth_m: scaled(&c.exact.z_depth_m, &truth), normals_cam: None, per_face_affine: false };
    let r = refine(&c.rgb, &preds, Method::Seam, &RefineParams::default(), &mut |_| {}).unwrap();
    // After the gauge (geometric mean 1), λ_c · truth_c is one constant k.
    let k: Vec<f32> = (0..6).map(|f| r.scales_aligned[f] * truth[f]).collect();
    let geo = (k.iter().map(|x| x.ln()).sum::<f32>() / 6.0).exp();
    for (f, kf) in k.iter().enumerate() {
        assert!((kf / geo - 1.0).abs() < 0.01, "face {f}: λ·truth = {k:?}");
    }
    let lambda_geo: f32 = r.scales_aligned.iter().map(|l| l.ln()).sum::<f32>();
    assert!(lambda_geo.abs() < 1e-4, "gauge: geometric mean of λ is 1");
}

#[test]
fn rpg360_is_no_worse_than_seam_and_its_loss_falls_at_every_level() {
    let c = case(2, 256);
    let sim =
        simulate_model(&RoomScene::random(2).render_faces(CubeFace::new(64).unwrap()), &ModelErrors::default(), 2);
    let preds =
        FacePredictions { z_depth_m: sim.z_depth_m, normals_cam: Some(sim.normals_cam), per_face_affine: false };
    let params = RefineParams::default();
    let opts = EvalOptions::default();
    let naive = refine(&c.rgb, &preds, Method::Naive, &params, &mut |_| {}).unwrap();
    let seam = refine(&c.rgb, &preds, Method::Seam, &params, &mut |_| {}).unwrap();
    let mut calls = 0;
    let rpg = refine(&c.rgb, &preds, Method::Rpg360, &params, &mut |_| calls += 1).unwrap();
    assert!(calls > 3, "progress is reported");
    let [mn, ms, mr] = [&naive, &seam, &rpg].map(|r| evaluate_depth(&r.radial_depth_m, &c.gt, &opts).unwrap());
    assert!(ms.abs_rel < 0.5 * mn.abs_rel, "seam fixes the face scales: {} vs naive {}", ms.abs_rel, mn.abs_rel);
    assert!(mr.chamfer <= ms.chamfer, "Chamfer rpg360 {} vs seam {}", mr.chamfer, ms.chamfer);
    assert!(mr.f_score >= ms.f_score, "F rpg360 {} vs seam {}", mr.f_score, ms.f_score);
    assert!(mr.abs_rel <= ms.abs_rel, "AbsRel rpg360 {} vs seam {}", mr.abs_rel, ms.abs_rel);
    assert_eq!(rpg.levels.len(), 3);
    for l in &rpg.levels {
        let (first, last) = (l.loss.first().unwrap().1, l.loss.last().unwrap().1);
        assert!(last < first, "level {} loss {first} → {last}", l.level);
    }
    assert!(rpg
        .radial_depth_m
        .pixels
        .iter()
        .all(|d| d.is_finite() && *d >= params.min_depth_m && *d <= params.max_depth_m));
    assert!(rpg.normals_world.pixels.iter().all(|n| (n.length() - 1.0).abs() < 1e-3));
    assert_eq!(rpg.backend, rpg360::optim::Backend::Cpu);
}

#[test]
fn invalid_face_depth_is_masked_counted_and_not_propagated() {
    let c = case(4, 128);
    let mut z = c.exact.z_depth_m.clone();
    let bad = [f32::NAN, f32::INFINITY, 0.0, -2.0, f32::NEG_INFINITY];
    for (k, v) in bad.iter().enumerate() {
        for p in 0..20 {
            z[k].pixels[p * 7 + 3] = *v;
        }
    }
    let preds = FacePredictions { z_depth_m: z, normals_cam: None, per_face_affine: false };
    for method in [Method::Seam, Method::Rpg360] {
        let r = refine(&c.rgb, &preds, method, &RefineParams::default(), &mut |_| {}).unwrap();
        assert_eq!(r.invalid_face_pixels, 100);
        assert!(r.radial_depth_m.pixels.iter().all(|d| d.is_finite() && *d > 0.0), "{method:?}");
        assert!(r.scales_final.iter().all(|s| s.is_finite() && *s > 0.0));
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let c = case(5, 128);
    let p = RefineParams::default();
    // Faces of different sizes.
    let mut z = c.exact.z_depth_m.clone();
    z[2] = Image::filled(20, 20, 1.0);
    let e = refine(
        &c.rgb,
        &FacePredictions { z_depth_m: z, normals_cam: None, per_face_affine: false },
        Method::Seam,
        &p,
        &mut |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("cube face 2 is 20×20"), "{e}");
    // Non-square face.
    let mut z = c.exact.z_depth_m.clone();
    z[5] = Image::filled(32, 31, 1.0);
    assert!(matches!(
        refine(
            &c.rgb,
            &FacePredictions { z_depth_m: z, normals_cam: None, per_face_affine: false },
            Method::Seam,
            &p,
            &mut |_| {}
        ),
        Err(SolveError::Geometry(_))
    ));
    // Normals of another size than depth.
    let normals: FaceSet<glam::Vec3> = std::array::from_fn(|_| Image::filled(16, 16, glam::Vec3::Z));
    let e = refine(
        &c.rgb,
        &FacePredictions { z_depth_m: c.exact.z_depth_m.clone(), normals_cam: Some(normals), per_face_affine: false },
        Method::Seam,
        &p,
        &mut |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("16×16"), "{e}");
    // No usable depth at all.
    let nan: FaceSet<f32> = std::array::from_fn(|_| Image::filled(32, 32, f32::NAN));
    let e = refine(
        &c.rgb,
        &FacePredictions { z_depth_m: nan, normals_cam: None, per_face_affine: false },
        Method::Rpg360,
        &p,
        &mut |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("nothing to refine"), "{e}");
    // A panorama too small for three levels, and a bad parameter.
    let tiny = Image::filled(32, 16, [0.5f32; 3]);
    let z8: FaceSet<f32> = std::array::from_fn(|_| Image::filled(8, 8, 2.0));
    let e = refine(
        &tiny,
        &FacePredictions { z_depth_m: z8, normals_cam: None, per_face_affine: false },
        Method::Rpg360,
        &p,
        &mut |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("too small for the solver's 3 levels"), "{e}");
    let bad = RefineParams { neighbours: 0, ..Default::default() };
    let e = refine(&c.rgb, &c.exact, Method::Rpg360, &bad, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("neighbours = 0"), "{e}");
}

// ---- the CLI ----

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rpg360"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rpg360-refine-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn eval(pred: &Path, gt: &Path) -> serde_json::Value {
    let out = bin().args(["eval", "--pred", s(pred), "--gt", s(gt)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn fails(args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success() && !stderr.contains("panicked"), "{args:?}: {stderr}");
    stderr
}

#[test]
fn refine_cli_writes_every_output_and_improves_on_naive() {
    let dir = tmp("cli");
    let out = bin().args(["synth", "--seed", "6", "--width", "256", "--out", s(&dir), "--faces"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (rgb, faces, gt) = (dir.join("rgb.png"), dir.join("faces"), dir.join("depth.npy"));
    let mut scores = Vec::new();
    for method in ["naive", "seam", "rpg360"] {
        let o = dir.join(method);
        let out = bin()
            .args([
                "refine",
                "--rgb",
                s(&rgb),
                "--faces",
                s(&faces),
                "--out",
                s(&o),
                "--method",
                method,
                "--backend",
                "cpu",
            ])
            .output()
            .unwrap();
        assert!(out.status.success(), "{method}: {}", String::from_utf8_lossy(&out.stderr));
        for f in ["depth.npy", "depth16.png", "normals.npy", "confidence.png", "scales.json", "loss.json"] {
            assert!(o.join(f).exists(), "{method}: {f} missing");
        }
        let scales: serde_json::Value = serde_json::from_slice(&std::fs::read(o.join("scales.json")).unwrap()).unwrap();
        assert_eq!(scales["aligned"].as_array().unwrap().len(), 6);
        assert_eq!(scales["final"].as_array().unwrap().len(), 6);
        scores.push(eval(&o.join("depth.npy"), &gt));
    }
    let abs_rel: Vec<f64> = scores.iter().map(|m| m["abs_rel"].as_f64().unwrap()).collect();
    assert!(abs_rel[1] < abs_rel[0] && abs_rel[2] <= abs_rel[1], "naive/seam/rpg360 AbsRel {abs_rel:?}");
    let log: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("rpg360/loss.json")).unwrap()).unwrap();
    assert_eq!(log["levels"].as_array().unwrap().len(), 3);

    // uint16 PNG faces (millimetres) without normals work too.
    let png_faces = dir.join("png_faces");
    std::fs::create_dir_all(&png_faces).unwrap();
    for c in 0..6 {
        let z = rpg360::io::read_npy_f32_2d(&std::fs::read(faces.join(format!("depth_{c}.npy"))).unwrap()).unwrap();
        std::fs::write(png_faces.join(format!("depth_{c}.png")), rpg360::io::encode_depth_png16_mm(&z).unwrap())
            .unwrap();
    }
    let o = dir.join("from_png");
    let out = bin()
        .args(["refine", "--rgb", s(&rgb), "--faces", s(&png_faces), "--out", s(&o), "--method", "seam"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = eval(&o.join("depth.npy"), &gt);
    assert!((m["abs_rel"].as_f64().unwrap() - abs_rel[1]).abs() < 0.01);
}

#[test]
fn refine_cli_reports_bad_input() {
    let dir = tmp("bad");
    assert!(bin()
        .args(["synth", "--seed", "7", "--width", "128", "--out", s(&dir), "--faces"])
        .output()
        .unwrap()
        .status
        .success());
    let (rgb, faces) = (dir.join("rgb.png"), dir.join("faces"));
    let out = dir.join("out");
    // A missing face.
    let partial = dir.join("partial");
    std::fs::create_dir_all(&partial).unwrap();
    for c in 0..5 {
        std::fs::copy(faces.join(format!("depth_{c}.npy")), partial.join(format!("depth_{c}.npy"))).unwrap();
    }
    let e = fails(&["refine", "--rgb", s(&rgb), "--faces", s(&partial), "--out", s(&out)]);
    assert!(e.contains("missing face 5"), "{e}");
    // Some but not all normals.
    std::fs::copy(faces.join("depth_5.npy"), partial.join("depth_5.npy")).unwrap();
    std::fs::copy(faces.join("normal_0.npy"), partial.join("normal_0.npy")).unwrap();
    let e = fails(&["refine", "--rgb", s(&rgb), "--faces", s(&partial), "--out", s(&out)]);
    assert!(e.contains("found 1 of the 6 normal files"), "{e}");
    std::fs::remove_file(partial.join("normal_0.npy")).unwrap();
    // Faces of different sizes.
    let small = rpg360::io::write_npy_f32_2d(&Image::filled(16, 16, 2.0)).unwrap();
    std::fs::write(partial.join("depth_3.npy"), small).unwrap();
    let e = fails(&["refine", "--rgb", s(&rgb), "--faces", s(&partial), "--out", s(&out)]);
    assert!(e.contains("cube face 3 is 16×16"), "{e}");
    // A panorama whose size does not match the faces.
    let big = dir.join("big.png");
    image::RgbImage::new(2048, 1024).save(&big).unwrap();
    let e = fails(&["refine", "--rgb", s(&big), "--faces", s(&faces), "--out", s(&out)]);
    // (refine works on the panorama at the working width, 1536 by default: the message names that)
    assert!(
        e.contains("faces are 32×32 but the panorama is 1536×768") && e.contains("between width/16 and width"),
        "{e}"
    );
    // Unknown method / backend, forced GPU.
    assert!(fails(&["refine", "--rgb", s(&rgb), "--faces", s(&faces), "--out", s(&out), "--method", "magic"])
        .contains("magic"));
    assert!(fails(&["refine", "--rgb", s(&rgb), "--faces", s(&faces), "--out", s(&out), "--backend", "tpu"])
        .contains("unknown backend 'tpu'"));
    // Bad parameter values are named.
    let e = fails(&["refine", "--rgb", s(&rgb), "--faces", s(&faces), "--out", s(&out), "--window", "4"]);
    assert!(e.contains("window = 4"), "{e}");
    let e = fails(&["refine", "--rgb", s(&rgb), "--faces", s(&faces), "--out", s(&out), "--iterations", "1,2"]);
    assert!(e.contains("exactly 3 values"), "{e}");
    // NaN faces: masked and counted, still a result.
    let nan_dir = dir.join("nan");
    std::fs::create_dir_all(&nan_dir).unwrap();
    for c in 0..6 {
        let mut z = rpg360::io::read_npy_f32_2d(&std::fs::read(faces.join(format!("depth_{c}.npy"))).unwrap()).unwrap();
        if c == 1 {
            z.pixels[0..10].iter_mut().for_each(|v| *v = f32::NAN);
        }
        std::fs::write(nan_dir.join(format!("depth_{c}.npy")), rpg360::io::write_npy_f32_2d(&z).unwrap()).unwrap();
    }
    let o = bin()
        .args(["refine", "--rgb", s(&rgb), "--faces", s(&nan_dir), "--out", s(&out), "--method", "seam"])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("10 face pixels had no usable depth"));
}

/// Issue 12: faces without model normals (every model users run today). With the paper's
/// weights and free λ, rpg360 fell well below seam alignment here; starting from the per-face
/// affine correction and the seam blend, with plane-fit normals, the depth-only regime
/// (`RefineParams::effective`), the correction upsampling and the edge guard, it must beat the
/// paper's seam alignment on Chamfer, F and IoU under every error model (`smooth` at this small
/// size, faces of 64 px with edges blurred over 7, lost until the seam blend: Chamfer 0.0911 vs
/// seam 0.0865); the bench `refine` has the figures at 512 and 1024.
#[test]
fn depth_only_rpg360_beats_seam_on_chamfer_f_and_iou() {
    let opts = EvalOptions::default();
    let params = RefineParams::default();
    for errors in ModelErrors::PRESETS {
        let c = case(1, 256);
        let sim = simulate_model(
            &RoomScene::random(1).render_faces(CubeFace::new(64).unwrap()),
            &ModelErrors::preset(errors).unwrap(),
            1,
        );
        let preds = FacePredictions { z_depth_m: sim.z_depth_m, normals_cam: None, per_face_affine: false };
        let seam = refine(&c.rgb, &preds, Method::Seam, &params, &mut |_| {}).unwrap();
        let rpg = refine(&c.rgb, &preds, Method::Rpg360, &params, &mut |_| {}).unwrap();
        let [ms, mr] = [&seam, &rpg].map(|r| evaluate_depth(&r.radial_depth_m, &c.gt, &opts).unwrap());
        assert!(mr.chamfer < ms.chamfer, "{errors}: Chamfer rpg360 {} vs seam {}", mr.chamfer, ms.chamfer);
        assert!(mr.f_score > ms.f_score, "{errors}: F rpg360 {} vs seam {}", mr.f_score, ms.f_score);
        assert!(mr.iou > ms.iou, "{errors}: IoU rpg360 {} vs seam {}", mr.iou, ms.iou);
        // rpg360 starts from the per-face affine correction (seam has none: the paper's scales);
        // λ stays at its seam alignment without model normals.
        let ab = rpg.face_affine.expect("depth-only rpg360 fits the per-face affine");
        assert!(ab.iter().all(|[a, b]| *a > 0.0 && b.is_finite()), "{ab:?}");
        assert!(seam.face_affine.is_none());
        // And from the seam blend, which closes the warp that the seams show.
        let m = rpg.seam_mismatch_before_blend.expect("depth-only rpg360 blends the seams");
        assert!(m > 0.0 && m < 0.3, "{errors}: median seam mismatch {m}");
        assert!(seam.seam_mismatch_before_blend.is_none());
        for c in 0..6 {
            let rel = (rpg.scales_final[c] / rpg.scales_aligned[c] - 1.0).abs();
            assert!(rel < 1e-5, "{errors}: λ_{c} moved by {rel}");
        }
        // The normals are plane fits, not per-pixel differences of the noise: mostly near the truth.
        let good = rpg.normals_world.pixels.iter().filter(|n| (n.length() - 1.0).abs() < 1e-3).count();
        assert_eq!(good, rpg.normals_world.pixels.len());
    }
    let p = RefineParams::default();
    assert_eq!(p.effective(true), p);
    let d = p.effective(false);
    assert_eq!((d.scale_lr, d.w_planar), (0.0, p.w_planar * rpg360::optim::DEPTH_ONLY_PLANAR_FACTOR));
    assert_eq!(d.learning_rates[2], p.learning_rates[2] * rpg360::optim::DEPTH_ONLY_FINEST_LR_FACTOR);
    assert_eq!(d.learning_rates[..2], p.learning_rates[..2]);
}

/// Relative and disparity faces (a random affine per face on top of the default model errors)
/// go through the affine alignment to metric faces; the seam-aligned and the refined results are
/// then real depth maps (F@0.1 above 85, as issue 12 asks of disparity faces), and the CLI takes the same
/// faces with --face-kind.
#[test]
fn relative_and_disparity_faces_become_depth() {
    use rpg360::optim::affine::{faces_to_metric, FaceKind};
    use rpg360::synth::faces_of_kind;
    let scene = RoomScene::random(1);
    let grid = ErpGrid::from_width(512).unwrap();
    let gt = scene.render_erp(grid);
    let sim = simulate_model(&scene.render_faces(CubeFace::new(128).unwrap()), &ModelErrors::default(), 1);
    let opts = EvalOptions::default();
    for kind in [FaceKind::Relative, FaceKind::Disparity] {
        let (raw, _) = faces_of_kind(&sim.z_depth_m, kind, 1);
        let (z, fit) = faces_to_metric(raw, kind, Some(-scene.room_min.y)).unwrap();
        let fit = fit.unwrap();
        assert!(!fit.camera_height_assumed);
        let preds = FacePredictions { z_depth_m: z, normals_cam: None, per_face_affine: true };
        let seam = refine(&gt.rgb, &preds, Method::Seam, &RefineParams::default(), &mut |_| {}).unwrap();
        let m = evaluate_depth(&seam.radial_depth_m, &gt.radial_depth_m, &opts).unwrap();
        assert!(m.f_score > 85.0 && m.abs_rel < 0.04, "{kind}: seam F {:.1} AbsRel {:.3}", m.f_score, m.abs_rel);
        let rpg = refine(&gt.rgb, &preds, Method::Rpg360, &RefineParams::default(), &mut |_| {}).unwrap();
        let r = evaluate_depth(&rpg.radial_depth_m, &gt.radial_depth_m, &opts).unwrap();
        assert!(r.f_score >= m.f_score - 0.5, "{kind}: rpg360 F {:.1} vs seam {:.1}", r.f_score, m.f_score);
        assert!(rpg.face_affine.is_none(), "{kind}: faces already affine-aligned get no second fit");
    }
    // The CLI: raw disparity faces with --face-kind disparity.
    let dir = std::env::temp_dir().join(format!("rpg360-facekind-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("faces")).unwrap();
    let small = RoomScene::random(5);
    let rgb = small.render_erp(ErpGrid::from_width(128).unwrap()).rgb;
    std::fs::write(dir.join("rgb.png"), rpg360::io::encode_png_rgb(&rgb).unwrap()).unwrap();
    let (raw, _) = faces_of_kind(&small.render_faces(CubeFace::new(32).unwrap()).z_depth_m, FaceKind::Disparity, 5);
    for (c, f) in raw.iter().enumerate() {
        std::fs::write(dir.join(format!("faces/depth_{c}.npy")), rpg360::io::write_npy_f32_2d(f).unwrap()).unwrap();
    }
    let out = Command::new(env!("CARGO_BIN_EXE_rpg360"))
        .args(["refine", "--face-kind", "disparity", "--method", "seam", "--rgb"])
        .arg(dir.join("rgb.png"))
        .arg("--faces")
        .arg(dir.join("faces"))
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("assumed"), "the assumed camera height is said: {stderr}");
    let scales: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/scales.json")).unwrap()).unwrap();
    assert_eq!(scales["face_kind"], "disparity");
    assert_eq!(scales["affine"]["camera_height_assumed"], true);
    let bad = Command::new(env!("CARGO_BIN_EXE_rpg360"))
        .args(["refine", "--face-kind", "inverse", "--rgb", "x", "--faces", "y", "--out", "z"])
        .output()
        .unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("metric, relative or disparity"));
}
